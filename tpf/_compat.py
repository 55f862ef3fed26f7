"""Old import paths, kept for one release: each warns and hands over the module's new home.

The modules of the flat 0.1 layout moved into packages (``tpf.rig``,
``tpf.control``, ``tpf.data``, ``tpf.analysis``). ``import tpf.kalman`` still
works, with a :class:`DeprecationWarning` naming the new path; no file stands at
the old path, so nothing is defined twice.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import warnings

#: old module -> new module
MOVED = {
    "tpf.physics": "tpf.rig.physics",
    "tpf.rigcore": "tpf.rig.core",
    "tpf.estimate": "tpf.control.estimate",
    "tpf.variants": "tpf.control.variants",
    "tpf.kalman": "tpf.control.kalman",
    "tpf.antagonistic": "tpf.control.antagonistic",
    "tpf.sweep": "tpf.analysis.sweep",
    "tpf.bound": "tpf.analysis.bound",
    "tpf.robustness": "tpf.analysis.robustness",
    "tpf.faults": "tpf.analysis.faults",
    "tpf.bench": "tpf.analysis.bench",
}


class _Alias(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def find_spec(self, fullname, path=None, target=None):
        if fullname in MOVED:
            return importlib.machinery.ModuleSpec(fullname, self)
        return None

    def create_module(self, spec):
        new = MOVED[spec.name]
        # stacklevel 2: the module whose import statement asked for the old path (warnings skips
        # the import machinery's own frames), so that the warning names it
        warnings.warn(f"{spec.name} moved to {new}; the old path goes in the next release",
                      DeprecationWarning, stacklevel=2)
        return importlib.import_module(new)

    def exec_module(self, module):
        pass


def install() -> None:
    """Put the alias finder on ``sys.meta_path`` (once)."""
    if not any(isinstance(f, _Alias) for f in sys.meta_path):
        sys.meta_path.append(_Alias())

"""The old import paths of the flat 0.1 layout still work for one release, each with a DeprecationWarning."""

from __future__ import annotations

import subprocess
import sys
import warnings

import pytest

CHECK = r"""
import importlib, sys, warnings
from tpf import _compat
bad = []
for old, new in _compat.MOVED.items():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        mod = importlib.import_module(old)
    if mod is not importlib.import_module(new):
        bad.append(f"{old} is not {new}")
    if not any(issubclass(w.category, DeprecationWarning) and new in str(w.message) for w in caught):
        bad.append(f"{old}: no DeprecationWarning naming {new}")
from tpf.kalman import design_kalman            # a from-import through the old path
from tpf.control.kalman import design_kalman as new
assert design_kalman is new
print("\n".join(bad) or "ok")
"""


def test_every_moved_module_imports_under_its_old_name_with_a_warning():
    out = subprocess.run([sys.executable, "-c", CHECK], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok", out.stdout


def test_the_warning_names_the_importing_module(tmp_path):
    """The warning is attributed to the module that imports the old path, not to the import machinery.

    So pyproject's ``error::DeprecationWarning:tpf.*`` turns an old path used
    inside tpf into a test failure, while old paths in user code only warn.
    """
    (tmp_path / "tpfprobe.py").write_text("import tpf.sweep\n")
    (tmp_path / "userprobe.py").write_text("import tpf.bound\n")
    flt = "import warnings; warnings.filterwarnings('error', category=DeprecationWarning, module='tpf.*'); "
    inside = subprocess.run([sys.executable, "-c", flt + "import tpfprobe"], capture_output=True, text=True,
                            timeout=300, cwd=tmp_path)
    assert inside.returncode != 0 and "tpf.analysis.sweep" in inside.stderr, inside.stderr
    outside = subprocess.run([sys.executable, "-c", flt + "import userprobe"], capture_output=True, text=True,
                             timeout=300, cwd=tmp_path)
    assert outside.returncode == 0, outside.stderr


def test_deprecated_functions_warn_and_still_work(identified):
    from tpf.cli import default_data_dir
    from tpf.loop import make_controller
    from tpf.rig import VirtualRig
    import tpf

    with pytest.warns(DeprecationWarning):
        assert default_data_dir() == tpf.data_dir()
    rig = VirtualRig(seed=0, camera=False)
    with pytest.warns(DeprecationWarning):
        ctrl = make_controller("proposed", identified.thermal, identified.angle, rig)
    assert ctrl.feedforward and ctrl.bridge == rig.bridge
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        tpf.ControllerSpec.of("proposed", identified.thermal, identified.angle).build(rig.bridge)

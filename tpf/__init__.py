"""tpf: models, controllers and a virtual rig for a twisted polymeric fibre actuator (Hayashi et al., RA-L 2019).

:data:`__all__` is the public API, with the subpackages ``models``, ``rig``, ``control``, ``data``, ``paper``::

    import tpf
    ident = tpf.identify(tpf.data_dir())
    res = tpf.tracking_run("proposed", 0.06, ident, seed=1)
    res.plot()

The names load on first use (PEP 562), so ``import tpf`` stays light.
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import Any

from . import _startup
from ._version import __version__

if _startup.started_as_command():  # python -m tpf: Ctrl-C or a failure while loading ends in one line
    _startup.loading()

#: submodule -> the public names it gives the package
_EXPORTS: dict[str, tuple[str, ...]] = {
    ".batch": ("BatchedRig", "BatchResult", "RunSpec", "tracking_batch"),
    ".control": ("Controller", "EstimatedTemperatureController"),
    ".control.estimate": ("EstimatorOptions", "ModelEstimator"),
    ".control.interface": ("FAULT_CALIBRATING", "FAULT_NONE", "FAULT_OVERTEMPERATURE", "FAULT_READING", "TRACE_KEYS",
                           "TemperatureEstimator", "interlock_fault"),
    ".control.factory": ("ControllerSpec", "build_controller"),
    ".data": ("data_dir", "read_directory"),
    ".errors": ("FibreDamageError", "OverheatWarning", "ParameterError", "TPFError"),
    ".experiments": ("desired_angle_deg", "generate_identification_data", "run_step_experiment", "step_voltage",
                     "trial_seed"),
    ".identify": ("IdentificationResult", "identify", "nominal_pair_stiffness", "identify_two_node", "trial_signals",
                  "TwoNodeFit", "evaluate", "fit_thermal_equation_error"),
    ".loop": ("RunResult", "plot_runs", "run", "tracking_run", "DEFAULT_PERIODS", "SCORED_PERIODS"),
    ".models": ("AngleInverse", "feedforward_input", "saturate"),
    ".params": ("AngleModel", "Bridge", "ControllerConfig", "FibreParams", "Instruments", "RigParams", "RigStructure",
                "ThermalModel", "COPPER_TCR_PER_K"),
    ".record": ("notebook_viewer", "save_rrd"),
    ".rig": ("Reading", "Rig", "VirtualRig"),
    ".rig.structures": ("variant_params", "STRUCTURE_VARIANTS", "VARIANT_NAMES"),
    ".selection": ("ModelSelection", "select_angle_model"),
    ".two_node": ("SensorModel", "TwoNodeModel"),
}
_WHERE = {name: mod for mod, names in _EXPORTS.items() for name in names}
#: the public subpackages, loaded on first use too
_SUBPACKAGES = ("models", "rig", "control", "data", "paper", "uncertainty")

__all__ = [*_WHERE, "paper", "__version__"]


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        value = getattr(importlib.import_module(_WHERE[name], __name__), name)
    elif name in _SUBPACKAGES:
        value = importlib.import_module(f".{name}", __name__)
    else:
        raise AttributeError(f"module 'tpf' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__) | set(_SUBPACKAGES))


class _Package(types.ModuleType):
    """``tpf.identify`` stays the function when the submodule of that name is imported (it is in ``sys.modules``)."""

    def __setattr__(self, name: str, value: Any) -> None:
        if not (name in _WHERE and isinstance(value, types.ModuleType)):
            super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package

"""tpf: models, controllers and a virtual rig for a twisted polymeric fibre actuator.

An executable reproduction of Hayashi et al., "Rotational Angle Trajectory
Tracking of a Twisted Polymeric Fiber Actuator by the Combination of a
Model-Based Feed-Forward and Estimated Temperature Feedback" (IEEE RA-L 2019).
The names below are the public API; everything else is reachable through
the subpackages (:mod:`tpf.rig`, :mod:`tpf.control`, :mod:`tpf.data`,
:mod:`tpf.analysis`)::

    import tpf
    ident = tpf.identify(tpf.data_dir())
    res = tpf.tracking_run("proposed", 0.06, ident, seed=1)   # every model from ident
    res.plot()

The building blocks of the paper's controller are public too, for a
controller of one's own: :class:`ModelEstimator` (eqs. 14 and 7),
:class:`AngleInverse` (eq. 4 with the filter of eq. 3; ``step_deg`` or
``step`` in radians), :func:`feedforward_input` (eqs. 8 and 11),
:func:`saturate` (eq. 13) and :func:`interlock_fault` (the fault codes
``FAULT_*``); :class:`Controller` says what a controller may read.
"""

from . import _startup

if _startup.started_as_command():  # python -m tpf: Ctrl-C or a failure while loading ends in one line
    _startup.loading()

from . import _compat, paper  # noqa: E402
from ._version import __version__
from .batch import RunSpec, tracking_batch
from .control import Controller, EstimatedTemperatureController
from .control.estimate import EstimatorOptions, ModelEstimator
from .control.interface import (FAULT_CALIBRATING, FAULT_NONE, FAULT_OVERTEMPERATURE, FAULT_READING, TRACE_KEYS,
                                TemperatureEstimator, interlock_fault)
from .control.factory import ControllerSpec, build_controller
from .data import data_dir, read_directory
from .errors import FibreDamageError, OverheatWarning, ParameterError, TPFError
from .experiments import desired_angle_deg, generate_identification_data
from .identify import IdentificationResult, identify
from .loop import RunResult, plot_runs, run, tracking_run
from .models import AngleInverse, feedforward_input, saturate
from .params import AngleModel, Bridge, ControllerConfig, RigParams, RigStructure, ThermalModel
from .rig import Reading, Rig, VirtualRig
from .rig.structures import variant_params
from .selection import ModelSelection, select_angle_model

_compat.install()


__all__ = [
    # data and identification
    "data_dir", "read_directory", "generate_identification_data", "identify", "IdentificationResult",
    "select_angle_model", "ModelSelection",
    # parameters and the paper's numbers
    "ThermalModel", "AngleModel", "RigParams", "RigStructure", "variant_params", "ControllerConfig", "paper",
    # rigs and controllers
    "Rig", "Reading", "Bridge", "VirtualRig", "Controller", "TemperatureEstimator", "EstimatedTemperatureController",
    "ControllerSpec", "build_controller",
    # the building blocks of the paper's controller
    "ModelEstimator", "EstimatorOptions", "AngleInverse", "feedforward_input", "saturate", "interlock_fault",
    "FAULT_NONE", "FAULT_CALIBRATING", "FAULT_READING", "FAULT_OVERTEMPERATURE", "TRACE_KEYS",
    # running
    "desired_angle_deg", "run", "tracking_run", "RunResult", "plot_runs", "RunSpec", "tracking_batch",
    "TPFError", "ParameterError", "FibreDamageError", "OverheatWarning", "__version__",
]

"""tpf: models, controllers and a virtual rig for a twisted polymeric fibre actuator.

An executable reproduction of Hayashi et al., "Rotational Angle Trajectory
Tracking of a Twisted Polymeric Fiber Actuator by the Combination of a
Model-Based Feed-Forward and Estimated Temperature Feedback" (IEEE RA-L 2019).
The names below are the public API; everything else is reachable through
the subpackages (:mod:`tpf.rig`, :mod:`tpf.control`, :mod:`tpf.data`,
:mod:`tpf.analysis`)::

    import tpf
    ident = tpf.identify(tpf.data_dir())
    res = tpf.tracking_run("proposed", 0.06, ident.thermal, ident.angle, seed=1)
    res.plot()
"""

from . import _startup

if _startup.started_as_command():  # python -m tpf: Ctrl-C or a failure while loading ends in one line
    _startup.loading()

from . import _compat, paper  # noqa: E402
from ._version import __version__
from .batch import RunSpec, tracking_batch
from .control import Controller, EstimatedTemperatureController
from .control.interface import TemperatureEstimator
from .control.factory import ControllerSpec, build_controller
from .data import data_dir, read_directory
from .errors import TPFError
from .experiments import desired_angle_deg, generate_identification_data
from .identify import IdentificationResult, identify
from .loop import RunResult, run, tracking_run
from .params import AngleModel, ControllerConfig, RigParams, ThermalModel
from .rig import Reading, Rig, VirtualRig

_compat.install()


__all__ = [
    # data and identification
    "data_dir", "read_directory", "generate_identification_data", "identify", "IdentificationResult",
    # parameters and the paper's numbers
    "ThermalModel", "AngleModel", "RigParams", "ControllerConfig", "paper",
    # rigs and controllers
    "Rig", "Reading", "VirtualRig", "Controller", "TemperatureEstimator", "EstimatedTemperatureController",
    "ControllerSpec", "build_controller",
    # running
    "desired_angle_deg", "run", "tracking_run", "RunResult", "RunSpec", "tracking_batch",
    "TPFError", "__version__",
]

"""Controllers: the paper's PI controllers, variants, estimators, Kalman, antagonistic, predictive; one factory.

Controllers see the rig only through :mod:`tpf.rig.interface`; the closed loop
sees a controller only through :class:`Controller` (:mod:`tpf.control.interface`)."""

from .antagonistic import AntagonisticConfig, AntagonisticController, make_antagonistic_controller
from .estimate import EstimatorOptions, ModelEstimator
from .factory import (CONTROLLERS, PAPER_CONTROLLERS, PREDICTIVE_CONTROLLERS, ControllerSpec, angle_model_for,
                      build_controller, predictive_angle_model, split_models)
from .interface import (FAULT_CALIBRATING, FAULT_NONE, FAULT_OVERTEMPERATURE, FAULT_READING, TRACE_FIELDS, TRACE_KEYS,
                        Controller, TemperatureEstimator)
from .kalman import (FIBRE_NOISE_FACTOR, EstimatorTrace, KalmanDesign, KalmanEstimatorBase, TwoNodeEKF,
                     design_kalman, fibre_process_noise, make_estimator, make_kalman_controller, replay)
from .mpc import MPCController, make_mpc_controller
from .pi import CTRL_PARAMS, FF_PREVIOUS, EstimatedTemperatureController
from .preview import PreviewController, SampledReference, SinusoidReference, make_preview_controller
from .variants import ANTI_WINDUP, VariantController, predicted_dR_per_K

__all__ = ["Controller", "TemperatureEstimator", "EstimatedTemperatureController", "FF_PREVIOUS", "TRACE_FIELDS",
           "CTRL_PARAMS", "TRACE_KEYS", "FAULT_NONE", "FAULT_CALIBRATING", "FAULT_READING", "FAULT_OVERTEMPERATURE",
           "EstimatorOptions", "ModelEstimator", "ANTI_WINDUP", "VariantController", "predicted_dR_per_K",
           "ControllerSpec", "CONTROLLERS", "PAPER_CONTROLLERS", "PREDICTIVE_CONTROLLERS", "build_controller",
           "angle_model_for", "predictive_angle_model", "split_models",
           "KalmanDesign", "design_kalman", "fibre_process_noise", "FIBRE_NOISE_FACTOR", "KalmanEstimatorBase",
           "TwoNodeEKF", "make_estimator", "make_kalman_controller", "EstimatorTrace", "replay",
           "AntagonisticConfig", "AntagonisticController", "make_antagonistic_controller",
           "MPCController", "make_mpc_controller", "PreviewController", "SinusoidReference", "SampledReference",
           "make_preview_controller"]

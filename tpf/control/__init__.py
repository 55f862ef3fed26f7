"""Controllers: the paper's PI controllers and their variants, estimators, and the one factory.

Controllers see the rig only through :mod:`tpf.rig.interface`; the closed loop
sees a controller only through :class:`Controller` (:mod:`tpf.control.interface`).
"""

from .interface import (FAULT_CALIBRATING, FAULT_NONE, FAULT_OVERTEMPERATURE, FAULT_READING, TRACE_FIELDS, TRACE_KEYS,
                        Controller, TemperatureEstimator)
from .pi import FF_PREVIOUS, EstimatedTemperatureController

__all__ = ["Controller", "TemperatureEstimator", "EstimatedTemperatureController", "FF_PREVIOUS", "TRACE_FIELDS",
           "TRACE_KEYS", "FAULT_NONE", "FAULT_CALIBRATING", "FAULT_READING", "FAULT_OVERTEMPERATURE"]

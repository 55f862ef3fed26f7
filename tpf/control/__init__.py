"""Controllers: the paper's PI controllers and their variants, estimators, and the factory."""

from .pi import (FAULT_CALIBRATING, FAULT_NONE, FAULT_OVERTEMPERATURE, FAULT_READING, FF_PREVIOUS, Controller,
                 EstimatedTemperatureController, feedback_controller, proposed_controller)

__all__ = ["Controller", "EstimatedTemperatureController", "FF_PREVIOUS", "FAULT_NONE", "FAULT_CALIBRATING",
           "FAULT_READING", "FAULT_OVERTEMPERATURE", "feedback_controller", "proposed_controller"]

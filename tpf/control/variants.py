"""Controller variants beyond the paper (section V.B): anti-windup and other feed-forward resistances, as entries of the
compiled controller's parameter vector (so batches run them too); both off, it is its parent."""

from __future__ import annotations

import math

from ..errors import ParameterError
from ..params import COPPER_TCR_PER_K, AngleModel, Bridge, ThermalModel
from .pi import CTRL_PARAMS, EstimatedTemperatureController

__all__ = ["ANTI_WINDUP", "FF_RESISTANCE", "VariantController", "predicted_dR_per_K"]

ANTI_WINDUP = ("none", "conditional", "back_calculation")
_AW, _TT, _FFR, _TCRDEN = (CTRL_PARAMS.index(k) for k in ("anti_windup", "tracking_time", "ff_resistance", "tcr_den"))
FF_RESISTANCE = ("measured", "zero", "predicted")


def predicted_dR_per_K(R_o: float, reference_C: float = 25.0, tcr_per_K: float = COPPER_TCR_PER_K) -> float:
    """Slope ``dR/dT`` [ohm/K] of the copper law at ``R_o`` taken at ``reference_C``: ``R_o a / (1 + a (T_ref - 20))``."""
    return R_o * tcr_per_K / (1.0 + tcr_per_K * (reference_C - 20.0))


class VariantController(EstimatedTemperatureController):
    """The paper's controller with ``anti_windup`` (:data:`ANTI_WINDUP`) and ``ff_resistance`` (:data:`FF_RESISTANCE`);
    other arguments as the parent's."""

    whole_sample_compiled = True

    def __init__(self, thermal: ThermalModel, angle: AngleModel, bridge: Bridge, *, anti_windup: str = "none",
                 tracking_time_s: float | None = None, ff_resistance: str = "measured", ff_reference_C: float = 25.0,
                 name: str | None = None, **kwargs) -> None:
        super().__init__(thermal, angle, bridge, **kwargs)
        if anti_windup not in ANTI_WINDUP:
            raise ParameterError(f"anti_windup must be one of {ANTI_WINDUP}, got {anti_windup!r}")
        if ff_resistance not in FF_RESISTANCE:
            raise ParameterError(f"ff_resistance must be one of {FF_RESISTANCE}, got {ff_resistance!r}")
        c = self.config
        if tracking_time_s is None:
            tracking_time_s = c.kp / c.ki if c.ki > 0 else math.inf
        if not tracking_time_s > 0:
            raise ParameterError(f"tracking_time_s must be > 0, got {tracking_time_s}")
        self.anti_windup, self.ff_resistance = anti_windup, ff_resistance
        self.tracking_time_s, self.ff_reference_C = float(tracking_time_s), float(ff_reference_C)
        p = self.params
        p[_AW], p[_TT] = ANTI_WINDUP.index(anti_windup), self.tracking_time_s
        p[_FFR], p[_TCRDEN] = FF_RESISTANCE.index(ff_resistance), 1.0 + COPPER_TCR_PER_K * (self.ff_reference_C - 20.0)
        if name is None:
            name = self.name + (f"+{anti_windup}" if anti_windup != "none" else "")
            name += f"(dR {ff_resistance})" if ff_resistance != "measured" else ""
        self.name = name

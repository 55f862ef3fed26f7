"""Controller variants beyond the paper: anti-windup and other feed-forward resistances.

:class:`VariantController` is the paper's
:class:`~tpf.control.EstimatedTemperatureController` with two extra choices,
both off by default (then it behaves exactly like its parent):

* ``anti_windup``: what the integral of eq. (9) does while eq. (13)
  saturates (section V.B of the paper discusses windup but uses a gain small
  enough not to need a cure):

  - ``"none"``: the paper's plain PI, the integral always runs;
  - ``"conditional"``: conditional integration (clamping): the integral is
    held at a sample where the demand ``V_d^2`` of eq. (12) lies outside
    ``[V_min^2, V_max^2]`` *and* the error drives it further out;
  - ``"back_calculation"``: the integral is bled by the saturation excess,
    ``I += dt (V_sat^2 - V_d^2) / (K_i T_t)`` after each sample, with
    tracking time ``T_t`` (default ``T_i = K_p / K_i``).

* ``ff_resistance``: which resistance eqs. (8) and (11) use. The paper uses
  the *measured* ``R_k`` ("the current change in resistance value is used
  ... to update the feed-forward model. This makes it possible for the
  controller to be robust for the change in temperature of the
  environment", section II.C):

  - ``"measured"``: the paper's, ``dR_k`` and ``R_k`` from eq. (14);
  - ``"zero"``: eq. (8) evaluated at the operating point, ``dR = 0`` and
    ``R = R_o``: the feed-forward no longer looks at the heater at all;
  - ``"predicted"``: the resistance the model expects on the desired
    trajectory, ``dR = R_o alpha dT_d / (1 + alpha (T_ref - 20))`` from the
    copper law with its handbook coefficient ``alpha`` and the ambient
    ``T_ref`` assumed at identification (25 degC): a feed-forward computed
    from the trajectory alone.

The batched simulator (:mod:`tpf.batch`) implements the same equations
vectorised; the tests check the two agree.
"""

from __future__ import annotations

import math

from .pi import EstimatedTemperatureController
from ..errors import ParameterError
from ..params import COPPER_TCR_PER_K, AngleModel, Bridge, ThermalModel

__all__ = ["ANTI_WINDUP", "FF_RESISTANCE", "VariantController", "predicted_dR_per_K"]

ANTI_WINDUP = ("none", "conditional", "back_calculation")
FF_RESISTANCE = ("measured", "zero", "predicted")


def predicted_dR_per_K(R_o: float, reference_C: float = 25.0, tcr_per_K: float = COPPER_TCR_PER_K) -> float:
    """Slope ``dR/dT`` [ohm/K] of the copper law at ``R_o``, taken at ``reference_C``.

    ``R(T) = R20 (1 + alpha (T - 20))`` with ``R(reference_C) = R_o`` gives
    ``dR/dT = R_o alpha / (1 + alpha (reference_C - 20))``. Works on arrays.
    """
    return R_o * tcr_per_K / (1.0 + tcr_per_K * (reference_C - 20.0))


class VariantController(EstimatedTemperatureController):
    """The paper's controller with optional anti-windup and feed-forward-resistance choices.

    Parameters
    ----------
    thermal, angle, bridge, **kwargs
        As for :class:`~tpf.control.EstimatedTemperatureController`
        (``feedforward``, ``config``, ``estimator``, ``ff_previous``, ...).
    anti_windup
        One of :data:`ANTI_WINDUP` (see the module docstring).
    tracking_time_s
        ``T_t`` of back-calculation [s]; default ``K_p / K_i``.
    ff_resistance
        One of :data:`FF_RESISTANCE` (see the module docstring).
    ff_reference_C
        Ambient assumed by the ``"predicted"`` resistance [degC].
    name
        Label of the controller in results (default: derived from the choices).
    """

    def __init__(self, thermal: ThermalModel, angle: AngleModel, bridge: Bridge, *,
                 anti_windup: str = "none", tracking_time_s: float | None = None,
                 ff_resistance: str = "measured", ff_reference_C: float = 25.0,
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
        self.anti_windup = anti_windup
        self.tracking_time_s = float(tracking_time_s)
        self.ff_resistance = ff_resistance
        self.ff_reference_C = float(ff_reference_C)
        if name is None:
            name = self.name
            if anti_windup != "none":
                name += f"+{anti_windup}"
            if ff_resistance != "measured":
                name += f"(dR {ff_resistance})"
        self.name = name

    def _pi(self, e: float, u_ff: float) -> float:
        """Eq. (9) with the anti-windup rule (the parent's plain PI for ``"none"``)."""
        if self.anti_windup == "none":
            return super()._pi(e, u_ff)
        dt, kp, ki = self._pi_consts
        v_min, v_max, _ = self._limits
        integral = self._integral + e * dt
        u_fb = kp * e + ki * integral  # eq. (9)
        vd2 = u_ff + u_fb  # eq. (12)
        if self.anti_windup == "conditional":
            # hold the integral while saturated and the error pushes deeper into saturation
            if (vd2 > v_max * v_max and e > 0.0) or (vd2 < v_min * v_min and e < 0.0):
                integral = self._integral
                u_fb = kp * e + ki * integral
        elif ki > 0.0:  # back-calculation: bleed the integral by the saturation excess
            sat = v_max * v_max if vd2 > v_max * v_max else (vd2 if vd2 > v_min * v_min else v_min * v_min)
            integral = integral + (sat - vd2) * dt / (ki * self.tracking_time_s)
        self._integral = integral
        return u_fb

    def _feedforward(self, dT_d: float, dT_est: float, dR: float, R: float) -> float:
        """Eqs. (8) and (11) with the chosen resistance (the parent's law, bounded by ``u_ff_limit``)."""
        if self.ff_resistance == "zero":
            r_o = self.estimator.R_o
            return super()._feedforward(dT_d, dT_est, 0.0, r_o)
        if self.ff_resistance == "predicted":
            r_o = self.estimator.R_o
            dR = predicted_dR_per_K(r_o, self.ff_reference_C) * dT_d
            return super()._feedforward(dT_d, dT_est, dR, r_o + dR)
        return super()._feedforward(dT_d, dT_est, dR, R)

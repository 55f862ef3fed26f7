"""The paper's temperature estimator (eq. 14, then eq. 7 run recursively), compiled over parameter and state vectors
(:data:`EST_PARAMS`, :data:`EST_STATE`) for single runs and batches."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._jit import njit_cached
from ..errors import ParameterError
from ..models import resistance_from_bridge_jit, thermal_rise_jit
from ..params import Bridge, ThermalModel, expect

__all__ = ["EstimatorOptions", "ModelEstimator", "R_O_METHODS", "INPUT_ALIGNMENTS", "estimator_start",
           "estimator_update", "EST_PARAMS", "EST_STATE"]

R_O_METHODS = ("rest_mean", "first_sample", "given")
INPUT_ALIGNMENTS = ("previous", "lagged")
_NAN = float("nan")
#: Layout of the compiled estimator's parameter vector and state vector (:func:`estimator_update`).
EST_PARAMS = ("b1", "b2", "b3", "b4", "b5", "R2", "R3", "R4", "v_clip", "plausible", "lagged", "v_rest", "n_rest",
              "r_o_given", "first")
EST_STATE = ("R", "dR", "R_o", "ready", "valid", "estimate", "prev", "lag", "v_o2", "sum", "count")
(B1, B2, B3, B4, B5, PR2, PR3, PR4, VCLIP, PLAUS, LAGGED, VREST, NREST, ROGIVEN, FIRST) = range(15)
(R, DR, RO, READY, VALID, EST, PREV, LAG, VO2, SUM, COUNT) = range(11)


@dataclass(frozen=True)
class EstimatorOptions:
    """Choices the paper leaves open: ``r_o_method`` (:data:`R_O_METHODS`: the mean of eq. (14) over the first
    ``rest_s`` s at V_min, the first reading, or ``r_o_ohm``) and ``input_alignment`` (:data:`INPUT_ALIGNMENTS`: eq.
    (7)'s input at step ``k`` the drive over ``[t_{k-1}, t_k]`` that excited ``R_k``, or one sample older)."""

    r_o_method: str = "rest_mean"
    rest_s: float = 4.0
    r_o_ohm: float | None = None
    input_alignment: str = "previous"

    def __post_init__(self) -> None:
        if self.r_o_method not in R_O_METHODS:
            raise ParameterError(f"r_o_method must be one of {R_O_METHODS}, got {self.r_o_method!r}")
        if self.input_alignment not in INPUT_ALIGNMENTS:
            raise ParameterError(f"input_alignment must be one of {INPUT_ALIGNMENTS}, got {self.input_alignment!r}")
        if self.r_o_method == "given" and not (self.r_o_ohm is not None and self.r_o_ohm > 0):
            raise ParameterError("r_o_method='given' needs r_o_ohm > 0")
        if not self.rest_s >= 0:
            raise ParameterError(f"rest_s must be >= 0, got {self.rest_s}")


@njit_cached
def _resistance(p, v_out, v_e):
    """Eq. (14), ``nan`` for a reading at an AD rail (or not a number) or an undriven bridge."""
    if not -p[VCLIP] < v_out < p[VCLIP]:
        return _NAN
    if v_e <= 0.0 or 2.0 * p[PR3] * v_out + p[PR4] * v_e == 0.0:
        return _NAN
    return resistance_from_bridge_jit(v_out, v_e, p[PR2], p[PR3], p[PR4])


@njit_cached
def _set_r_o(p, s, r_o):
    s[RO] = r_o
    v_o = p[VREST] * p[PR2] / (r_o + p[PR2])
    s[VO2] = v_o * v_o
    s[DR] = s[R] - r_o if s[R] == s[R] else 0.0
    s[READY] = 1.0


@njit_cached
def _accumulate(p, s, r):
    if r == r and r > 0:
        s[SUM] += r
        s[COUNT] += 1.0
    if s[COUNT] >= p[NREST]:
        _set_r_o(p, s, s[SUM] / s[COUNT])


@njit_cached
def estimator_start(p, s, v_out, v_e):
    """Begin a run with its first reading (:meth:`ModelEstimator.start`), in the state vector ``s``."""
    r = _resistance(p, v_out, v_e)
    valid = s[VALID]
    s[:] = 0.0
    s[R], s[RO], s[VALID] = r, _NAN, valid
    if p[ROGIVEN] == p[ROGIVEN]:
        _set_r_o(p, s, p[ROGIVEN])
    elif p[FIRST] != 0.0:
        _set_r_o(p, s, r)
    else:
        _accumulate(p, s, r)


@njit_cached
def estimator_update(p, s, v_out, v_e):
    """One reading (:meth:`ModelEstimator.update`): eq. (14), the plausibility check, eq. (7); returns ``dT_k``."""
    r = _resistance(p, v_out, v_e)
    s[R] = r
    if s[READY] == 0.0:
        _accumulate(p, s, r)
        s[VALID] = 1.0 if r == r else 0.0
        return 0.0
    r_o = s[RO]
    if not r > 0.0 or abs(r - r_o) > p[PLAUS] * r_o:
        s[VALID] = 0.0  # lost or absurd: hold the estimate, keep the last good dR
        return s[EST]
    s[VALID] = 1.0
    dR = s[DR] = r - r_o
    v = v_e * p[PR2] / (r + p[PR2])
    new = thermal_rise_jit(p[B1], p[B2], p[B3], p[B4], p[B5], s[PREV], dR, v * v - s[VO2])
    s[PREV] = new
    out = new
    if p[LAGGED] != 0.0:
        out, s[LAG] = s[LAG], new
    s[EST] = out
    return out


class ModelEstimator:
    """The paper's estimator, eq. (14) then eq. (7) (:func:`estimator_update`); ``|dR| > plausible_dR R_o``, ``R <= 0``,
    ``nan`` or a reading within 0.1 % of an AD rail is absurd and holds the estimate (``valid`` false)."""

    def __init__(self, thermal: ThermalModel, bridge: Bridge, v_rest: float, dt_s: float = 0.01,
                 options: EstimatorOptions | None = None, plausible_dR: float = 0.6, adc_range_V: float = 10.0) -> None:
        expect(thermal, ThermalModel, "ModelEstimator: thermal (eq. 7)")
        expect(bridge, Bridge, "ModelEstimator: bridge (the rig's rig.bridge)")
        if options is not None:
            expect(options, EstimatorOptions, "ModelEstimator: options")
        for name, value in (("v_rest", v_rest), ("dt_s", dt_s)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value < math.inf:
                raise ParameterError(f"ModelEstimator: {name} must be a number >= 0 ({'V' if name == 'v_rest' else 's'}), "
                                     f"got {value!r}")
        if not dt_s > 0:
            raise ParameterError(f"ModelEstimator: dt_s must be > 0 s, got {dt_s!r}")
        if abs(thermal.dt_s - dt_s) > 1e-12:
            raise ParameterError(f"ModelEstimator: the thermal model is for dt = {thermal.dt_s} s, the estimator "
                                 f"runs at {dt_s} s (rig.sample_period_s)")
        if not adc_range_V > 0:
            raise ParameterError(f"adc_range_V must be > 0, got {adc_range_V}")
        self.thermal, self.bridge, self.v_rest, self.dt_s = thermal, bridge, float(v_rest), float(dt_s)
        self._options = opt = options if options is not None else EstimatorOptions()
        n_rest = int(round(opt.rest_s / self.dt_s)) if opt.r_o_method == "rest_mean" else 0
        self.params = np.array([thermal.b1, thermal.b2, thermal.b3, thermal.b4, thermal.b5, bridge.R2_ohm,
                                bridge.R3_ohm, bridge.R4_ohm, 0.999 * adc_range_V, plausible_dR,
                                float(opt.input_alignment == "lagged"), self.v_rest, float(n_rest),
                                float(opt.r_o_ohm) if opt.r_o_method == "given" else _NAN,
                                float(opt.r_o_method == "first_sample" or n_rest <= 1)])
        self.state = np.zeros(len(EST_STATE))
        self.state[[RO, VALID]] = _NAN, 1.0

    # the settings live in ``params`` (the compiled update reads them there)
    options = property(lambda self: self._options, doc="The :class:`EstimatorOptions` (fixed at construction).")
    plausible_dR = property(lambda self: float(self.params[PLAUS]),
                            lambda self, v: self.params.__setitem__(PLAUS, float(v)),
                            doc="A reading with ``|dR|`` over this fraction of ``R_o`` is absurd.")
    R = property(lambda self: float(self.state[R]), doc="Resistance of the latest reading by eq. (14) [ohm].")
    dR = property(lambda self: float(self.state[DR]), doc="``R - R_o`` of the latest good reading [ohm].")
    R_o = property(lambda self: float(self.state[RO]), doc="The rest resistance [ohm] (``nan`` until measured).")
    ready = property(lambda self: bool(self.state[READY]), doc="Whether ``R_o`` is measured.")
    valid = property(lambda self: bool(self.state[VALID]), doc="Whether the latest reading was plausible.")
    estimate = property(lambda self: float(self.state[EST]), doc="The latest estimate [K].")

    def start(self, v_out: float, v_e: float) -> None:
        estimator_start(self.params, self.state, float(v_out), float(v_e))

    def update(self, v_out: float, v_e: float) -> float:
        return estimator_update(self.params, self.state, float(v_out), float(v_e))

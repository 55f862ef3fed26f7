"""Temperature estimators: the controller's view of the fibre's temperature.

An estimator turns each bridge reading into a temperature-rise estimate. The
interface, :class:`TemperatureEstimator`, is what both controllers use, so
another estimator (a Kalman filter, say) can take the place of the paper's.

:class:`ModelEstimator` is the paper's: eq. (14) for the resistance, then
eq. (7) run recursively, with no correction from the measurement noise.

Where the paper is silent, choices are named options (see
:class:`EstimatorOptions`): how ``R_o`` is taken, and which input eq. (7)
sees at step ``k``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import ParameterError
from ..params import Bridge, ThermalModel, expect
from .interface import TemperatureEstimator  # noqa: F401  (re-exported: the old path tpf.estimate had it)

__all__ = ["EstimatorOptions", "ModelEstimator", "R_O_METHODS", "INPUT_ALIGNMENTS"]  # TemperatureEstimator: tpf.control.interface

R_O_METHODS = ("rest_mean", "first_sample", "given")
INPUT_ALIGNMENTS = ("previous", "lagged")
_NAN = float("nan")


@dataclass(frozen=True)
class EstimatorOptions:
    """Choices the paper leaves open.

    Attributes
    ----------
    r_o_method
        How ``R_o`` (``dR = R - R_o``) is taken:
        ``"rest_mean"`` (default) the mean of eq. (14) over the rest period
        at the start of a run (``rest_s``), when the drive is V_min and the
        fibre at ambient; ``"first_sample"`` the first reading alone (at
        V_min the bridge signal is weak, so this is noisy by about 2 K);
        either way eq. (14) is given the *commanded* drive, and at 0.1 V one
        count of the DA board is 1 % of it, so the rest resistance reads
        about 0.014 ohm low on the virtual rig (a constant offset that
        ``dR`` cancels, and the identified model was fitted with);
        ``"given"`` a value passed in (``r_o_ohm``), e.g. from the
        identification data.
    rest_s
        Length of the rest period for ``"rest_mean"`` [s]. The controllers
        hold V_min during it.
    r_o_ohm
        ``R_o`` for ``"given"``.
    input_alignment
        Which input eq. (7) sees at step ``k``: ``"previous"`` (default) the
        drive applied during ``[t_{k-1}, t_k]``, the one that heated the
        fibre to ``dT_k`` and excited the bridge reading ``R_k``;
        ``"lagged"`` the estimate is one sample old (the estimate used at
        ``k`` is that of ``k - 1``), as if eq. (7) ran after the command.
    """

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


class ModelEstimator:
    """The paper's estimator: eq. (14), then eq. (7) run recursively.

    Use: ``start(first.v_out, v_min)`` with the first reading, then at every
    sample ``dT = update(reading.v_out, v_prev)`` [K], ``v_prev`` being the
    drive commanded at the previous sample (the one that excited the bridge)
    [V]. After ``update``, ``R`` [ohm] (eq. 14) and ``dR = R - R_o`` [ohm]
    are the measured resistance and its change (the feed-forward of eq. 8
    needs them), ``ready`` is false while ``R_o`` is being measured (the
    rest period), ``valid`` false for a lost or absurd reading (the estimate
    is then held; :func:`tpf.control.interlock_fault` turns both into fault
    codes).

    Parameters
    ----------
    thermal
        Identified ``b1..b5``.
    bridge
        The sensing module's resistors.
    v_rest
        The rest drive (V_min), which defines ``V_o``.
    dt_s
        Sampling period (to count the rest samples).
    options
        See :class:`EstimatorOptions`.
    plausible_dR
        A reading whose ``|dR|`` exceeds this fraction of ``R_o`` (or that is
        not a number, or gives ``R <= 0``) is *absurd*: ``valid`` turns false
        and the estimate is held. 0.6 covers -150..+150 K of copper.
    adc_range_V
        Input range of the AD board (+/-10 V). A reading within 0.1 % of a
        rail is clipped, so eq. (14) on it is meaningless: it is absurd too.
        (With these resistors the amplifier reaches the rail for drives above
        about 5.2 V, so a V_max that high would otherwise blind the estimate.)
    """

    def __init__(self, thermal: ThermalModel, bridge: Bridge, v_rest: float, dt_s: float = 0.01,
                 options: EstimatorOptions | None = None, plausible_dR: float = 0.6,
                 adc_range_V: float = 10.0) -> None:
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
        self.thermal = thermal
        self.bridge = bridge
        self.v_rest = float(v_rest)
        self.dt_s = float(dt_s)
        self.options = options if options is not None else EstimatorOptions()
        self.plausible_dR = plausible_dR
        if not adc_range_V > 0:
            raise ParameterError(f"adc_range_V must be > 0, got {adc_range_V}")
        self._v_clip = 0.999 * adc_range_V
        self._b = (thermal.b1, thermal.b2, thermal.b3, thermal.b4, thermal.b5)
        self._r2 = bridge.R2_ohm
        self._r3x2 = 2.0 * bridge.R3_ohm
        self._r4 = bridge.R4_ohm
        self._bridge_consts = (self._v_clip, self._r3x2, self._r4, self._r2)
        self._lagged = self.options.input_alignment == "lagged"
        self.R = self.dR = self.estimate = 0.0
        self.R_o = float("nan")
        self.ready = False
        self.valid = True
        self._prev_out = self._lag = 0.0

    # eq. (14), inlined for speed
    def _resistance(self, v_out: float, v_e: float) -> float:
        clip, r3x2, r4, r2 = self._bridge_consts
        if not -clip < v_out < clip:  # at an AD rail (or not a number): no resistance to be had
            return _NAN
        den = r3x2 * v_out + r4 * v_e
        if den == 0.0 or v_e <= 0.0:
            return _NAN
        return (r4 * v_e - r3x2 * v_out) / den * r2

    def start(self, v_out: float, v_e: float) -> None:
        """Begin a run with its first reading."""
        opt = self.options
        self._lagged = opt.input_alignment == "lagged"
        R = self._resistance(v_out, v_e)
        self.R = R
        self.estimate = 0.0
        self._prev_out = 0.0
        self._lag = 0.0
        self._n_rest = int(round(opt.rest_s / self.dt_s)) if opt.r_o_method == "rest_mean" else 0
        self._sum = 0.0
        self._count = 0
        if opt.r_o_method == "given":
            self._set_r_o(float(opt.r_o_ohm))
        elif opt.r_o_method == "first_sample" or self._n_rest <= 1:
            self._set_r_o(R)
        else:
            self.ready = False
            self._accumulate(R)

    def _set_r_o(self, r_o: float) -> None:
        self.R_o = r_o
        v_o = self.v_rest * self._r2 / (r_o + self._r2)
        self._v_o2 = v_o * v_o
        self.dR = self.R - r_o if self.R == self.R else 0.0
        self.ready = True

    def _accumulate(self, R: float) -> None:
        if R == R and R > 0:
            self._sum += R
            self._count += 1
        if self._count >= self._n_rest:
            self._set_r_o(self._sum / self._count)

    def update(self, v_out: float, v_e: float) -> float:
        """Process one reading; return the temperature-rise estimate ``dT_k`` [K]."""
        R = self._resistance(v_out, v_e)
        self.R = R
        if not self.ready:
            self._accumulate(R)
            self.valid = R == R
            return 0.0
        r_o = self.R_o
        if not (R > 0.0) or abs(R - r_o) > self.plausible_dR * r_o:
            self.valid = False  # lost or absurd: hold the estimate, keep the last good dR
            return self.estimate
        self.valid = True
        dR = R - r_o
        self.dR = dR
        v = v_e * self._r2 / (R + self._r2)
        dV2 = v * v - self._v_o2
        b1, b2, b3, b4, b5 = self._b
        new = b1 * self._prev_out + b2 * dR + b3 * dV2 + b4 * dR * dR + b5 * dR * dV2
        self._prev_out = new
        if self._lagged:
            out, self._lag = self._lag, new
        else:
            out = new
        self.estimate = out
        return out

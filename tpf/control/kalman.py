"""Kalman-filter temperature estimators (issue 4), built on :mod:`filterpy`.

The paper estimates the temperature with eq. (7) alone: the model is driven by
the measured resistance and the input, and the measurement never corrects it.
Suzuki et al. [13] and Schimmack et al. [15] used Kalman filters instead. This
module adds two, both implementing :class:`tpf.control.estimate.TemperatureEstimator`,
so either controller of :mod:`tpf.control` accepts them:

* :class:`OneNodeKalmanEstimator` -- a linear :class:`filterpy.kalman.KalmanFilter`
  on eq. (7)'s single thermal state. Its prediction *is* eq. (7): the input is
  the Joule power in the Taylor form of eq. (6) (``u = [dR, dV2, dR^2,
  dR dV2]``, ``B = [b2, b3, b4, b5]``); the measurement is the bridge's
  resistance change, ``dR = R_o alpha' dT``.
* :class:`TwoNodeEKF` -- a :class:`filterpy.kalman.ExtendedKalmanFilter` on a
  two-node model, the copper winding (*w*, what the bridge measures) and the
  nylon fibre (*f*, what twists). The Joule power ``P(V^2, R) = V^2 R/(R +
  R2)^2`` depends on the winding's own temperature through copper's
  resistance, so the prediction is nonlinear in the state; the filter
  linearises it at every step. Its estimate is the fibre's rise.

Where the numbers come from (nothing is tuned against the tests):

* **Measurement noise** -- the instruments' specification
  (:class:`tpf.params.Instruments`): the bridge noise and the AD board's
  quantisation, ``sigma_V^2 = sigma_n^2 + lsb^2/12``, propagated through
  eq. (14), ``sigma_R = |dR/dV_out| sigma_V`` with ``dR/dV_out = -4 R2 R3 R4
  V_e / (2 R3 V_out + R4 V_e)^2``. It scales as ``1/V_e^2``: about
  ``(0.05 K)^2`` of winding temperature at 4 V, ``(2 K)^2`` at V_min. It is
  evaluated at every step, for the drive that excited that reading.
* **The drive that excited the bridge** -- the DA board and amplifier of the
  specification quantise the command to ``lsb = 20 V / 2^16 * 3.5 = 1.07 mV``;
  at ``V_min = 0.1 V`` that is a 0.4 % error of ``V_e``, which eq. (14) turns
  into a 4 K error of the winding temperature (:class:`SensorModel`).
* **The amplifier's offset** -- identified with the two-node model from the
  identification trials (it shows as a jump of eq. (14) whenever the
  excitation changes), :func:`identify_two_node`.
* **The two-node model** -- fitted by output error to the winding temperature
  the bridge measured in the identification trials (:func:`identify_two_node`),
  with inverse-variance weights from the specification.
* **Process noise** -- from the identification residuals
  (:func:`process_noise_from_residuals`, :func:`one_node_process_noise`):
  white noise on the model's input whose response through the model's own
  dynamics has the residuals' lag-one autocovariance (which white
  measurement noise does not bias).
* **The reference** -- ``R_o`` is a mean over the rest period at V_min,
  where a reading is worth about 2 K; its error, ``sigma_R(V_min) /
  sqrt(n_rest)`` by the specification, is a third state of the two-node
  filter, resolved at the first strong excitation.

The controller built by :func:`make_kalman_controller` is the paper's proposed
controller, feed-forward of eqs. (8) and (11) included, with the two-node
filter's fibre estimate in place of eq. (7) in the feedback of eqs. (9)-(10);
:func:`estimation_rms_K` scores both estimators over the tracking runs. The
book's chapter "A Kalman-filter estimator" measures what the filters buy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter, KalmanFilter
from scipy import linalg, optimize, signal

from .pi import EstimatedTemperatureController
from ..data.schema import IdentificationData, read_directory
from ..errors import DataError, FitError, ParameterError, ProvenanceError
from .estimate import EstimatorOptions, ModelEstimator
from ..identify import IdentificationResult, PreparedTrial, _rest_rows, fit_angle, prepare_trial
from ..models import bridge_resistance, simulate_angle, simulate_thermal
from ..params import COPPER_TCR_PER_K, AngleModel, Bridge, ControllerConfig, Instruments, ThermalModel, expect

__all__ = [
    "FILTERS",
    "SensorModel",
    "TwoNodeModel",
    "TwoNodeFit",
    "KalmanDesign",
    "fibre_process_noise",
    "OneNodeKalmanEstimator",
    "TwoNodeEKF",
    "identify_two_node",
    "process_noise_from_residuals",
    "one_node_process_noise",
    "design_kalman",
    "FIBRE_NOISE_FACTOR",
    "make_estimator",
    "make_kalman_controller",
    "EstimatorTrace",
    "replay",
]

#: The filters :func:`make_estimator` builds.
FILTERS = ("ekf", "kf")


# --------------------------------------------------------------------------- sensor
@dataclass(frozen=True)
class SensorModel:
    """What one bridge reading is worth: eq. (14) with the instruments' specification.

    Attributes
    ----------
    bridge
        The sensing module's resistors (eq. 14).
    noise_V
        Bridge noise at the AD input [V rms] (``Instruments.bridge_noise_V``).
    adc_lsb_V
        One AD count [V]; its quantisation adds ``lsb^2/12`` of variance.
    dac_lsb_V
        One DA count referred to the amplifier output [V]: the drive the
        bridge really sees is the command rounded to it.
    offset_V
        Amplifier offset [V], subtracted from ``V_out`` before eq. (14)
        (identified, :func:`identify_two_node`; 0 if unknown).
    tcr_per_K
        Temperature coefficient of the heater's copper at 20 degC.
    ambient_C
        Temperature at which ``R_o`` is taken (the chamber's), which refers
        the coefficient to ``R_o``: ``dR = R_o alpha/(1 + alpha (T_a - 20)) dT``.
    """

    bridge: Bridge
    noise_V: float
    adc_lsb_V: float
    dac_lsb_V: float
    offset_V: float = 0.0
    tcr_per_K: float = COPPER_TCR_PER_K
    ambient_C: float = 25.0

    def __post_init__(self) -> None:
        for name in ("noise_V", "adc_lsb_V", "dac_lsb_V", "offset_V", "tcr_per_K", "ambient_C"):
            if not math.isfinite(getattr(self, name)):
                raise ParameterError(f"SensorModel.{name} must be finite")
        if self.noise_V < 0 or self.adc_lsb_V < 0 or self.dac_lsb_V < 0 or not self.tcr_per_K > 0:
            raise ParameterError("SensorModel: noise and resolutions must be >= 0 and the TCR > 0")

    @classmethod
    def from_instruments(cls, bridge: Bridge, instruments: Instruments | None = None, offset_V: float = 0.0,
                         ambient_C: float = 25.0, tcr_per_K: float = COPPER_TCR_PER_K) -> "SensorModel":
        """Build from a specification sheet (:class:`~tpf.params.Instruments`, default the nominal one)."""
        ins = instruments if instruments is not None else Instruments()
        return cls(bridge=bridge, noise_V=ins.bridge_noise_V, adc_lsb_V=ins.adc_lsb_V, dac_lsb_V=ins.dac_lsb_V,
                   offset_V=offset_V, tcr_per_K=tcr_per_K, ambient_C=ambient_C)

    @property
    def voltage_variance_V2(self) -> float:
        """Variance of one AD reading of ``V_out``: ``sigma_n^2 + lsb^2/12`` [V^2]."""
        return self.noise_V**2 + self.adc_lsb_V**2 / 12.0

    def applied_drive(self, v_cmd):
        """The drive the amplifier applies for a command: rounded to one DA count (0 if not positive).

        The amplifier's voltage and current limits (35 V, 3 A) are far above
        ``V_max`` and are not modelled.
        """
        v = np.asarray(v_cmd, dtype=float)
        lsb = self.dac_lsb_V
        out = np.where(v > 0, np.floor(v / lsb + 0.5) * lsb if lsb > 0 else v, 0.0)
        return float(out) if out.ndim == 0 else out

    def resistance(self, v_out, v_cmd):
        """Eq. (14) on the offset-corrected reading with the applied drive [ohm]."""
        return bridge_resistance(np.asarray(v_out, dtype=float) - self.offset_V, self.applied_drive(v_cmd),
                                 self.bridge)

    def resistance_variance(self, v_out, v_cmd):
        """Variance of :meth:`resistance` [ohm^2]: ``(dR/dV_out)^2 sigma_V^2`` (eq. 14 differentiated)."""
        b = self.bridge
        ve = self.applied_drive(v_cmd)
        den = 2.0 * b.R3_ohm * (np.asarray(v_out, dtype=float) - self.offset_V) + b.R4_ohm * ve
        slope = 4.0 * b.R2_ohm * b.R3_ohm * b.R4_ohm * ve / (den * den)
        return slope * slope * self.voltage_variance_V2

    def ohm_per_K(self, R_o: float) -> float:
        """``dR/dT`` of the heater at ``R_o``: ``R_o alpha / (1 + alpha (T_a - 20))`` [ohm/K]."""
        a = self.tcr_per_K
        return R_o * a / (1.0 + a * (self.ambient_C - 20.0))


# --------------------------------------------------------------------------- two-node model
@dataclass(frozen=True)
class TwoNodeModel:
    """Winding and fibre as two thermal nodes: eq. (5) split in two.

    ``C_w dT_w/dt = P(V^2, R) - G_w dT_w - G_wf (dT_w - dT_f)``

    ``C_f dT_f/dt = G_wf (dT_w - dT_f)``

    with rises ``dT`` above the rest state, ``P`` the Joule power above its
    rest value and ``R = R_o + R_o alpha' dT_w``. All losses to the chamber
    are lumped into the winding's ``G_w``: the winding covers the fibre, and
    from the bridge signal alone the fibre's own small loss cannot be told
    apart from the winding's (five conductances and capacities, four
    identifiable coefficients of the power-to-winding transfer function).
    With one node, ``C_v = C_w + C_f`` and ``alpha S_c = G_w`` give eq. (5).

    Attributes
    ----------
    C_w_J_per_K, C_f_J_per_K
        Heat capacities of winding and fibre.
    G_w_W_per_K
        Loss conductance of the wound fibre to the chamber.
    G_wf_W_per_K
        Contact conductance between winding and fibre.
    dt_s
        Sampling period of the discrete model.
    """

    C_w_J_per_K: float
    G_w_W_per_K: float
    G_wf_W_per_K: float
    C_f_J_per_K: float
    dt_s: float = 0.01

    def __post_init__(self) -> None:
        for name in ("C_w_J_per_K", "G_w_W_per_K", "G_wf_W_per_K", "C_f_J_per_K", "dt_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ParameterError(f"TwoNodeModel.{name} must be finite and > 0, got {v!r}")

    def continuous(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A_c, B_c)`` of ``x' = A_c x + B_c P`` with ``x = [dT_w, dT_f]``."""
        cw, cf, gw, gwf = self.C_w_J_per_K, self.C_f_J_per_K, self.G_w_W_per_K, self.G_wf_W_per_K
        a = np.array([[-(gw + gwf) / cw, gwf / cw], [gwf / cf, -gwf / cf]])
        return a, np.array([1.0 / cw, 0.0])

    def discrete(self) -> tuple[np.ndarray, np.ndarray]:
        """Zero-order-hold discretisation: ``x_k = A x_{k-1} + B P_k`` (``P_k`` held over ``[t_{k-1}, t_k]``).

        ``A = exp(A_c dt)`` and ``B = int_0^dt exp(A_c s) ds B_c``, exactly,
        both from one matrix exponential of ``[[A_c, B_c], [0, 0]] dt``
        (no inverse: it holds also where the two time constants nearly
        coincide or one is far shorter than ``dt``).
        """
        a, b = self.continuous()
        m = np.zeros((3, 3))
        m[:2, :2] = a * self.dt_s
        m[:2, 2] = b * self.dt_s
        e = linalg.expm(m)
        ad, bd = e[:2, :2], e[:2, 2]
        if not (np.isfinite(ad).all() and np.isfinite(bd).all()):
            raise FitError(f"the two-node model {self} has no finite discretisation")
        return ad, bd

    def time_constants_s(self) -> tuple[float, float]:
        """The two time constants, slow first (cooling; winding-fibre exchange)."""
        lam = np.sort(np.abs(np.linalg.eigvals(self.continuous()[0])))
        return float(1.0 / lam[0]), float(1.0 / lam[1])

    def simulate(self, power_W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Winding and fibre rises [K] for a power sequence above rest [W], from rest."""
        return self.simulate_many([power_W])[0]

    def simulate_many(self, powers: Sequence[np.ndarray], fibre: bool = True) -> list[tuple[np.ndarray, np.ndarray | None]]:
        """:meth:`simulate` for several records, discretising once (``fibre=False``: winding only, ``None``)."""
        a, b = self.discrete()
        num, den = signal.ss2tf(a, b[:, None], np.eye(2), np.zeros((2, 1)))
        # ss2tf describes x_{k+1} = A x_k + B u_k; here P_k acts on x_k, one sample earlier
        nw, nf = num[0][1:], num[1][1:]
        out = []
        for p in powers:
            p = np.asarray(p, dtype=float)
            out.append((signal.lfilter(nw, den, p), signal.lfilter(nf, den, p) if fibre else None))
        return out

    @property
    def steady_gain_K_per_W(self) -> float:
        """Steady rise per watt, ``1/G_w`` (both nodes)."""
        return 1.0 / self.G_w_W_per_K


# --------------------------------------------------------------------------- identification
@dataclass(frozen=True)
class TwoNodeFit:
    """The two-node model identified from step trials, and its residuals.

    Attributes
    ----------
    model
        The identified :class:`TwoNodeModel`.
    offset_V
        Identified amplifier offset.
    residual_K
        Per trial: simulated minus bridge-measured winding rise [K].
    sigma_K
        Per trial: the measurement's standard deviation per sample from the
        specification [K] (``sigma_R / (R_o alpha')``).
    fibre_K
        Per trial: the model's simulated fibre rise [K].
    names
        Trial file names.
    chi2_per_sample
        Mean of ``(residual/sigma)^2``; 1 would mean the residual is all
        measurement noise.
    reference_error_K
        Per trial: the error of its rest-mean ``R_o`` [K], fitted (each
        trial's rest mean has its own noise, about 0.09 K at V_min; left in,
        it would bias the model).
    """

    model: TwoNodeModel
    offset_V: float
    residual_K: tuple[np.ndarray, ...] = field(repr=False)
    sigma_K: tuple[np.ndarray, ...] = field(repr=False)
    fibre_K: tuple[np.ndarray, ...] = field(repr=False)
    excitation_V: tuple[np.ndarray, ...] = field(repr=False)
    names: tuple[str, ...] = field(repr=False)
    chi2_per_sample: float = float("nan")
    reference_error_K: tuple[float, ...] = field(default=(), repr=False)

    def rms_K(self, min_drive_V: float = 0.0) -> float:
        """RMS residual over samples whose excitation is at least ``min_drive_V``."""
        e = np.concatenate([r[v >= min_drive_V] for r, v in zip(self.residual_K, self.excitation_V)])
        return float(np.sqrt(np.mean(e * e)))


def _trial_signals(trial, sensor: SensorModel, v_rest: float):
    """One trial's signals for the two-node fit.

    Returns the power above rest [W], the bridge-measured winding rise [K],
    its standard deviation from the specification [K], the applied drive
    [V], and two sensitivities to an amplifier offset ``b``: the rise becomes
    ``(rise + b d) / (1 + b e)`` (``d`` from eq. 14's slope, ``e`` from
    ``R_o``'s, which also scales ``dR/dT``). To first order in ``b`` this is
    exact to about 1e-3 of the offset's effect, so the fit can vary the
    offset without recomputing eq. (14).
    """
    v_cmd = trial.excitation(v_rest)
    R = sensor.resistance(trial.v_out_V, v_cmd)
    if not np.isfinite(R).all() or (R <= 0).any():
        raise DataError(f"{trial.name}: eq. (14) gives a non-positive resistance")
    n = _rest_rows(trial.v_in_V)
    R_o = float(np.mean(R[:n]))
    k = sensor.ohm_per_K(R_o)
    ve = sensor.applied_drive(v_cmd)
    s = R + sensor.bridge.R2_ohm
    power = ve * ve * R / (s * s)
    power = power - np.mean(power[:n])
    var = sensor.resistance_variance(trial.v_out_V, v_cmd)
    # dR/dV_out = -sqrt(var / var_V): the reading's offset b moves R by +sqrt(.) b, R_o by its rest mean
    slope = np.sqrt(var / sensor.voltage_variance_V2)
    rest = float(np.mean(slope[:n]))
    return power, (R - R_o) / k, np.sqrt(var) / k, ve, (slope - rest) / k, rest / R_o


def _as_data(source: IdentificationData | str | Path) -> IdentificationData:
    return source if isinstance(source, IdentificationData) else read_directory(Path(source))


def _cannot_fit(data: IdentificationData, reason: object) -> FitError:
    return FitError(f"{data.directory}: the two-node model of the Kalman filter cannot be fitted to these records "
                    f"({reason}); no Kalman design can be made from them: use the proposed controller (eq. 7), "
                    f"or pass a KalmanDesign made elsewhere (design=)")


def identify_two_node(source: IdentificationData | str | Path, instruments: Instruments | None = None,
                      initial: TwoNodeModel | None = None) -> TwoNodeFit:
    """Fit :class:`TwoNodeModel` and the amplifier offset to step trials (output error).

    For each trial the winding's rise is read from the bridge by eq. (14)
    (offset-corrected, with the applied drive, ``R_o`` the rest mean) and the
    power ``P = V_e^2 R/(R + R2)^2`` from the same reading. The model is
    simulated from the power and its winding node compared with the measured
    rise; the squared errors, weighted by the specification's variance of
    each sample (so a reading at V_min counts 1/1600 of one at 4 V: it is
    40 times noisier), are minimised over ``C_w, G_w, G_wf, C_f`` (in
    logarithms, so they stay positive) and the offset. The offset shows in
    the data because eq. (14) turns it into a resistance error proportional
    to ``1/V_e``: a jump whenever the excitation changes. Each trial's
    reference ``R_o`` is a rest mean with its own noise; that error shifts
    the whole trial and is fitted too (in closed form for given model
    parameters, variable projection).

    Parameters
    ----------
    source
        A directory in the data schema (:mod:`tpf.data`) or data already read.
    instruments
        The specification (default the nominal :class:`~tpf.params.Instruments`).
    initial
        Start of the search (default: 10 mJ/K, 6 mW/K, 30 mW/K, 5 mJ/K, no offset;
        round values for the paper's wire and fibre).
    """
    data = _as_data(source)
    info = data.rig
    if not data.trials:
        raise DataError(f"{data.directory}: no trials to fit")
    dt = info.sample_period_s
    sensor = SensorModel.from_instruments(info.bridge, instruments, ambient_C=info.ambient_C)
    init = initial if initial is not None else TwoNodeModel(0.01, 0.006, 0.03, 0.005, dt)
    sig0 = [_trial_signals(t, sensor, info.v_min_V) for t in data.trials]
    power = [s[0] for s in sig0]
    wire0 = [s[1] for s in sig0]
    inv_sigma = [1.0 / s[2] for s in sig0]
    dwire = [s[4] for s in sig0]
    drel = [s[5] for s in sig0]
    scale = 1e-4  # the offset is searched in units of 0.1 mV

    w2 = [i * i for i in inv_sigma]

    def residuals(p):
        with np.errstate(over="ignore"):   # a trial step far out: inf parameters, refused by the model's check
            params = np.exp(p[:4])
        model = TwoNodeModel(*params, dt_s=dt)
        b = p[4] * scale
        sims = model.simulate_many(power, fibre=False)
        out = []
        for (w, _), m0, dm, e, isg, ww in zip(sims, wire0, dwire, drel, inv_sigma, w2):
            d = w - (m0 + b * dm) / (1.0 + b * e)
            beta = float(np.dot(d, ww) / np.sum(ww))  # the trial's reference error, projected out
            out.append((d - beta) * isg)
        return np.concatenate(out)

    x0 = np.r_[np.log([init.C_w_J_per_K, init.G_w_W_per_K, init.G_wf_W_per_K, init.C_f_J_per_K]), 0.0]
    try:
        sol = optimize.least_squares(residuals, x0, diff_step=1e-4)
        if not sol.success:
            raise _cannot_fit(data, f"the fit did not converge: {sol.message}")
        model = TwoNodeModel(*map(float, np.exp(sol.x[:4])), dt_s=dt)
        model.discrete()
    except (np.linalg.LinAlgError, FloatingPointError, ParameterError, ValueError) as exc:
        if isinstance(exc, FitError):
            raise
        raise _cannot_fit(data, f"{type(exc).__name__}: {exc}") from None
    offset = float(sol.x[4] * scale)
    # final residuals with eq. (14) evaluated exactly at the identified offset, each trial's
    # reference error removed as in the fit
    sensor = replace(sensor, offset_V=offset)
    final = [_trial_signals(t, sensor, info.v_min_V) for t in data.trials]
    sims = model.simulate_many([f[0] for f in final])
    res, betas = [], []
    for (w, _), f in zip(sims, final):
        d = w - f[1]
        ww = 1.0 / (f[2] * f[2])
        beta = float(np.dot(d, ww) / np.sum(ww))
        res.append(d - beta)
        betas.append(beta)
    res = tuple(res)
    sig = tuple(f[2] for f in final)
    chi2 = float(np.mean(np.concatenate([(r / s) ** 2 for r, s in zip(res, sig)])))
    # a fit that explains nothing is no model: the residual where the bridge reads well (drive >= 1 V)
    # must be well below the rise it measured there
    strong = [f[3] >= 1.0 for f in final]
    rise = np.concatenate([f[1][m] for f, m in zip(final, strong)])
    miss = np.concatenate([r[m] for r, m in zip(res, strong)])
    if rise.size == 0 or not np.sqrt(np.mean(miss * miss)) < 0.5 * np.sqrt(np.mean(rise * rise)):
        raise _cannot_fit(data, "the fitted model does not explain the winding's rise the bridge measured "
                                "(residual RMS at drives >= 1 V not below half the measured rise)")
    longest = max(float(t.time_s[-1] - t.time_s[0]) for t in data.trials)
    slow = model.time_constants_s()[0]
    if not slow < 10.0 * longest:
        raise _cannot_fit(data, f"its slow time constant, {slow:.3g} s, is not identified by records of at most "
                                f"{longest:.0f} s")
    return TwoNodeFit(model=model, offset_V=offset, residual_K=res, sigma_K=sig,
                      fibre_K=tuple(f for _, f in sims), excitation_V=tuple(f[3] for f in final),
                      names=tuple(t.name for t in data.trials), chi2_per_sample=chi2,
                      reference_error_K=tuple(betas))


def _weighted_lag1(residuals: Sequence[np.ndarray], sigmas: Sequence[np.ndarray]) -> float:
    """Inverse-variance weighted lag-one autocovariance, pooled over records."""
    num = den = 0.0
    for e, s in zip(residuals, sigmas):
        w = 1.0 / (s[1:] * s[:-1]) ** 2
        num += float(np.sum(w * e[1:] * e[:-1]))
        den += float(np.sum(w))
    return num / den


def process_noise_from_residuals(fit: TwoNodeFit) -> float:
    """Variance ``q_P`` [W^2 per step] of white noise on the two-node model's power input.

    If the model's error were its response to white input noise ``w_k`` of
    variance ``q_P``, ``x_k = A x_{k-1} + B (P_k + w_k)``, the winding
    residual would have the lag-one autocovariance
    ``gamma(1) = q_P c A Sigma c^T`` with ``Sigma = A Sigma A^T + B B^T`` and
    ``c = [1, 0]``. White measurement noise adds nothing to ``gamma(1)``,
    so it is estimated from the residuals directly; samples are weighted by
    the inverse product of their specified variances (the V_min readings are
    too noisy to say much about the model's error).
    """
    a, b = fit.model.discrete()
    sigma = linalg.solve_discrete_lyapunov(a, np.outer(b, b))
    gain = float((a @ sigma)[0, 0])
    g1 = _weighted_lag1(fit.residual_K, fit.sigma_K)
    if not g1 > 0:
        raise DataError(f"the residuals' lag-one autocovariance is {g1:.3g} K^2: no model error to speak of")
    return g1 / gain


def one_node_process_noise(thermal: ThermalModel, trials: Sequence[PreparedTrial]) -> float:
    """Variance ``q`` [K^2 per step] of white noise on eq. (7)'s state, from its identification residuals.

    The residual of eq. (7)'s output-error simulation against the camera
    (:func:`tpf.identify.evaluate`) is, for white state noise of variance
    ``q``, an AR(1) process with ``gamma(1) = q b1 / (1 - b1^2)``; the
    camera's white noise does not bias ``gamma(1)``.
    """
    num = den = 0.0
    for p in trials:
        e = simulate_thermal(thermal, p.dR, p.dV2) - p.dT
        num += float(np.sum(e[1:] * e[:-1]))
        den += len(e) - 1
    g1 = num / den
    if not g1 > 0:
        raise DataError(f"eq. (7)'s residuals have lag-one autocovariance {g1:.3g} K^2")
    b1 = thermal.b1
    return g1 * (1.0 - b1 * b1) / b1


#: Median of |N(0, 1)|: the median normalised error of a consistent estimate.
_MEDIAN_ABS_NORMAL = 0.6744897501960817

#: Factor on the fibre's process noise of the median rule (:func:`fibre_process_noise`), chosen on runs
#: that are never scored: tracking runs of the Kalman controller at 0.04 and 0.08 Hz on noise seeds
#: 101-110. Of the factors 1, 1.4 and 2 it is the smallest whose 2-sigma band covers the true fibre
#: rise in at least 0.95 of the scored samples on average at both frequencies and in at least 0.90 on
#: every run (measured: 1 gives 0.94 / 0.96, lowest run 0.88; 1.4 gives 0.98 / 0.99, lowest 0.95;
#: 2 gives 0.99 / 1.00). See :func:`design_kalman` for why the rule alone is too narrow.
FIBRE_NOISE_FACTOR = 1.4


def fibre_process_noise(design: "KalmanDesign", source: IdentificationData | str | Path,
                        trials: Sequence[PreparedTrial], voltages: Sequence[float] = (4.0, 3.6, 3.0, 2.4, 1.8),
                        trial_number: int | None = None, bounds_K2: tuple[float, float] = (1e-6, 1e-1)) -> float:
    """Process noise ``q_f`` [K^2 per step] on the fibre node, from the identification records' encoder.

    The bridge sees only the winding, so the innovations cannot size the
    winding-fibre model's error. The identification records can: their
    encoder angle, through eq. (1) refitted on the fibre
    (``design.angle_fibre``), is a reading of the fibre's temperature,
    ``e_k = (theta_k - theta_hat_k(fibre estimate)) / (c/k_s)`` [K]. The
    filter is replayed on those records (the encoder is used here only, never
    by a controller) and ``q_f`` is chosen, by bisection in ``log q_f``,
    so that the median of ``|e_k| / sigma_k`` is that of a standard normal
    variable (0.674). The median, not the mean square, because ``e_k`` also
    holds eq. (1)'s own error, which is large only at the steps' edges
    (heavy tails); the mean-square rule sized on it gives a band about twice
    too wide.

    Every trial at the given voltages is used (15 records with Table I). On
    one trial per voltage the median is itself noisy: sized on five records,
    the band covered the truth in 0.87 and 0.91 of the samples on average
    over tracking runs at 0.04 and 0.08 Hz (seeds 101-110), down to 0.81 on
    one seed; sized on all fifteen, 0.94 and 0.96, no seed below 0.88. Those
    seeds and frequencies chose between the two rules and are not scored
    (the book's chapter "A Kalman-filter estimator" scores seeds 2-11 at
    0.03, 0.06 and 0.1 Hz).

    Parameters
    ----------
    design
        The design without fibre noise.
    source
        The identification data (for the readings and the encoder).
    trials
        The prepared trials (for the encoder angle, zeroed at rest).
    voltages, trial_number
        The records used: every trial at these voltages (default), or only
        trial number ``trial_number`` of each.
    """
    data = _as_data(source)
    by_name = {p.name: p for p in trials}
    records = [t for t in data.trials if (trial_number is None or t.trial == trial_number)
               and t.v_ref in voltages and t.name in by_name]
    if not records:
        which = "any trial" if trial_number is None else f"trial {trial_number}"
        raise DataError(f"{data.directory}: no {which} at {list(voltages)} V to size the fibre's process noise")
    gain = design.angle_fibre.gain_rad_per_K
    dt = design.thermal.dt_s

    def median_z(log_q: float) -> float:
        d = replace(design, q_fibre_K2=float(np.exp(log_q)))
        z = []
        for t in records:
            tr = replay(make_estimator(d, "ekf", dt, record=False), t.v_out_V, t.excitation(data.rig.v_min_V))
            p = by_name[t.name]
            e = (p.theta - simulate_angle(d.angle_fibre, tr.estimate_K, dt)) / gain
            ok = tr.ready & (tr.sigma_K > 0)
            z.append(np.abs(e[ok]) / tr.sigma_K[ok])
        return float(np.median(np.concatenate(z))) - _MEDIAN_ABS_NORMAL

    lo, hi = np.log(bounds_K2[0]), np.log(bounds_K2[1])
    if median_z(hi) > 0:
        return float(bounds_K2[1])
    if median_z(lo) < 0:
        return float(bounds_K2[0])
    return float(np.exp(optimize.brentq(median_z, lo, hi, xtol=0.05)))


# --------------------------------------------------------------------------- design
@dataclass(frozen=True)
class KalmanDesign:
    """Everything the filters are built from, and where it came from.

    Attributes
    ----------
    thermal
        Eq. (7) as identified (the one-node filter's prediction; the
        feed-forward of eq. 8).
    two_node
        The identified :class:`TwoNodeModel`.
    sensor
        :class:`SensorModel` with the identified offset.
    q_power_W2
        Process noise of the two-node filter (white, on its power input).
    q_one_node_K2
        Process noise of the one-node filter (white, on its state).
    angle_fibre
        Eq. (1) refitted with the two-node model's fibre rise as its input
        (the identified angle model took the camera's reading, which sees
        mostly the winding; the two-node filter estimates the fibre).
    v_rest_V
        The rest drive (V_min) that defines ``R_o``.
    two_node_rms_K, two_node_rms_high_K
        The two-node fit's residual RMS (all samples; drive >= 1 V).
    chi2_per_sample
        The two-node fit's mean squared normalised residual.
    q_fibre_K2
        White process noise on the fibre's rise [K^2 per step]: the error of
        the winding-fibre model itself, which the bridge cannot see
        (:func:`fibre_process_noise`; 0 leaves the fibre's band as narrow
        as the winding's noise alone makes it).
    """

    thermal: ThermalModel
    two_node: TwoNodeModel
    sensor: SensorModel
    q_power_W2: float
    q_one_node_K2: float
    angle_fibre: AngleModel
    v_rest_V: float
    two_node_rms_K: float = float("nan")
    two_node_rms_high_K: float = float("nan")
    chi2_per_sample: float = float("nan")
    q_fibre_K2: float = 0.0  # white noise on the fibre node [K^2 per step] (fibre_process_noise)

    def with_instruments(self, instruments: Instruments) -> "KalmanDesign":
        """The same design told a different specification (e.g. three times the bridge noise)."""
        s = self.sensor
        return replace(self, sensor=SensorModel.from_instruments(s.bridge, instruments, offset_V=s.offset_V,
                                                                 ambient_C=s.ambient_C, tcr_per_K=s.tcr_per_K))

    def summary(self) -> dict[str, float]:
        """Key numbers of the design (for tables and JSON)."""
        m = self.two_node
        slow, fast = m.time_constants_s()
        return {"C_w_J_per_K": m.C_w_J_per_K, "G_w_W_per_K": m.G_w_W_per_K, "G_wf_W_per_K": m.G_wf_W_per_K,
                "C_f_J_per_K": m.C_f_J_per_K, "tau_slow_s": slow, "tau_fast_s": fast,
                "offset_mV": 1e3 * self.sensor.offset_V, "q_power_W2": self.q_power_W2,
                "q_one_node_K2": self.q_one_node_K2, "q_fibre_K2": self.q_fibre_K2, "two_node_rms_K": self.two_node_rms_K,
                "two_node_rms_high_K": self.two_node_rms_high_K, "chi2_per_sample": self.chi2_per_sample,
                "angle_fibre_tau_s": self.angle_fibre.time_constant_s,
                "angle_fibre_gain_deg_per_K": math.degrees(self.angle_fibre.gain_rad_per_K)}


def design_kalman(thermal: ThermalModel | IdentificationResult,
                  source: IdentificationData | str | Path | None = None,
                  instruments: Instruments | None = None, trials: Sequence[PreparedTrial] | None = None,
                  fit: TwoNodeFit | None = None, fibre_noise: bool = True,
                  fibre_noise_factor: float = FIBRE_NOISE_FACTOR) -> KalmanDesign:
    """Identify everything the filters need from the identification trials.

    The fibre's process noise is the median rule's (:func:`fibre_process_noise`)
    times ``fibre_noise_factor``. The rule alone sizes the band to the spread of
    the fibre estimate's error on the identification records, but on tracking
    runs that error is not centred: the two-node model's own error leaves the
    fibre estimate about 0.1 K warm, and how much of that each run's
    rest-mean reference error (the rest-mean ``R_o``, its own noise per run)
    happens to cancel decides its coverage. With the rule alone the band held
    0.95 of the samples on the noise seed the figures were first printed for
    (whose reference error cancels much of the bias) and 0.78 to 0.90 on
    others (seeds 2-11); the factor is chosen on other seeds and frequencies
    (:data:`FIBRE_NOISE_FACTOR`).

    Parameters
    ----------
    thermal
        An :class:`~tpf.identify.IdentificationResult` (its eq. 7, its
        records and its prepared trials: the design follows the records the
        identification came from), or eq. (7) alone, then with ``source``.
    source
        The identification directory or data read. Required with a bare
        ``thermal``: there is no default (a :class:`~tpf.errors.ProvenanceError`
        says so), nothing falls back to the shipped data. With an
        identification result it defaults to its records.
    instruments
        The specification the filters assume (default the nominal one).
    trials
        The prepared trials eq. (7) was identified on (``IdentificationResult.trials``),
        for the one-node filter's process noise; prepared from ``source`` if omitted.
    fit
        A two-node fit already made (:func:`identify_two_node`).
    fibre_noise
        Size the fibre's own process noise (:func:`fibre_process_noise`);
        ``False`` gives the earlier design, whose fibre band was far too
        narrow (12 % of samples inside +/- 2 sigma on the tracking runs).

    Raises
    ------
    ProvenanceError
        No records to design from.
    FitError
        The two-node model cannot be fitted to the records
        (:func:`identify_two_node`): the Kalman controller then refuses.
    """
    if isinstance(thermal, IdentificationResult):
        ident = thermal
        memo_ok = (source is None and instruments is None and trials is None and fit is None and fibre_noise
                   and fibre_noise_factor == FIBRE_NOISE_FACTOR)
        if memo_ok and "kalman_design" in ident.memo:
            return ident.memo["kalman_design"]
        if source is None:
            source = ident.require_data("a Kalman design")
        if trials is None and source is ident.data:
            trials = ident.trials
        design = design_kalman(ident.thermal, source, instruments, trials, fit, fibre_noise, fibre_noise_factor)
        if memo_ok:
            ident.memo["kalman_design"] = design
        return design
    if not isinstance(thermal, ThermalModel):
        raise ParameterError(f"design_kalman needs an IdentificationResult or a ThermalModel, got {thermal!r}")
    if source is None:
        raise ProvenanceError("a Kalman design needs the identification records: pass an IdentificationResult "
                              "(tpf.identify(directory)) or source=directory")
    data = _as_data(source)
    info = data.rig
    if fit is None:
        fit = identify_two_node(data, instruments)
    prepared = list(trials) if trials is not None else [
        prepare_trial(t, info.bridge, info.v_min_V, info.sample_period_s) for t in data.trials]
    by_name = {p.name: p for p in prepared}
    refit = [replace(by_name[name], dT=fibre) for name, fibre in zip(fit.names, fit.fibre_K) if name in by_name]
    angle_fibre = fit_angle(refit)
    sensor = SensorModel.from_instruments(info.bridge, instruments, offset_V=fit.offset_V, ambient_C=info.ambient_C)
    design = KalmanDesign(thermal=thermal, two_node=fit.model, sensor=sensor,
                          q_power_W2=process_noise_from_residuals(fit),
                          q_one_node_K2=one_node_process_noise(thermal, prepared), angle_fibre=angle_fibre,
                          v_rest_V=info.v_min_V, two_node_rms_K=fit.rms_K(), two_node_rms_high_K=fit.rms_K(1.0),
                          chi2_per_sample=fit.chi2_per_sample)
    if not fibre_noise:
        return design
    if not (math.isfinite(fibre_noise_factor) and fibre_noise_factor > 0):
        raise ParameterError(f"fibre_noise_factor must be finite and > 0, got {fibre_noise_factor!r}")
    return replace(design, q_fibre_K2=fibre_noise_factor * fibre_process_noise(design, data, prepared))


# --------------------------------------------------------------------------- estimators
class _KalmanEstimatorBase:
    """Shared plumbing: two :class:`~tpf.control.estimate.ModelEstimator` s and the history.

    ``_conv`` is the paper's estimator, fed exactly as in the proposed
    controller: its ``R``, ``dR``, ``ready`` and ``valid`` are what this
    estimator reports, so eq. (8)'s feed-forward sees the same resistance
    it was identified with. ``_meas`` computes the filter's measurement with
    the same code (eq. 14, the rest-mean ``R_o``, the plausibility check), on
    the offset-corrected reading and the applied drive.
    """

    name = "kalman"

    def __init__(self, design: KalmanDesign, dt_s: float = 0.01, options: EstimatorOptions | None = None,
                 record: bool = True) -> None:
        if abs(design.thermal.dt_s - dt_s) > 1e-12 or abs(design.two_node.dt_s - dt_s) > 1e-12:
            raise ParameterError(f"the design's models are for dt = {design.thermal.dt_s} s, not {dt_s} s")
        self.design = design
        self.dt_s = float(dt_s)
        self.record = bool(record)
        s = design.sensor
        self._conv = ModelEstimator(design.thermal, s.bridge, design.v_rest_V, dt_s, options=options)
        self._meas = ModelEstimator(design.thermal, s.bridge, design.v_rest_V, dt_s, options=options)
        self._offset = s.offset_V
        self._lsb = s.dac_lsb_V
        b = s.bridge
        self._r2 = b.R2_ohm
        self._k4 = 4.0 * b.R2_ohm * b.R3_ohm * b.R4_ohm
        self._r3x2 = 2.0 * b.R3_ohm
        self._r4 = b.R4_ohm
        self._var_v = s.voltage_variance_V2
        self.R = self.dR = self.estimate = 0.0
        self.ready = False
        self.valid = True
        self.sigma = float("nan")
        self.nis = float("nan")
        self._initialised = False
        self._hist: dict[str, list[float]] = {}

    # -- measurement -------------------------------------------------------
    def _applied(self, v_cmd: float) -> float:
        lsb = self._lsb
        if not v_cmd > 0.0:
            return 0.0
        return ((v_cmd / lsb + 0.5) // 1.0) * lsb if lsb > 0 else v_cmd

    def _r_variance(self, v_out: float, v_e: float) -> float:
        den = self._r3x2 * (v_out - self._offset) + self._r4 * v_e
        slope = self._k4 * v_e / (den * den)
        return slope * slope * self._var_v

    # -- protocol -------------------------------------------------------------
    def start(self, v_out: float, v_e: float) -> None:
        """Begin a run with its first reading (``v_e`` the rest drive)."""
        self._conv.start(v_out, v_e)
        self._meas.start(v_out - self._offset, self._applied(v_e))
        self._sync()
        self.estimate = 0.0
        self.sigma = float("nan")
        self.nis = float("nan")
        self._initialised = False
        self._hist = {k: [] for k in ("estimate", "sigma", "wire", "wire_sigma", "nis", "innovation", "reference")}
        if self.ready:
            self._init_filter()

    def _sync(self) -> None:
        c = self._conv
        self.R, self.dR, self.ready, self.valid = c.R, c.dR, c.ready, c.valid

    def update(self, v_out: float, v_e: float) -> float:
        """Process one reading (excited by ``v_e``); return the fibre-rise estimate [K]."""
        conv, meas = self._conv, self._meas
        conv.update(v_out, v_e)
        ve = self._applied(v_e)
        meas.update(v_out - self._offset, ve)
        self._sync()
        if not self.ready:
            self._log(0.0, float("nan"), 0.0, float("nan"), float("nan"), float("nan"))
            return 0.0
        if not self._initialised:
            self._init_filter()
        ok = self.valid and meas.valid and ve > 0.0
        self._step(ve, meas.R - meas.R_o if ok else None, self._r_variance(v_out, ve) if ok else 0.0)
        return self.estimate

    def _log(self, est, sig, wire, wire_sig, nis, innov, ref=float("nan")) -> None:
        if self.record:
            h = self._hist
            h["estimate"].append(est)
            h["sigma"].append(sig)
            h["wire"].append(wire)
            h["wire_sigma"].append(wire_sig)
            h["nis"].append(nis)
            h["innovation"].append(innov)
            h["reference"].append(ref)

    def history(self) -> dict[str, np.ndarray]:
        """Per update since :meth:`start`, as arrays.

        ``estimate`` and ``sigma`` (its standard deviation) [K]; ``wire`` and
        ``wire_sigma``, the winding node (the one-node filter repeats its
        state); ``nis``, the normalised innovation squared ``y^2/S``;
        ``innovation`` ``y`` [ohm]; ``reference``, the EKF's ``beta`` [K]
        (``nan`` for the one-node filter). Empty with ``record=False``.
        """
        return {k: np.asarray(v, dtype=float) for k, v in self._hist.items()}

    def _reference_variance_K2(self, k_ohm_per_K: float) -> float:
        """Variance of the rest-mean ``R_o`` [K^2]: ``sigma_R^2(V_min) / n_rest`` from the specification."""
        m = self._meas
        n = max(1, int(round(m.options.rest_s / self.dt_s))) if m.options.r_o_method == "rest_mean" else 1
        v_rest = self._applied(self.design.v_rest_V)
        v_out = self.design.sensor.bridge.gain * v_rest * (self._r2 / (m.R_o + self._r2) - 0.5) + self._offset
        return self._r_variance(v_out, v_rest) / n / (k_ohm_per_K * k_ohm_per_K)

    # subclasses
    def _init_filter(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _step(self, v_e: float, dR_meas: float | None, r_var: float) -> None:  # pragma: no cover
        raise NotImplementedError


class OneNodeKalmanEstimator(_KalmanEstimatorBase):
    """Eq. (7) corrected by the bridge: a linear Kalman filter on one thermal state.

    State: the rise ``dT`` of eq. (7)'s single node. Prediction (eq. 7):

    ``dT_k = b1 dT_{k-1} + B u_k``, ``B = [b2, b3, b4, b5]``,
    ``u_k = [dR_k, dV2_k, dR_k^2, dR_k dV2_k]``

    -- the Joule power ``P(V^2, R)`` in the Taylor form of eq. (6), the
    filter's control input, built from the same reading eq. (7) uses.
    Measurement: the offset-corrected, applied-drive resistance change
    ``z_k = H dT_k + v_k`` with ``H = R_o alpha'`` (copper) and
    ``Var v_k = sigma_R^2(V_e)`` from the specification, every step.
    Process noise: :attr:`KalmanDesign.q_one_node_K2`; initial variance:
    that of the rest-mean ``R_o``.

    Built on :class:`filterpy.kalman.KalmanFilter`.
    """

    name = "kalman-1node"

    def _init_filter(self) -> None:
        d = self.design
        th = d.thermal
        kf = KalmanFilter(dim_x=1, dim_z=1, dim_u=4)
        kf.F = np.array([[th.b1]])
        kf.B = np.array([[th.b2, th.b3, th.b4, th.b5]])
        k = d.sensor.ohm_per_K(self._meas.R_o)
        kf.H = np.array([[k]])
        kf.Q = np.array([[d.q_one_node_K2]])
        kf.P = np.array([[self._reference_variance_K2(k)]])
        kf.x = np.zeros((1, 1))
        kf.inv = _inv_1x1  # filterpy's hook for the inverse of S; S is 1x1 here
        self._kf = kf
        self._u = np.zeros((4, 1))
        self._z = np.zeros((1, 1))
        r2 = self._r2
        v_o = d.v_rest_V * r2 / (self._conv.R_o + r2)
        self._v_o2 = v_o * v_o
        self._initialised = True

    def _step(self, v_e: float, dR_meas: float | None, r_var: float) -> None:
        kf = self._kf
        c = self._conv
        dR = c.dR  # eq. (7)'s input, as identified
        r2 = self._r2
        v = v_e * r2 / (c.R + r2) if c.R > 0 else 0.0
        dV2 = v * v - self._v_o2
        u = self._u
        u[0, 0], u[1, 0], u[2, 0], u[3, 0] = dR, dV2, dR * dR, dR * dV2
        kf.predict(u=u)
        nis = innov = float("nan")
        if dR_meas is not None:
            kf.R[0, 0] = r_var
            self._z[0, 0] = dR_meas
            kf.update(self._z)
            innov = float(kf.y[0, 0])
            nis = innov * innov * float(kf.SI[0, 0])
        x = float(kf.x[0, 0])
        p = float(kf.P[0, 0])
        sig = math.sqrt(p) if p > 0 else 0.0
        self.estimate, self.sigma, self.nis = x, sig, nis
        if self.record:
            self._log(x, sig, x, sig, nis, innov)


def _inv_1x1(s: np.ndarray) -> np.ndarray:
    return 1.0 / s


class _EKF(ExtendedKalmanFilter):
    """filterpy's EKF with the two-node model's nonlinear prediction (filterpy: override ``predict_x``).

    State ``[dT_w, dT_f, beta]``; ``beta`` is constant.
    """

    def __init__(self, a: np.ndarray, b: np.ndarray, k_ohm_per_K: float, r_o: float, r2: float,
                 p_rest: float) -> None:
        super().__init__(dim_x=3, dim_z=1)
        self._a = a
        self._b = b
        self._k = k_ohm_per_K
        self._r_o = r_o
        self._r2 = r2
        self._p_rest = p_rest
        self.v_e = 0.0

    def power_and_slope(self, dTw: float) -> tuple[float, float]:
        """``P(V_e^2, R(dT_w)) - P_rest`` [W] and its derivative in ``dT_w`` [W/K]."""
        R = self._r_o + self._k * dTw
        s = R + self._r2
        v2 = self.v_e * self.v_e
        return v2 * R / (s * s) - self._p_rest, v2 * self._k * (self._r2 - R) / (s * s * s)

    def predict_x(self, u=0):
        x = self.x
        p, _ = self.power_and_slope(x[0, 0])
        a, b = self._a, self._b
        w, f = x[0, 0], x[1, 0]
        x[0, 0] = a[0, 0] * w + a[0, 1] * f + b[0] * p
        x[1, 0] = a[1, 0] * w + a[1, 1] * f + b[1] * p


class TwoNodeEKF(_KalmanEstimatorBase):
    """Extended Kalman filter on the two-node winding/fibre model; estimates the fibre's rise.

    State ``x = [dT_w, dT_f, beta]``: the rises of winding and fibre above
    rest, and ``beta``, the error of the rest-mean reference ``R_o`` in
    kelvin. Prediction (:class:`TwoNodeModel`, zero-order hold):

    ``[dT_w, dT_f]_k = A [dT_w, dT_f]_{k-1} + B (P(V_e^2, R(dT_w,k-1)) - P_rest)``, ``beta_k = beta_{k-1}``,

    with ``R(dT_w) = R_o + R_o alpha' dT_w`` and ``P = V_e^2 R/(R + R2)^2``,
    ``V_e`` the drive the DA board really applied: the winding's temperature
    changes its own heating (at 4 V by about 0.3 %/K), the nonlinearity the
    filter linearises, ``F = [[A + B dP/dT_w [1, 0], 0], [0, 1]]``.

    Measurement: the resistance change ``z_k = R - R_o = R_o alpha'
    (dT_w,k + beta) + v_k`` -- the bridge sees only the winding, and through
    the reference ``R_o`` -- with ``Var v_k = sigma_R^2(V_e)`` from the
    specification at every step.

    Noise: ``Q = B B^T q_P`` on the two temperatures
    (:func:`process_noise_from_residuals`); ``beta`` starts with the variance
    of the rest mean, ``sigma_R^2(V_min) / n_rest`` (about (0.1 K)^2 with the
    nominal instruments), and the first strong excitation resolves it: at
    4 V a reading is 40 times more precise than at V_min, while the model
    still knows where the winding is.

    The winding-fibre model's own error enters as white noise
    ``q_fibre_K2`` on the fibre node (:func:`fibre_process_noise`, sized from
    the identification records' encoder: the innovations cannot reveal it).
    Limitation (measured in the book's chapter): a change of the chamber's
    temperature is partly mistaken for a reference error ``beta``.

    Built on :class:`filterpy.kalman.ExtendedKalmanFilter`.

    Parameters
    ----------
    design
        The :class:`KalmanDesign`.
    dt_s, options, record
        As for the one-node filter.
    reference_state
        Estimate ``beta`` (default). ``False`` pins it at zero (the filter
        then trusts the rest-mean ``R_o`` blindly), for comparison.
    """

    name = "kalman-ekf"

    def __init__(self, design: KalmanDesign, dt_s: float = 0.01, options: EstimatorOptions | None = None,
                 record: bool = True, reference_state: bool = True) -> None:
        super().__init__(design, dt_s, options=options, record=record)
        self.reference_state = bool(reference_state)

    def _init_filter(self) -> None:
        d = self.design
        a, b = d.two_node.discrete()
        m = self._meas
        k = d.sensor.ohm_per_K(m.R_o)
        v_rest = self._applied(d.v_rest_V)
        s = m.R_o + self._r2
        ekf = _EKF(a, b, k, m.R_o, self._r2, v_rest * v_rest * m.R_o / (s * s))
        ekf.x = np.zeros((3, 1))
        # at rest the rises are zero by definition; the reference's error is what is uncertain
        ekf.P = np.diag([1e-8, 1e-8, self._reference_variance_K2(k) if self.reference_state else 0.0])
        q = np.zeros((3, 3))
        q[:2, :2] = np.outer(b, b) * d.q_power_W2
        q[1, 1] += d.q_fibre_K2  # the winding-fibre model's own error (fibre_process_noise)
        ekf.Q = q
        F = np.eye(3)
        F[:2, :2] = a
        ekf.F = F
        self._H = np.array([[k, 0.0, k]])
        self._ekf = ekf
        self._z = np.zeros(1)
        self._initialised = True

    def _hj(self, x):
        return self._H

    def _hx(self, x):
        return self._H @ x

    def _step(self, v_e: float, dR_meas: float | None, r_var: float) -> None:
        ekf = self._ekf
        ekf.v_e = v_e
        x = ekf.x
        _, slope = ekf.power_and_slope(x[0, 0])
        F, a, b = ekf.F, ekf._a, ekf._b
        F[0, 0] = a[0, 0] + b[0] * slope  # F = A + B dP/dT_w [1, 0]
        F[1, 0] = a[1, 0] + b[1] * slope
        ekf.predict()
        nis = innov = float("nan")
        if dR_meas is not None:
            self._z[0] = dR_meas
            ekf.R[0, 0] = r_var
            ekf.update(self._z, self._hj, self._hx)
            innov = float(ekf.y[0, 0])
            nis = innov * innov * float(ekf.SI[0, 0])
        x = ekf.x
        P = ekf.P
        p11 = P[1, 1]
        est, sig = float(x[1, 0]), math.sqrt(p11) if p11 > 0 else 0.0
        self.estimate, self.sigma, self.nis = est, sig, nis
        if self.record:
            p00 = P[0, 0]
            self._log(est, sig, float(x[0, 0]), math.sqrt(p00) if p00 > 0 else 0.0, nis, innov, float(x[2, 0]))

    @property
    def reference_error_K(self) -> float:
        """The filter's estimate of ``beta``, the rest reference's error [K]."""
        return float(self._ekf.x[2, 0]) if self._initialised else float("nan")


def make_estimator(design: KalmanDesign, kind: str = "ekf", dt_s: float | None = None,
                   options: EstimatorOptions | None = None, record: bool = True, **kwargs: Any):
    """A fresh filter of kind ``"ekf"`` (:class:`TwoNodeEKF`) or ``"kf"`` (:class:`OneNodeKalmanEstimator`).

    ``kwargs`` go to the filter (e.g. ``reference_state=False`` for the EKF).
    """
    dt = design.thermal.dt_s if dt_s is None else dt_s
    if kind == "ekf":
        return TwoNodeEKF(design, dt, options=options, record=record, **kwargs)
    if kind == "kf":
        return OneNodeKalmanEstimator(design, dt, options=options, record=record)
    raise ParameterError(f"unknown filter {kind!r}: choose one of {', '.join(FILTERS)}")


def make_kalman_controller(thermal: ThermalModel, angle: AngleModel, rig, config: ControllerConfig | None = None,
                           *, design: KalmanDesign | None = None, data: IdentificationData | str | Path | None = None,
                           filter: str = "ekf", angle_model: str = "given", instruments: Instruments | None = None,
                           **kwargs) -> EstimatedTemperatureController:
    """The proposed controller (eqs. 4, 8-13, feed-forward included) with a Kalman filter as its estimator.

    Parameters
    ----------
    thermal, angle
        Identified eq. (7) and eq. (1) (:func:`tpf.identify.identify`).
        ``thermal`` drives the feed-forward of eq. (8) exactly as in the
        proposed controller.
    rig
        The rig (its bridge and sampling period).
    config
        Gains and limits (default the paper's, at the rig's sampling period).
    design
        A :class:`KalmanDesign`; default: :func:`design_kalman` on ``data``
        (takes a few seconds: pass a design to build several controllers).
    data
        The identification records for the design: a directory, data read,
        or the :class:`~tpf.identify.IdentificationResult` the models came
        from. One of ``design`` and ``data`` is required (a
        :class:`~tpf.errors.ProvenanceError` otherwise); with an
        identification result, :func:`tpf.build_controller` passes its
        records for you.
    filter
        ``"ekf"`` (default, the two-node filter) or ``"kf"`` (one node).
    angle_model
        Which eq. (1) the angle inverse of eq. (4) uses: ``"given"``
        (default) the ``angle`` argument, as in the proposed controller, so
        that the estimator is the only change; ``"fibre"`` the one refitted
        to the two-node model's fibre rise (:attr:`KalmanDesign.angle_fibre`;
        two-node filter only). The chapter measures both: the refitted
        model describes the fibre better but tracks worse, because the
        camera-based model's longer time constant adds phase lead that
        offsets part of eq. (3)'s low-pass lag.
    instruments
        The specification the filter assumes (default: the design's).
    **kwargs
        Passed to :class:`~tpf.control.EstimatedTemperatureController`.

    Returns
    -------
    EstimatedTemperatureController
        Named ``"kalman"`` (``"kalman-kf"`` for the one-node filter).
    """
    expect(thermal, ThermalModel, "thermal (eq. 7)")
    expect(angle, AngleModel, "angle (eq. 1)")
    config = config if config is not None else ControllerConfig(dt_s=rig.sample_period_s)
    if design is None:
        if data is None:
            raise ProvenanceError("the Kalman controller needs its design's records: pass design= (a KalmanDesign), "
                                  "data= (the identification directory), or build it from the IdentificationResult "
                                  "(tpf.build_controller('kalman', ident, rig))")
        if isinstance(data, IdentificationResult):
            design = design_kalman(data, instruments=instruments)
        else:
            design = design_kalman(thermal, data, instruments)
    elif instruments is not None:
        design = design.with_instruments(instruments)
    if design.thermal != thermal:
        design = replace(design, thermal=thermal)
    if angle_model not in ("fibre", "given"):
        raise ParameterError(f"angle_model must be 'fibre' or 'given', got {angle_model!r}")
    if angle_model == "fibre" and filter != "ekf":
        raise ParameterError("angle_model='fibre' belongs to the two-node filter (filter='ekf')")
    use_fibre = angle_model == "fibre"
    est = make_estimator(design, filter, config.dt_s, options=kwargs.pop("estimator_options", None))
    ctrl = EstimatedTemperatureController(thermal, design.angle_fibre if use_fibre else angle, rig.bridge,
                                          config=config, feedforward=True, estimator=est, **kwargs)
    ctrl.name = "kalman" if filter == "ekf" else "kalman-kf"
    return ctrl


# --------------------------------------------------------------------------- replay
@dataclass(frozen=True)
class EstimatorTrace:
    """One estimator replayed over a record: estimate, uncertainty and consistency per sample.

    Attributes
    ----------
    estimate_K, sigma_K
        The estimate and its standard deviation (``nan`` for eq. 7) [K].
    nis
        Normalised innovation squared per sample (``nan`` where none).
    ready
        Whether the estimator had finished calibrating ``R_o``.
    wire_K
        The filter's winding estimate, if it has one.
    history
        The filter's full :meth:`history` (empty for eq. 7).
    """

    estimate_K: np.ndarray
    sigma_K: np.ndarray
    nis: np.ndarray
    ready: np.ndarray
    wire_K: np.ndarray | None = None
    history: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    def rms(self, truth_K: np.ndarray, mask: np.ndarray | None = None) -> float:
        """RMS of estimate minus ``truth_K`` where ``mask`` (default: wherever the estimator is ready)."""
        m = self.ready if mask is None else (np.asarray(mask, dtype=bool) & self.ready)
        if not m.any():
            raise ParameterError("no samples to score")
        return float(np.sqrt(np.mean((self.estimate_K[m] - truth_K[m]) ** 2)))


def replay(estimator, v_out: np.ndarray, v_e: np.ndarray) -> EstimatorTrace:
    """Feed a record of readings to an estimator as a controller would.

    ``start(v_out[0], v_e[0])``, then ``update(v_out[k], v_e[k])`` for every
    ``k`` from 0, as :class:`~tpf.control.EstimatedTemperatureController`
    does (its first command also processes the first reading). ``v_e[k]`` is
    the drive that excited reading ``k``: the command of row ``k - 1``, the
    rest drive for ``k = 0``.
    """
    v_out = np.asarray(v_out, dtype=float).tolist()
    v_e = np.asarray(v_e, dtype=float).tolist()
    if len(v_out) != len(v_e):
        raise ParameterError("v_out and v_e must have the same length")
    n = len(v_out)
    est = np.empty(n)
    sig = np.full(n, np.nan)
    nis = np.full(n, np.nan)
    ready = np.zeros(n, dtype=bool)
    estimator.start(v_out[0], v_e[0])
    update = estimator.update
    has_sigma = hasattr(estimator, "sigma")
    for k in range(n):
        est[k] = update(v_out[k], v_e[k])
        ready[k] = estimator.ready
        if has_sigma:
            sig[k] = estimator.sigma
            nis[k] = estimator.nis
    wire, h = None, {}
    if hasattr(estimator, "history"):
        h = estimator.history()
        if len(h.get("wire", ())) == n:
            wire = h["wire"]
    return EstimatorTrace(estimate_K=est, sigma_K=sig, nis=nis, ready=ready, wire_K=wire, history=h)


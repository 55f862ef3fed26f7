"""Kalman-filter temperature estimation (:mod:`filterpy`): the two-node EKF of the fibre
(:class:`~tpf.two_node.TwoNodeModel`), its design from the records, and the proposed controller with it."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..data.schema import IdentificationData
from ..errors import DataError, ParameterError, ProvenanceError
from ..identify import (IdentificationResult, PreparedTrial, TwoNodeFit, fit_angle, identify_two_node,
                        prepare_all, process_noise_from_residuals, read_records)
from ..models import heater_power, simulate_angle
from ..params import AngleModel, ControllerConfig, Instruments, ThermalModel, expect
from ..two_node import SensorModel, TwoNodeModel
from .estimate import EstimatorOptions, ModelEstimator
from .pi import EstimatedTemperatureController

__all__ = ["FILTERS", "FIBRE_NOISE_FACTOR", "KalmanDesign", "design_kalman", "fibre_process_noise",
           "KalmanEstimatorBase", "TwoNodeEKF", "make_estimator", "make_kalman_controller", "EstimatorTrace", "replay"]

#: The filters :func:`make_estimator` builds.
FILTERS = ("ekf",)

#: Median of |N(0, 1)|: the median normalised error of a consistent estimate.
_MEDIAN_ABS_NORMAL = 0.6744897501960817

#: Factor on the median rule of :func:`fibre_process_noise`: the smallest of 1, 1.4, 2 whose 2-sigma band holds
#: the fibre in >= 0.95 of samples (>= 0.90 on every run) on unscored runs (0.04, 0.08 Hz, seeds 101-110).
FIBRE_NOISE_FACTOR = 1.4


@dataclass(frozen=True)
class KalmanDesign:
    """Everything the filters are built from: eq. (7), the two-node model, the sensor with the identified offset,
    white process noise per step (power [W^2], fibre [K^2]), eq. (1) refitted on the
    two-node fibre rise, the rest drive ``V_min``, and the two-node fit's residual RMS (all; >= 1 V) and chi^2."""

    thermal: ThermalModel
    two_node: TwoNodeModel
    sensor: SensorModel
    q_power_W2: float
    angle_fibre: AngleModel
    v_rest_V: float
    two_node_rms_K: float = float("nan")
    two_node_rms_high_K: float = float("nan")
    chi2_per_sample: float = float("nan")
    q_fibre_K2: float = 0.0

    def with_instruments(self, instruments: Instruments) -> "KalmanDesign":
        """The same design told another specification."""
        s = self.sensor
        return replace(self, sensor=SensorModel.from_instruments(s.bridge, instruments, offset_V=s.offset_V,
                                                                 ambient_C=s.ambient_C, tcr_per_K=s.tcr_per_K))


def design_kalman(thermal: ThermalModel | IdentificationResult, source: IdentificationData | str | Path | None = None,
                  instruments: Instruments | None = None, trials: list[PreparedTrial] | None = None,
                  fit: TwoNodeFit | None = None, fibre_noise: bool = True,
                  fibre_noise_factor: float = FIBRE_NOISE_FACTOR) -> KalmanDesign:
    """Identify everything the filters need from the records of an IdentificationResult (the default design is kept in
    its ``memo``) or of ``source`` for eq. (7) ``thermal``. ``instruments``: the specification the filters assume;
    ``trials, fit``: eq. (7)'s prepared trials and a two-node fit already made; the fibre's noise is
    :func:`fibre_process_noise` times ``fibre_noise_factor``. ProvenanceError without records; FitError if the two-node
    model cannot be fitted to them."""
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
    data = read_records(source)
    info = data.rig
    if fit is None:
        fit = identify_two_node(data, instruments)
    prepared = list(trials) if trials is not None else prepare_all(data)
    by_name = {p.name: p for p in prepared}
    refit = [replace(by_name[name], dT=fibre) for name, fibre in zip(fit.names, fit.fibre_K) if name in by_name]
    angle_fibre = fit_angle(refit)
    sensor = SensorModel.from_instruments(info.bridge, instruments, offset_V=fit.offset_V, ambient_C=info.ambient_C)
    design = KalmanDesign(thermal=thermal, two_node=fit.model, sensor=sensor,
                          q_power_W2=process_noise_from_residuals(fit), angle_fibre=angle_fibre, v_rest_V=info.v_min_V,
                          two_node_rms_K=fit.rms_K(), two_node_rms_high_K=fit.rms_K(1.0),
                          chi2_per_sample=fit.chi2_per_sample)
    if not fibre_noise:
        return design
    if not (math.isfinite(fibre_noise_factor) and fibre_noise_factor > 0):
        raise ParameterError(f"fibre_noise_factor must be finite and > 0, got {fibre_noise_factor!r}")
    return replace(design, q_fibre_K2=fibre_noise_factor * fibre_process_noise(design, data, prepared))


def fibre_process_noise(design: KalmanDesign, source: IdentificationData | str | Path,
                        trials: list[PreparedTrial], voltages: tuple[float, ...] = (4.0, 3.6, 3.0, 2.4, 1.8),
                        bounds_K2: tuple[float, float] = (1e-6, 1e-1)) -> float:
    """Process noise ``q_f`` [K^2 per step] on the fibre node: bisected in ``log q_f`` until the median of
    ``|e_k| / sigma_k`` of the replayed EKF over the trials at ``voltages`` is 0.674 (that of ``|N(0, 1)|``),
    ``e_k = (theta_k - theta_hat_k) / (c/k_s)`` [K] through ``design.angle_fibre``. DataError: no such trial."""
    from scipy import optimize

    data = read_records(source)
    by_name = {p.name: p for p in trials}
    records = [t for t in data.trials if t.v_ref in voltages and t.name in by_name]
    if not records:
        raise DataError(f"{data.directory}: no trial at {list(voltages)} V to size the fibre's process noise")
    gain, dt = design.angle_fibre.gain_rad_per_K, design.thermal.dt_s
    seen: dict[float, float] = {}  # brentq evaluates the bracket's ends again: each log q once

    def median_z(log_q: float) -> float:
        if log_q in seen:
            return seen[log_q]
        d = replace(design, q_fibre_K2=float(np.exp(log_q)))
        z = []
        for t in records:
            tr = replay(make_estimator(d, "ekf", dt, record=False), t.v_out_V, t.excitation(data.rig.v_min_V))
            e = (by_name[t.name].theta - simulate_angle(d.angle_fibre, tr.estimate_K, dt)) / gain
            ok = tr.ready & (tr.sigma_K > 0)
            z.append(np.abs(e[ok]) / tr.sigma_K[ok])
        seen[log_q] = float(np.median(np.concatenate(z))) - _MEDIAN_ABS_NORMAL
        return seen[log_q]

    lo, hi = float(np.log(bounds_K2[0])), float(np.log(bounds_K2[1]))
    if median_z(hi) > 0:
        return float(bounds_K2[1])
    if median_z(lo) < 0:
        return float(bounds_K2[0])
    return float(np.exp(optimize.brentq(median_z, lo, hi, xtol=0.05)))


class KalmanEstimatorBase:
    """Shared plumbing: ``_conv``, the paper's estimator (its ``R, dR, ready, valid`` are reported), and
    ``_meas``, the filter's measurement on the offset-corrected reading and applied drive; the history."""

    name = "kalman"

    def __init__(self, design: KalmanDesign, dt_s: float = 0.01, options: EstimatorOptions | None = None,
                 record: bool = True) -> None:
        if abs(design.thermal.dt_s - dt_s) > 1e-12 or abs(design.two_node.dt_s - dt_s) > 1e-12:
            raise ParameterError(f"the design's models are for dt = {design.thermal.dt_s} s, not {dt_s} s")
        self.design, self.dt_s, self.record = design, float(dt_s), bool(record)
        self._sensor = s = design.sensor
        self._conv = ModelEstimator(design.thermal, s.bridge, design.v_rest_V, dt_s, options=options)
        self._meas = ModelEstimator(design.thermal, s.bridge, design.v_rest_V, dt_s, options=options)
        self._offset, self._r2, self._var_v = s.offset_V, s.bridge.R2_ohm, s.voltage_variance_V2
        self.R = self.dR = self.estimate = 0.0
        self.ready, self.valid = False, True
        self.sigma = self.nis = float("nan")
        self._initialised = False
        self._hist: dict[str, list[float]] = {}

    def _r_variance(self, R: float, v_e: float) -> float:
        slope = self._sensor.resistance_slope(R, v_e)
        return slope * slope * self._var_v

    def start(self, v_out: float, v_e: float) -> None:
        """Begin a run with its first reading (``v_e`` the rest drive)."""
        self._conv.start(v_out, v_e)
        self._meas.start(v_out - self._offset, self._sensor.applied_drive(v_e))
        self._sync()
        self.estimate = 0.0
        self.sigma = self.nis = float("nan")
        self._initialised = False
        self._hist = {k: [] for k in ("estimate", "sigma", "wire", "wire_sigma", "nis", "innovation", "reference")}
        if self.ready:
            self._init_filter()

    def _sync(self) -> None:
        c = self._conv
        self.R, self.dR, self.ready, self.valid = c.R, c.dR, c.ready, c.valid

    def update(self, v_out: float, v_e: float) -> float:
        """Process one reading (excited by ``v_e``); return the estimate [K]."""
        meas = self._meas
        self._conv.update(v_out, v_e)
        ve = self._sensor.applied_drive(v_e)
        meas.update(v_out - self._offset, ve)
        self._sync()
        if not self.ready:
            self._log(0.0, float("nan"), 0.0, float("nan"), float("nan"), float("nan"))
            return 0.0
        if not self._initialised:
            self._init_filter()
        if self.valid and meas.valid and ve > 0.0:
            self._step(ve, meas.R - meas.R_o, self._r_variance(meas.R, ve))
        else:
            self._step(ve, None, 0.0)
        return self.estimate

    def _log(self, est, sig, wire, wire_sig, nis, innov, ref=float("nan")) -> None:
        if self.record:
            h = self._hist
            for k, v in zip(("estimate", "sigma", "wire", "wire_sigma", "nis", "innovation", "reference"),
                            (est, sig, wire, wire_sig, nis, innov, ref)):
                h[k].append(v)

    def history(self) -> dict[str, np.ndarray]:
        """Per update: ``estimate, sigma, wire, wire_sigma, reference`` (``beta``) [K], ``nis``, ``innovation``."""
        return {k: np.asarray(v, dtype=float) for k, v in self._hist.items()}

    def _reference_variance_K2(self, k_ohm_per_K: float) -> float:
        """Variance of the rest-mean ``R_o`` [K^2], ``sigma_R^2(V_min) / n_rest``."""
        m = self._meas
        n = max(1, int(round(m.options.rest_s / self.dt_s))) if m.options.r_o_method == "rest_mean" else 1
        v_rest = self._sensor.applied_drive(self.design.v_rest_V)
        return self._r_variance(m.R_o, v_rest) / n / (k_ohm_per_K * k_ohm_per_K)


class TwoNodeEKF(KalmanEstimatorBase):
    """EKF on the two-node model, state ``[dT_w, dT_f, beta]`` (``beta``: the rest ``R_o``'s error [K]). Prediction
    ``A x + B (P(V_e^2, R(dT_w)) - P_rest)``, linearised ``F = A + B dP/dT_w [1, 0]``; measurement
    ``z_k = R_o alpha' (dT_w + beta) + v_k``; ``Q = B B^T q_P`` plus ``q_fibre_K2`` on the fibre.
    ``reference_state=False`` pins ``beta`` at zero."""

    name = "kalman-ekf"

    def __init__(self, design: KalmanDesign, dt_s: float = 0.01, options: EstimatorOptions | None = None,
                 record: bool = True, reference_state: bool = True) -> None:
        super().__init__(design, dt_s, options=options, record=record)
        self.reference_state = bool(reference_state)

    def _power_and_slope(self, dTw: float) -> tuple[float, float]:
        R = self._r_o + self._k * dTw
        s, v2 = R + self._r2, self._v_e * self._v_e
        return v2 * R / (s * s) - self._p_rest, v2 * self._k * (self._r2 - R) / (s * s * s)

    def _predict_x(self, u=0) -> None:
        x = self._ekf.x
        p, _ = self._power_and_slope(x[0, 0])
        a, b, w, f = self._a, self._b, x[0, 0], x[1, 0]
        x[0, 0] = a[0, 0] * w + a[0, 1] * f + b[0] * p
        x[1, 0] = a[1, 0] * w + a[1, 1] * f + b[1] * p

    def _init_filter(self) -> None:
        from filterpy.kalman import ExtendedKalmanFilter

        d = self.design
        a, b = d.two_node.discrete()
        m = self._meas
        k = d.sensor.ohm_per_K(m.R_o)
        v_rest = self._sensor.applied_drive(d.v_rest_V)
        self._a, self._b, self._k, self._r_o, self._v_e = a, b, k, m.R_o, 0.0
        self._p_rest = heater_power(v_rest, m.R_o, self._r2)
        ekf = ExtendedKalmanFilter(dim_x=3, dim_z=1)
        ekf.predict_x = self._predict_x
        ekf.x = np.zeros((3, 1))
        # at rest the rises are zero by definition; the reference's error is what is uncertain
        ekf.P = np.diag([1e-8, 1e-8, self._reference_variance_K2(k) if self.reference_state else 0.0])
        q = np.zeros((3, 3))
        q[:2, :2] = np.outer(b, b) * d.q_power_W2
        q[1, 1] += d.q_fibre_K2
        ekf.Q = q
        F = np.eye(3)
        F[:2, :2] = a
        ekf.F = F
        self._H, self._ekf = np.array([[k, 0.0, k]]), ekf
        self._z, self._initialised = np.zeros(1), True

    def _hj(self, x):
        return self._H

    def _hx(self, x):
        return self._H @ x

    def _step(self, v_e: float, dR_meas: float | None, r_var: float) -> None:
        ekf, self._v_e = self._ekf, v_e
        _, slope = self._power_and_slope(ekf.x[0, 0])
        F, a, b = ekf.F, self._a, self._b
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
        x, P = ekf.x, ekf.P
        p11 = P[1, 1]
        est, sig = float(x[1, 0]), math.sqrt(p11) if p11 > 0 else 0.0
        self.estimate, self.sigma, self.nis = est, sig, nis
        if self.record:
            p00 = P[0, 0]
            self._log(est, sig, float(x[0, 0]), math.sqrt(p00) if p00 > 0 else 0.0, nis, innov, float(x[2, 0]))

    @property
    def reference_error_K(self) -> float:
        return float(self._ekf.x[2, 0]) if self._initialised else float("nan")


def make_estimator(design: KalmanDesign, kind: str = "ekf", dt_s: float | None = None,
                   options: EstimatorOptions | None = None, record: bool = True, **kwargs: Any):
    """A fresh :class:`TwoNodeEKF` (``kind="ekf"``); ``kwargs`` to it."""
    dt = design.thermal.dt_s if dt_s is None else dt_s
    if kind == "ekf":
        return TwoNodeEKF(design, dt, options=options, record=record, **kwargs)
    raise ParameterError(f"unknown filter {kind!r}: choose one of {', '.join(FILTERS)}")


def make_kalman_controller(thermal: ThermalModel, angle: AngleModel, rig, config: ControllerConfig | None = None,
                           *, design: KalmanDesign | None = None, data: IdentificationData | str | Path | None = None,
                           angle_model: str = "given", instruments: Instruments | None = None,
                           **kwargs) -> EstimatedTemperatureController:
    """The proposed controller (eqs. 4, 8-13) with a Kalman filter as its estimator. ``design`` or the records ``data``
    to make one from (else ProvenanceError); ``angle_model`` ``"given"`` or ``"fibre"``
    (:attr:`KalmanDesign.angle_fibre`); ``instruments`` the specification the filter assumes; ``kwargs`` to
    :class:`~tpf.control.EstimatedTemperatureController`."""
    expect(thermal, ThermalModel, "thermal (eq. 7)")
    expect(angle, AngleModel, "angle (eq. 1)")
    config = config if config is not None else ControllerConfig(dt_s=rig.sample_period_s)
    if design is None:
        if data is None:
            raise ProvenanceError("the Kalman controller needs its design's records: pass design= (a KalmanDesign), "
                                  "data= (the identification directory), or build it from the IdentificationResult "
                                  "(tpf.build_controller('kalman', ident, rig))")
        design = (design_kalman(data, instruments=instruments) if isinstance(data, IdentificationResult)
                  else design_kalman(thermal, data, instruments))
    elif instruments is not None:
        design = design.with_instruments(instruments)
    if design.thermal != thermal:
        design = replace(design, thermal=thermal)
    if angle_model not in ("fibre", "given"):
        raise ParameterError(f"angle_model must be 'fibre' or 'given', got {angle_model!r}")
    est = make_estimator(design, "ekf", config.dt_s, options=kwargs.pop("estimator_options", None))
    ctrl = EstimatedTemperatureController(thermal, design.angle_fibre if angle_model == "fibre" else angle, rig.bridge,
                                          config=config, feedforward=True, estimator=est, **kwargs)
    ctrl.name = "kalman"
    return ctrl


@dataclass(frozen=True)
class EstimatorTrace:
    """One estimator replayed over a record, per sample (:func:`replay`)."""

    estimate_K: np.ndarray
    sigma_K: np.ndarray
    nis: np.ndarray
    ready: np.ndarray
    wire_K: np.ndarray | None = None
    history: dict[str, np.ndarray] = field(default_factory=dict, repr=False)


def replay(estimator, v_out: np.ndarray, v_e: np.ndarray) -> EstimatorTrace:
    """Feed a record to an estimator as a controller would; ``v_e[k]`` is the drive that excited reading ``k``."""
    v_out = np.asarray(v_out, dtype=float).tolist()
    v_e = np.asarray(v_e, dtype=float).tolist()
    if len(v_out) != len(v_e):
        raise ParameterError("v_out and v_e must have the same length")
    n = len(v_out)
    est = np.empty(n)
    sig, nis = np.full(n, np.nan), np.full(n, np.nan)
    ready = np.zeros(n, dtype=bool)
    estimator.start(v_out[0], v_e[0])
    update = estimator.update
    has_sigma = hasattr(estimator, "sigma")
    for k in range(n):
        est[k] = update(v_out[k], v_e[k])
        ready[k] = estimator.ready
        if has_sigma:
            sig[k], nis[k] = estimator.sigma, estimator.nis
    h = estimator.history() if hasattr(estimator, "history") else {}
    wire = h["wire"] if len(h.get("wire", ())) == n else None
    return EstimatorTrace(estimate_K=est, sigma_K=sig, nis=nis, ready=ready, wire_K=wire, history=h)


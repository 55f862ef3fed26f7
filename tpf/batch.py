"""Batched simulation: many closed loops advanced together, vectorised across runs.

A sweep over frequencies, a Monte Carlo over rigs or a benchmark of many seeds
needs hundreds of closed-loop runs. Run one at a time, each costs about 0.1 s
per 100 s of simulated time (:mod:`tpf.analysis.bench`); here the runs are the
elements of NumPy arrays of shape ``(n_runs,)`` and one Python loop over the
samples advances all of them, so a thousand runs cost little more than a few.

The batch gives the **same numbers** as the single-run path
(:func:`tpf.loop.run` with :class:`~tpf.rig.VirtualRig` and
:class:`~tpf.control.EstimatedTemperatureController`): the same equations,
evaluated in the same order, on the same floating-point values.

* **Physics**: the rate equations of the two thermal nodes are not written
  again: :func:`tpf.rig.core.node_rates` is pure arithmetic (the rig runs it
  compiled), so it is called here (through :func:`tpf.rig._make_rates`) with
  a :class:`~tpf.rig.FibreConstants` whose attributes are arrays, one value per run.
  What the rig's compiled core (:mod:`tpf.rig.core`) writes with branches
  (the convection coefficient, the Heun step with its shortcut for an
  undriven fibre, the stiffness floor, the DA board and amplifier, the
  bridges, AD board and encoder) is written here with :func:`numpy.where`,
  each line beside the core's. Two implementations, one compiled scalar and
  one vectorised, agreeing to the last bit (``tests/test_batch.py``), check
  each other. The rest state
  of each run (the fixed point of ``VirtualRig._steady``) is taken from a
  :class:`~tpf.rig.VirtualRig` built with that run's parameters.
* **Noise**: each run has its own ``np.random.default_rng(seed)`` drawing
  standard normals in chunks of 4096, exactly as the rig does with its camera
  off: two normals per sample (one per bridge), the chunk refilled every
  2048 samples. (With the camera on, the rig draws three per sample; the
  controllers never use the camera, so the batch does not model it.)
* **Powers**: ``np.power`` is called with an *array* exponent, which NumPy
  evaluates with the C library's ``pow``, as Python's ``**`` does; with a
  scalar ``0.5`` NumPy would take ``sqrt``, which can differ in the last bit.
* **Controller**: :class:`BatchedController` is the paper's controller and
  estimator (eqs. 4, 7-14, the rest-mean ``R_o``, the plausibility check and
  the fault fallbacks to ``V_min``) with per-run parameters, plus the
  anti-windup and feed-forward-resistance choices of
  :class:`tpf.control.variants.VariantController`.

The opposing fibre is simulated too, but the batched controller never drives
it (the paper's controllers are one-sided). Controllers that are not
:class:`~tpf.control.EstimatedTemperatureController` (a Kalman filter, an
antagonistic drive) run through :func:`tpf.loop.run` instead (see
:mod:`tpf.analysis.sweep`).

Examples
--------
>>> from tpf.batch import ControllerSpec, RunSpec, tracking_batch
>>> from tpf.params import AngleModel, ThermalModel
>>> th = ThermalModel(0.9955, 0.0022, 0.013, -0.19, 0.016)
>>> an = AngleModel(7.56e-7, 4.79e-5, 1.036e-4)
>>> runs = [RunSpec(ControllerSpec.of(k, th, an), 0.06, seed=s) for k in ("feedback", "proposed") for s in (1, 2)]
>>> res = tracking_batch(runs)
>>> res.rms().shape
(4,)
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from . import paper
from .control.factory import ControllerSpec
from .control.interface import (FAULT_CALIBRATING, FAULT_NONE, FAULT_OVERTEMPERATURE, FAULT_READING,
                                TRACE_FIELDS)
from .control.variants import predicted_dR_per_K
from .errors import ParameterError
from .experiments import desired_angle_deg
from .loop import DEFAULT_PERIODS, SCORED_PERIODS, TRAJECTORY_START_S, RunResult
from .models import angle_inverse_coefficients
from .params import RigParams
from .rig.physics import _CB_FACTOR, _CC_NUM, _NU0, _RA_CONST, KELVIN
from .rig.physics import FibreConstants
from .rig.virtual import _NOISE_CHUNK, VirtualRig, _make_rates
from .progress import ProgressLike, open_bar
from .validate import check_workers
from .workers import process_pool

__all__ = [
    "RunSpec",
    "BatchedRig",
    "BatchedController",
    "BatchResult",
    "RECORDABLE",
    "run_batch",
    "run_open_loop",
    "tracking_batch",
    "tracking_window",
]

_DEG = 180.0 / math.pi
#: Signals a batch can record, one value per run and sample.
RECORDABLE = ("angle_deg", "angle_true_deg", "wire_C", "fibre_C", "wire_opposing_C", "fibre_opposing_C",
              "v_in_V", "v_applied_V", "v_out_V", "dT_d_K", "dT_est_K", "u_ff", "u_fb", "R_ohm", "fault")


# =========================================================================== specifications
def tracking_window(frequency_Hz: float, periods: int = DEFAULT_PERIODS, scored_periods: int = SCORED_PERIODS,
                    dt_s: float = 0.01) -> tuple[float, tuple[float, float]]:
    """Duration and scoring window of the paper's tracking run, as :func:`tpf.loop.tracking_run` sets them.

    The run is the 5 s rest and ``periods`` periods; it is scored over the last
    ``scored_periods`` (the periodic response).
    """
    if not frequency_Hz > 0:
        raise ParameterError(f"frequency must be > 0 Hz, got {frequency_Hz}")
    if not 1 <= scored_periods <= periods:
        raise ParameterError("need 1 <= scored_periods <= periods")
    period = 1.0 / frequency_Hz
    duration = TRAJECTORY_START_S + periods * period
    window = (TRAJECTORY_START_S + (periods - scored_periods) * period, duration - dt_s)
    return duration, window


@dataclass(frozen=True)
class RunSpec:
    """One closed-loop tracking run of a batch (section IV's experiment).

    Attributes
    ----------
    controller
        The controller.
    frequency_Hz
        Of ``theta_d = -A cos(2 pi f (t - 5)) + A``.
    seed
        Noise seed of the rig (``np.random.default_rng(seed)``).
    rig_params
        The rig's physics (default the calibrated :class:`~tpf.params.RigParams`).
    ambient_C
        Chamber temperature [degC], as ``VirtualRig(ambient=...)``: the fibres'
        torque-free temperature stays ``rig_params.ambient_C``. Default: that.
    periods, scored_periods, amplitude_deg
        As in :func:`tpf.loop.tracking_run`.
    duration_s
        If given, the run lasts this long instead of the rest and ``periods``
        periods, and is scored over its last ``scored_periods`` periods.
    trajectory_deg
        If given, the desired angle as a vectorised function of time [deg]
        instead of the paper's cosine (``duration_s`` is then required, and
        the run is scored from ``TRAJECTORY_START_S`` to its end).
    """

    controller: ControllerSpec
    frequency_Hz: float
    seed: int = 1
    rig_params: RigParams | None = None
    ambient_C: float | None = None
    periods: int = DEFAULT_PERIODS
    scored_periods: int = SCORED_PERIODS
    amplitude_deg: float = paper.TRAJECTORY_AMPLITUDE_DEG
    duration_s: float | None = None
    trajectory_deg: Callable[[np.ndarray], np.ndarray] | None = None

    def __post_init__(self) -> None:
        if self.trajectory_deg is not None and self.duration_s is None:
            raise ParameterError("a run with its own trajectory_deg needs duration_s")

    def timing(self, dt_s: float) -> tuple[int, tuple[float, float]]:
        """Number of samples and scoring window."""
        if self.trajectory_deg is not None:
            n = int(round(float(self.duration_s) / dt_s))
            if n < 2:
                raise ParameterError(f"a run must cover at least two samples, got {self.duration_s} s")
            return n, (min(TRAJECTORY_START_S, (n - 1) * dt_s), (n - 1) * dt_s)
        duration, window = tracking_window(self.frequency_Hz, self.periods, self.scored_periods, dt_s)
        if self.duration_s is not None:
            duration = float(self.duration_s)
            start = max(TRAJECTORY_START_S, duration - self.scored_periods / self.frequency_Hz)
            if start > duration - dt_s:   # shorter than the rest: score the whole run
                start = 0.0
            window = (start, duration - dt_s)
        n = int(round(duration / dt_s))
        if n < 2:
            raise ParameterError(f"a run must cover at least two samples, got {duration} s")
        return n, window

    def trajectory(self, n: int, dt_s: float) -> np.ndarray:
        """Desired angle [deg] at the ``n`` samples, computed as :func:`tpf.loop.run` computes it."""
        t = np.arange(n) * dt_s
        if self.trajectory_deg is not None:
            out = np.asarray(self.trajectory_deg(t), dtype=float)
            if out.shape != (n,) or not np.isfinite(out).all():
                raise ParameterError(f"trajectory_deg must give {n} finite values")
            return out
        return np.asarray(desired_angle_deg(t, self.frequency_Hz, self.amplitude_deg, TRAJECTORY_START_S),
                          dtype=float)


# =========================================================================== the batched rig
def _fibre_arrays(fibres: Sequence[FibreConstants]) -> FibreConstants:
    """One :class:`~tpf.rig.FibreConstants` whose every attribute is an array over the runs."""
    out = FibreConstants.__new__(FibreConstants)
    for name in FibreConstants.__slots__:
        setattr(out, name, np.array([getattr(f, name) for f in fibres], dtype=float))
    return out


class _Pow:
    """``np.power`` with array exponents (libm ``pow``, like Python's ``**`` on floats)."""

    def __init__(self, n: int) -> None:
        self._n = n
        self._cache: dict[float, np.ndarray] = {}

    def __call__(self, base: np.ndarray, exponent: float) -> np.ndarray:
        e = self._cache.get(exponent)
        if e is None:
            e = self._cache[exponent] = np.full(self._n, exponent)
        return np.power(base, e)


class BatchedRig:
    """``n_runs`` virtual rigs (:class:`~tpf.rig.VirtualRig`, camera off), stepped together.

    Parameters
    ----------
    params
        One :class:`~tpf.params.RigParams` per run (all with the same sample
        period and one sub-step per sample).
    seeds
        Noise seed of each run.
    ambient_C
        Constant chamber temperature of each run (``None``: its
        ``params.ambient_C``), as ``VirtualRig(ambient=...)``.

    Notes
    -----
    :meth:`reset`, :meth:`step` and :meth:`snapshot` mirror the rig's
    methods, with arrays in place of floats. Each line of the vectorised
    physics names the line of :mod:`tpf.rig` it reproduces.
    """

    def __init__(self, params: Sequence[RigParams], seeds: Sequence[int],
                 ambient_C: Sequence[float | None] | None = None) -> None:
        params = list(params)
        n = len(params)
        if n == 0:
            raise ParameterError("a batch needs at least one run")
        seeds = [int(s) for s in seeds]
        if len(seeds) != n:
            raise ParameterError(f"{n} parameter sets but {len(seeds)} seeds")
        amb = [None] * n if ambient_C is None else list(ambient_C)
        if len(amb) != n:
            raise ParameterError(f"{n} parameter sets but {len(amb)} ambient temperatures")
        amb = [float(p.ambient_C if a is None else a) for p, a in zip(params, amb)]
        if any(not p.structure.is_default for p in params):
            raise ParameterError("the batch runs the calibrated rig's structure only; run a rig of another "
                                 "structure (RigParams.structure, tpf.rig.structures) with tpf.tracking_run")
        dts = {p.sample_period_s for p in params}
        if len(dts) != 1:
            raise ParameterError(f"all runs of a batch need the same sample period, got {sorted(dts)}")
        self.n_runs = n
        self.sample_period_s = dts.pop()
        self.params = params
        self.seeds = seeds
        self.ambient_C = np.array(amb)
        self.bridges = [p.bridge for p in params]
        self._pow = _Pow(n)
        # ---- rest state: the rig's own fixed point, one VirtualRig per distinct (params, ambient)
        cache: dict[tuple[RigParams, float], tuple] = {}
        rest = []
        for p, a in zip(params, amb):
            key = (p, a)
            if key not in cache:
                rig = VirtualRig(p, seed=0, ambient=a, camera=False)
                cache[key] = (list(rig._x), rig._v_a, rig._encoder_zero_deg, rig._theta_zero_deg,
                              rig._a, rig._b)
            rest.append(cache[key])
        x0 = np.array([r[0] for r in rest]).T
        self._x0 = [x0[i].copy() for i in range(5)]           # T_w,A, T_f,A, T_w,B, T_f,B [degC], theta [rad]
        self._v_a0 = np.array([r[1] for r in rest])
        self._enc_zero = np.array([r[2] for r in rest])
        self._theta_zero_rad = np.array([r[3] for r in rest]) / _DEG   # as snapshot(): theta_zero_deg / _DEG
        fa = [r[4] for r in rest]
        fb = [r[5] for r in rest]
        self._fa = _fibre_arrays(fa)
        self._fb = _fibre_arrays(fb)
        col = np.array
        # ---- constants of rigcore.pack (the integrator), computed per run exactly as the rig computes them
        air = [p.chamber_air_speed_m_per_s for p in params]
        self._t0 = col([p.ambient_C for p in params])   # torque-free temperature
        self._r2 = col([p.bridge.R2_ohm for p in params])
        self._ra_a = col([_RA_CONST * f.d_out**3 for f in fa])
        self._ra_b = col([_RA_CONST * f.d_out**3 for f in fb])
        self._kd_a = col([0.0241 / f.d_out for f in fa])
        self._kd_b = col([0.0241 / f.d_out for f in fb])
        self._re_a = col([s * f.d_out / _NU0 for s, f in zip(air, fa)])
        self._re_b = col([s * f.d_out / _NU0 for s, f in zip(air, fb)])
        self._inv_bsum = col([1.0 / (a.b + b.b) for a, b in zip(fa, fb)])
        # the rate equations themselves: rig._make_rates, unchanged, on array-valued constants
        self._rates_a, self._cond_a = _make_rates(self._fa, self._r2)
        self._rates_b, self._cond_b = _make_rates(self._fb, self._r2)
        # ---- constants of rigcore.drive
        ins = [p.instruments for p in params]
        self._dac_lsb = col([i.dac_lsb_V for i in ins])
        self._amp_max_V = col([i.amplifier_max_V for i in ins])
        self._amp_max_A = col([i.amplifier_max_A for i in ins])
        self._g_ref = col([1.0 / (2.0 * p.bridge.R1_ohm) for p in params])
        # ---- constants of rigcore.read
        self._gain = col([p.bridge.gain for p in params])
        self._adc_lsb = col([i.adc_lsb_V for i in ins])
        self._lim = col([i.adc_range_V for i in ins])
        self._top = self._lim - self._adc_lsb           # rig: top = lim - lsb
        self._offset = col([i.bridge_offset_V for i in ins])
        self._sigma = col([i.bridge_noise_V for i in ins])
        self._res = col([i.encoder_resolution_deg for i in ins])
        self._res_safe = np.where(self._res > 0, self._res, 1.0)
        self._all_res = bool((self._res > 0).all())
        self._all_forced = bool((self._re_a > 0.0).all() and (self._re_b > 0.0).all())
        self._zeros = np.zeros(n)
        self.reset()

    # ------------------------------------------------------------------ noise
    def _refill(self) -> None:
        """A new chunk of 4096 normals per run (rig: ``ns[0].standard_normal(chunk).tolist()``), runs as columns."""
        buf = self._noise_rows
        for g, row in zip(self._rngs, buf):
            g.standard_normal(out=row)          # the same normals as standard_normal(chunk)
        self._noise = np.ascontiguousarray(buf.T)

    def _normals(self) -> tuple[np.ndarray, np.ndarray]:
        """The two normals of the next reading (rig: ``nbuf[i]``, ``nbuf[i + 1]``, refill when ``i >= chunk - 1``)."""
        i = self._ni
        if i >= _NOISE_CHUNK - 1:
            self._refill()
            i = 0
        self._ni = i + 2
        return self._noise[i], self._noise[i + 1]

    # ------------------------------------------------------------------ instruments
    def _drive(self, f: FibreConstants, v_cmd: np.ndarray, tw: np.ndarray) -> np.ndarray:
        """rigcore.drive: DA quantisation and amplifier limits, ``v_cmd -> v_applied``."""
        lsb = self._dac_lsb
        v = np.floor(v_cmd / lsb + 0.5) * lsb                      # v = ((v_cmd / lsb + 0.5) // 1.0) * lsb
        v = np.minimum(v, self._amp_max_V)                         # if v > v_max: v = v_max
        g = 1.0 / (f.r20 * (1.0 + f.alpha * (tw - 20.0)) + self._r2) + self._g_ref
        v = np.where(v * g > self._amp_max_A, self._amp_max_A / g, v)  # if v * g > i_max: v = i_max / g
        return np.where(v_cmd > 0.0, v, 0.0)                       # if not v_cmd > 0.0: return 0.0

    def _bridge(self, f: FibreConstants, v_e: np.ndarray, tw: np.ndarray, noise: np.ndarray) -> np.ndarray:
        """rigcore._bridge, one bridge: amplifier output with noise, offset, AD clipping and quantisation."""
        v = self._sigma * noise                                                        # v = sigma * nbuf[i]
        r2 = self._r2
        if v_e is not self._zeros:                                                     # (not all undriven)
            v = np.where(v_e > 0.0,                                                    # if v_a > 0.0:
                         v + (self._gain * v_e * (r2 / (f.r20 * (1.0 + f.alpha * (tw - 20.0)) + r2) - 0.5)
                              + self._offset), v)
        top, lim = self._top, self._lim
        v = np.minimum(np.maximum(v, -lim), top)                   # v = top if v > top else (-lim if v < -lim else v)
        lsb = self._adc_lsb
        return np.floor(v / lsb + 0.5) * lsb                       # ((v / lsb + 0.5) // 1.0) * lsb

    def _read(self, v_a: np.ndarray, v_b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """rigcore.read: ``(v_out, v_out_opposing, angle_deg)`` at the current state (camera off)."""
        x = self._x
        n0, n1 = self._normals()
        va = self._bridge(self._fa, v_a, x[0], n0)
        vb = self._bridge(self._fb, v_b, x[2], n1)
        theta_deg = x[4] * _DEG
        res = self._res
        if self._all_res:
            angle = np.floor(theta_deg / res + 0.5) * res - self._enc_zero     # ((th / res + 0.5) // 1.0) * res - zero
        else:
            angle = np.where(res > 0, np.floor(theta_deg / self._res_safe + 0.5) * res, theta_deg) - self._enc_zero
        return va, vb, angle

    # ------------------------------------------------------------------ physics
    def _h_conv(self, tw: np.ndarray, ta: np.ndarray, ra_k: np.ndarray, kd: np.ndarray,
                re_k: np.ndarray) -> np.ndarray:
        """rigcore.h_conv: mixed convection, Churchill-Chu with Churchill-Bernstein."""
        p = self._pow
        film = 0.5 * (tw + ta) + KELVIN                      # film = 0.5 * (tw + ta) + k_c
        x = film / KELVIN                                    # x = film / k_c
        d = np.abs(tw - ta)                                  # d = tw - ta if tw > ta else ta - tw
        root = 0.60 + _CC_NUM * p(ra_k * d / (film * p(x, 3.5)), 0.16666666666666666)
        nu = root * root                                     # nu = root * root
        nu_f = 0.3 + _CB_FACTOR * p(re_k / p(x, 1.75), 0.5)  # if re_k > 0.0: nu_f = ...
        mixed = p(nu * nu * nu + nu_f * nu_f * nu_f, 0.3333333333333333)
        nu = mixed if self._all_forced else np.where(re_k > 0.0, mixed, nu)
        return nu * kd * p(x, 0.81)                          # return nu * kd * x**0.81

    def _advance(self, va: np.ndarray, vb: np.ndarray, ta: np.ndarray, h: float) -> None:
        """rigcore.advance: one Heun step of both fibres and the joint, in place."""
        x = self._x
        tw_a, tf_a, tw_b, tf_b, th = x
        tak = ta + KELVIN
        tak = tak * tak
        tak4 = tak * tak
        hh = 0.5 * h
        gw, gf = self._cond_a(self._h_conv(tw_a, ta, self._ra_a, self._kd_a, self._re_a))
        k1w, k1f = self._rates_a(tw_a, tf_a, va, gw, gf, ta, tak4)
        pw_a = tw_a + h * k1w
        pf_a = tf_a + h * k1f
        k2w, k2f = self._rates_a(pw_a, pf_a, va, gw, gf, ta, tak4)
        x[0] = tw_a + hh * (k1w + k2w)   # (x is a list of arrays: these rebind, the old arrays are untouched)
        x[1] = tf_a + hh * (k1f + k2f)
        # An undriven fibre at ambient exchanges no heat: the rig skips it (its rates are exactly zero).
        # ``vb is None``: no run drives it, and :meth:`step` knows all opposing fibres are at ambient.
        driven = None if vb is None else (vb != 0.0) | (tw_b != ta) | (tf_b != ta)
        if driven is not None and driven.any():
            gw, gf = self._cond_b(self._h_conv(tw_b, ta, self._ra_b, self._kd_b, self._re_b))
            k1w, k1f = self._rates_b(tw_b, tf_b, vb, gw, gf, ta, tak4)
            pw_b = tw_b + h * k1w
            pf_b = np.where(driven, tf_b + h * k1f, tf_b)
            k2w, k2f = self._rates_b(pw_b, pf_b, vb, gw, gf, ta, tak4)
            x[2] = np.where(driven, tw_b + hh * (k1w + k2w), tw_b)
            x[3] = np.where(driven, tf_b + hh * (k1f + k2f), tf_b)
        else:
            pf_b = tf_b
        # the joint, at both stages; stiffness k = k0 (1 - beta (T_f - T_0)), floored at 0.2 k0
        fa, fb, t0 = self._fa, self._fb, self._t0
        if vb is None:   # opposing fibre at rest: its terms are constants (computed by the same lines)
            kb, tb, kb2, tb2 = self._b_rest_terms
        else:
            sb = 1.0 - fb.beta_k * (tf_b - t0)
            kb, tb = fb.k0 * np.maximum(sb, 0.2), fb.c * (tf_b - t0)
            sb = 1.0 - fb.beta_k * (pf_b - t0)
            kb2, tb2 = fb.k0 * np.maximum(sb, 0.2), fb.c * (pf_b - t0)
        sa = 1.0 - fa.beta_k * (tf_a - t0)
        kk = fa.k0 * np.maximum(sa, 0.2) + kb                      # ka0 (sa if sa > 0.2 else 0.2) + kb0 (...)
        k1 = (fa.c * (tf_a - t0) - tb - kk * th) * self._inv_bsum  # (ca (tf_a - t0) - cb (tf_b - t0) - kk th) / b
        pth = th + h * k1
        sa = 1.0 - fa.beta_k * (pf_a - t0)
        kk = fa.k0 * np.maximum(sa, 0.2) + kb2
        k2 = (fa.c * (pf_a - t0) - tb2 - kk * pth) * self._inv_bsum
        x[4] = th + hh * (k1 + k2)

    # ------------------------------------------------------------------ interface
    def reset(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every run at rest, noise re-seeded; returns the first readings ``(v_out, v_out_opposing, angle_deg)``."""
        self._rngs = [np.random.default_rng(s) for s in self.seeds]
        self._noise_rows = np.empty((self.n_runs, _NOISE_CHUNK))
        self._refill()
        self._ni = 0
        self._x = [a.copy() for a in self._x0]
        self._v_a = self._v_a0.copy()
        self._v_b = self._zeros
        # are all opposing fibres undriven and at ambient (so that the rig would skip them)?
        self._b_at_rest = bool(((self._x[2] == self.ambient_C) & (self._x[3] == self.ambient_C)).all())
        fb, t0, tf_b = self._fb, self._t0, self._x[3]
        sb = 1.0 - fb.beta_k * (tf_b - t0)
        self._b_rest_terms = (fb.k0 * np.maximum(sb, 0.2), fb.c * (tf_b - t0)) * 2
        return self._read(self._v_a, self._v_b)

    def step(self, v_in: np.ndarray, v_in_opposing: np.ndarray | None = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Apply the drives for one sample period; return the readings at its end."""
        x = self._x
        va = self._v_a = self._drive(self._fa, np.asarray(v_in, dtype=float), x[0])
        if v_in_opposing is None and self._b_at_rest:
            # no opposing drive (the DA board gives 0 V for a command of 0): skip, as the rig does
            self._v_b = self._zeros
            self._advance(va, None, self.ambient_C, self.sample_period_s)
        else:
            if v_in_opposing is None:
                v_in_opposing = self._zeros
            vb = self._v_b = self._drive(self._fb, np.asarray(v_in_opposing, dtype=float), x[2])
            self._advance(va, vb, self.ambient_C, self.sample_period_s)
            self._b_at_rest = bool(((x[2] == self.ambient_C) & (x[3] == self.ambient_C)).all()
                                   and not vb.any())
        return self._read(va, self._v_b)

    def snapshot(self) -> tuple[np.ndarray, ...]:
        """As ``VirtualRig.snapshot``: wire, fibre, opposing wire and fibre [degC], angle [rad], drives [V]."""
        x = self._x
        return (x[0], x[1], x[2], x[3], x[4] - self._theta_zero_rad, self._v_a, self._v_b)


# =========================================================================== the batched controller
class BatchedController:
    """The paper's controllers (and the variants) for ``n_runs`` runs at once.

    One :class:`ControllerSpec` per run; the rig's bridge of each run (as
    :class:`~tpf.control.factory.ControllerSpec` uses ``rig.bridge``). Each step mirrors
    :meth:`tpf.control.EstimatedTemperatureController.command` and
    :meth:`tpf.control.estimate.ModelEstimator.update` (and, for variants,
    :meth:`tpf.control.variants.VariantController.command`), with ``np.where`` for
    their branches.
    """

    def __init__(self, specs: Sequence[ControllerSpec], bridges: Sequence) -> None:
        specs = list(specs)
        n = len(specs)
        if len(bridges) != n:
            raise ParameterError(f"{n} controllers but {len(bridges)} bridges")
        dts = {s.config.dt_s for s in specs}
        if len(dts) != 1:
            raise ParameterError(f"all controllers of a batch need the same dt, got {sorted(dts)}")
        self.specs = specs
        self.n_runs = n
        self.dt = dts.pop()
        col = np.array
        cfg = [s.config for s in specs]
        self.kp = col([c.kp for c in cfg])
        self.ki = col([c.ki for c in cfg])
        self.v_min = col([c.v_min_V for c in cfg])
        self.v_max = col([c.v_max_V for c in cfg])
        coef = [angle_inverse_coefficients(s.angle, s.config.tau_s, s.config.dt_s) for s in specs]
        self.a1, self.a2, self.a3 = (col([c[i] for c in coef]) for i in range(3))
        self.b1, self.b2, self.b3, self.b4, self.b5 = (
            col([getattr(s.thermal, f"b{i}") for s in specs]) for i in range(1, 6))
        self.feedforward = col([s.feedforward for s in specs], dtype=bool)
        self.ff_prev_desired = col([s.ff_previous == "desired" for s in specs], dtype=bool)
        self.max_rise = col([float(s.max_rise_K) for s in specs])
        self.u_ff_limit = col([4.0 * s.config.v_max_V**2 if s.u_ff_limit is None else float(s.u_ff_limit)
                               for s in specs])
        self.R2 = col([b.R2_ohm for b in bridges])
        self._r3x2 = col([2.0 * b.R3_ohm for b in bridges])
        self._r4 = col([b.R4_ohm for b in bridges])
        self.plausible = col([s.plausible_dR for s in specs])
        opts = [s.estimator_options for s in specs]
        self._lagged = col([o.input_alignment == "lagged" for o in opts], dtype=bool)
        self._given = col([o.r_o_method == "given" for o in opts], dtype=bool)
        self._n_rest = col([int(round(o.rest_s / s.config.dt_s)) if o.r_o_method == "rest_mean" else 0
                            for o, s in zip(opts, specs)])
        self._first = ~self._given & ((col([o.r_o_method == "first_sample" for o in opts], dtype=bool))
                                      | (self._n_rest <= 1))
        self._r_o_given = col([o.r_o_ohm if o.r_o_method == "given" else np.nan for o in opts], dtype=float)
        self._aw_cond = col([s.anti_windup == "conditional" for s in specs], dtype=bool)
        self._aw_back = col([s.anti_windup == "back_calculation" for s in specs], dtype=bool)
        tt = [(s.tracking_time_s if s.tracking_time_s is not None
               else (s.config.kp / s.config.ki if s.config.ki > 0 else math.inf)) for s in specs]
        self._tt = col(tt, dtype=float)
        self._ki_safe = np.where(self.ki > 0, self.ki, 1.0)
        self._ffr_zero = col([s.ff_resistance == "zero" for s in specs], dtype=bool)
        self._ffr_pred = col([s.ff_resistance == "predicted" for s in specs], dtype=bool)
        self._ff_ref = col([s.ff_reference_C for s in specs])
        self.any_aw = bool(self._aw_cond.any() or self._aw_back.any())
        self.any_ffr = bool(self._ffr_zero.any() or self._ffr_pred.any())
        self.any_ff = bool(self.feedforward.any())
        self.all_ff = bool(self.feedforward.all())
        self._any_lagged = bool(self._lagged.any())
        self._true = np.ones(n, dtype=bool)
        self._all_prev_desired = bool(self.ff_prev_desired.all())
        self._neg_lim = -self.u_ff_limit
        self._v_max2 = self.v_max * self.v_max
        self._v_min2 = self.v_min * self.v_min
        self._zeros = np.zeros(n)
        self._no_fault = np.zeros(n, dtype=np.int64)

    # ------------------------------------------------------------------ estimator (tpf.control.estimate.ModelEstimator)
    def _resistance(self, v_out: np.ndarray, v_e: np.ndarray) -> np.ndarray:
        """Eq. (14), as ``ModelEstimator._resistance``; ``nan`` where the bridge is not driven."""
        den = self._r3x2 * v_out + self._r4 * v_e
        bad = (den == 0.0) | (v_e <= 0.0)
        if not bad.any():
            return (self._r4 * v_e - self._r3x2 * v_out) / den * self.R2
        return np.where(bad, np.nan, (self._r4 * v_e - self._r3x2 * v_out) / np.where(bad, 1.0, den) * self.R2)

    def _set_r_o(self, mask: np.ndarray, r_o: np.ndarray) -> None:
        """``ModelEstimator._set_r_o`` for the runs in ``mask``."""
        self.R_o = np.where(mask, r_o, self.R_o)
        v_o = self.v_min * self.R2 / (r_o + self.R2)                  # v_o = v_rest * r2 / (r_o + r2)
        self._v_o2 = np.where(mask, v_o * v_o, self._v_o2)
        R = self.R
        self.dR = np.where(mask, np.where(R == R, R - r_o, 0.0), self.dR)
        self.ready = self.ready | mask

    def _accumulate(self, mask: np.ndarray, R: np.ndarray) -> None:
        """``ModelEstimator._accumulate`` for the runs in ``mask``: the rest mean of eq. (14)."""
        good = mask & (R == R) & (R > 0)
        self._sum = np.where(good, self._sum + R, self._sum)
        self._count = self._count + good
        done = mask & (self._count >= self._n_rest)
        if done.any():
            self._set_r_o(done, self._sum / np.where(self._count > 0, self._count, 1))

    def _estimate(self, v_out: np.ndarray, v_e: np.ndarray) -> np.ndarray:
        """``ModelEstimator.update``: eq. (14), then eq. (7); returns ``dT_k``."""
        R = self._resistance(v_out, v_e)
        self.R = R
        not_ready = None
        if not self._all_ready:
            not_ready = ~self.ready
            self._accumulate(not_ready, R)
            self._all_ready = bool(self.ready.all()) and not not_ready.any()
            if self._all_ready:
                self._dR_bound = self.plausible * self.R_o
        r_o = self.R_o
        dR = R - r_o
        if not_ready is None:
            bad = ~(R > 0.0) | (np.abs(dR) > self._dR_bound)              # the same, bound cached
        else:
            bad = ~(R > 0.0) | (np.abs(R - r_o) > self.plausible * r_o)   # lost or absurd: hold
        v = v_e * self.R2 / (R + self.R2)
        dV2 = v * v - self._v_o2
        new = (self.b1 * self._prev_out + self.b2 * dR + self.b3 * dV2 + self.b4 * dR * dR
               + self.b5 * dR * dV2)                                    # eq. (7)
        if not_ready is None and not bad.any():   # every run calibrated, every reading good
            self.valid = self._true
            self.dR = dR
            self._prev_out = new
            if self._any_lagged:
                out = np.where(self._lagged, self._lag, new)
                self._lag = np.where(self._lagged, new, self._lag)
            else:
                out = new
            self.estimate = out
            return out
        good = ~bad if not_ready is None else ~not_ready & ~bad
        self.valid = ~bad if not_ready is None else np.where(not_ready, R == R, ~bad)
        self.dR = np.where(good, dR, self.dR)
        self._prev_out = np.where(good, new, self._prev_out)
        out = np.where(self._lagged, self._lag, new)
        self._lag = np.where(good & self._lagged, new, self._lag)
        self.estimate = np.where(good, out, self.estimate)
        return self.estimate if not_ready is None else np.where(not_ready, 0.0, self.estimate)

    # ------------------------------------------------------------------ controller
    def reset(self, first_v_out: np.ndarray) -> None:
        """Start every run with its first reading (``EstimatedTemperatureController.reset``)."""
        n = self.n_runs
        z = np.zeros(n)
        self._v_last = self.v_min.copy()
        self._integral = z.copy()
        self._dT_d_prev = z.copy()
        self._inv_dT = z.copy()
        self._inv_theta = z.copy()
        # ModelEstimator.__init__ and start()
        self.R = self._resistance(first_v_out, self._v_last)
        self.dR = z.copy()
        self.estimate = z.copy()
        self.R_o = np.full(n, np.nan)
        self._v_o2 = z.copy()
        self.ready = np.zeros(n, dtype=bool)
        self.valid = np.ones(n, dtype=bool)
        self._prev_out = z.copy()
        self._lag = z.copy()
        self._sum = z.copy()
        self._count = np.zeros(n, dtype=np.int64)
        self._set_r_o(self._given, self._r_o_given)
        self._set_r_o(self._first, self.R)
        rest = ~self._given & ~self._first
        if rest.any():
            self._accumulate(rest, self.R)
        self._all_ready = bool(self.ready.all())
        if self._all_ready:
            self._dR_bound = self.plausible * self.R_o
        self.fault = np.zeros(n, dtype=np.int64)
        self.dT_d = self.dT_est = self.u_ff = self.u_fb = z

    def _feedforward(self, dT_d: np.ndarray, dT_est: np.ndarray) -> np.ndarray:
        """Eqs. (8) and (11), bounded by ``u_ff_limit`` (``_feedforward`` of the controller and its variants)."""
        dR, R = self.dR, self.R
        if self.any_ffr:
            r_o = self.R_o
            pred = predicted_dR_per_K(r_o, self._ff_ref) * dT_d
            dR = np.where(self._ffr_zero, 0.0, np.where(self._ffr_pred, pred, dR))
            R = np.where(self._ffr_zero | self._ffr_pred, r_o + dR, R)
        prev = self._dT_d_prev if self._all_prev_desired else np.where(self.ff_prev_desired, self._dT_d_prev, dT_est)
        den = self.b3 + self.b5 * dR
        num = dT_d - self.b1 * prev - dR * (self.b2 + self.b4 * dR)
        lim = self.u_ff_limit
        scale = (R + self.R2) / self.R2
        u = scale * scale * num / den
        u = np.minimum(np.maximum(u, self._neg_lim), lim)     # lim if u > lim else (-lim if u < -lim else u)
        stuck = den <= 1e-9                                   # no input reaches the target: the bound
        return np.where(stuck, np.where(num > 0, lim, self._neg_lim), u) if stuck.any() else u

    def command(self, v_out: np.ndarray, theta_d_deg: np.ndarray) -> np.ndarray:
        """One sample of every run: estimate, eq. (4), eqs. (9)-(13); returns ``V_in``."""
        dT_est = self._estimate(v_out, self._v_last)
        theta = theta_d_deg * 0.017453292519943295
        dT_d = self.a1 * self._inv_dT + self.a2 * theta - self.a3 * self._inv_theta   # eq. (4)
        self._inv_dT = dT_d
        self._inv_theta = theta
        over = dT_est >= self.max_rise
        all_ok = self._all_ready and not over.any() and self.valid is self._true
        if all_ok:
            fault = self._no_fault
            ok = self._true
        else:
            # the verdict of tpf.control.interface.interlock_fault, run by run
            fault = np.where(~self.ready, FAULT_CALIBRATING,
                             np.where(~self.valid, FAULT_READING, np.where(over, FAULT_OVERTEMPERATURE, FAULT_NONE)))
            ok = fault == 0
        e = dT_d - dT_est                                                       # eq. (10)
        integral = self._integral + e * self.dt
        u_fb = self.kp * e + self.ki * integral                                 # eq. (9)
        if not self.any_ff:
            u_ff = self._zeros
        elif all_ok and self.all_ff:
            u_ff = self._feedforward(dT_d, dT_est)                              # eqs. (8), (11)
        else:
            u_ff = np.where(ok & self.feedforward, self._feedforward(dT_d, dT_est), 0.0)
        v_max2, v_min2 = self._v_max2, self._v_min2
        if self.any_aw:
            vd2 = u_ff + u_fb
            hold = self._aw_cond & (((vd2 > v_max2) & (e > 0.0)) | ((vd2 < v_min2) & (e < 0.0)))
            integral = np.where(hold, self._integral, integral)
            u_fb = np.where(hold, self.kp * e + self.ki * integral, u_fb)
            sat = np.where(vd2 > v_max2, v_max2, np.where(vd2 > v_min2, vd2, v_min2))
            bled = integral + (sat - vd2) * self.dt / (self._ki_safe * self._tt)
            integral = np.where(self._aw_back & (self.ki > 0.0), bled, integral)
        if all_ok:
            self._integral = integral
        else:
            self._integral = np.where(ok, integral, self._integral)
            u_fb = np.where(ok, u_fb, 0.0)
        vd2 = u_ff + u_fb                                                       # eq. (12)
        v = np.where(vd2 > v_max2, self.v_max, np.where(vd2 > v_min2, np.sqrt(np.maximum(vd2, 0.0)),
                                                        self.v_min))            # eq. (13)
        if not all_ok:
            v = np.where(ok, v, self.v_min)
        self.fault = fault
        self._dT_d_prev = dT_d
        self._v_last = v
        self.dT_d, self.dT_est, self.u_ff, self.u_fb = dT_d, dT_est, u_ff, u_fb
        return v


# =========================================================================== results
@dataclass(frozen=True)
class BatchResult:
    """The runs of a batch: per-run metadata and recorded signals.

    Attributes
    ----------
    runs
        The :class:`RunSpec` of each run.
    labels
        Controller label of each run.
    time_s
        Sample times of the longest run.
    n_samples
        Samples of each run (shorter runs are padded with ``nan``).
    windows
        Scoring window of each run, ``(n_runs, 2)``.
    signals
        Recorded signals (:data:`RECORDABLE`), each ``(n_runs, n_max)``;
        ``theta_d_deg`` is always there.
    v_max_V
        ``V_max`` of each run's controller.
    wall_s
        Wall time of the simulation.
    """

    runs: tuple[RunSpec, ...]
    labels: tuple[str, ...]
    time_s: np.ndarray
    n_samples: np.ndarray
    windows: np.ndarray
    signals: dict[str, np.ndarray]
    v_max_V: np.ndarray
    wall_s: float = 0.0

    @property
    def n_runs(self) -> int:
        return len(self.runs)

    def signal(self, name: str, i: int) -> np.ndarray:
        """Signal ``name`` of run ``i``, over its own samples."""
        if name not in self.signals:
            raise ParameterError(f"{name!r} was not recorded (recorded: {', '.join(sorted(self.signals))})")
        return self.signals[name][i, : int(self.n_samples[i])]

    def run_result(self, i: int) -> RunResult:
        """Run ``i`` as a :class:`~tpf.loop.RunResult` (signals not recorded are ``nan``)."""
        n = int(self.n_samples[i])
        nan = np.full(n, np.nan)

        def get(name: str) -> np.ndarray:
            return self.signals[name][i, :n] if name in self.signals else nan

        spec = self.runs[i]
        fibre = get("fibre_C")
        extra = {k: get(k) for k in ("fibre_opposing_C", "wire_opposing_C") if k in self.signals}
        return RunResult(
            controller=self.labels[i], frequency_Hz=spec.frequency_Hz, time_s=self.time_s[:n],
            theta_d_deg=get("theta_d_deg"), angle_deg=get("angle_deg"), angle_true_deg=get("angle_true_deg"),
            dT_d_K=get("dT_d_K"), dT_est_K=get("dT_est_K"), dT_true_K=fibre - fibre[0],
            fibre_true_C=fibre, wire_true_C=get("wire_C"), v_in_V=get("v_in_V"), v_in_opposing_V=np.zeros(n),
            v_applied_V=get("v_applied_V"), u_ff=get("u_ff"), u_fb=get("u_fb"), R_ohm=get("R_ohm"),
            fault=get("fault"), v_max_V=float(self.v_max_V[i]),
            rms_window_s=(float(self.windows[i, 0]), float(self.windows[i, 1])), extra=extra,
            meta={"seed": spec.seed, "periods": spec.periods, "scored_periods": spec.scored_periods,
                  "batched": True},
        )

    def rms(self, true_angle: bool = False) -> np.ndarray:
        """RMS tracking error [deg] of every run (:meth:`tpf.loop.RunResult.rms`)."""
        return np.array([self.run_result(i).rms(true_angle=true_angle) for i in range(self.n_runs)])

    def phase_lag_s(self) -> np.ndarray:
        """Phase lag [s] of every run (:meth:`tpf.loop.RunResult.phase_lag_s`)."""
        return np.array([self.run_result(i).phase_lag_s() for i in range(self.n_runs)])

    def max_fibre_temperature_C(self) -> np.ndarray:
        """Highest true fibre temperature of every run [degC]."""
        return np.array([float(np.max(self.signal("fibre_C", i))) for i in range(self.n_runs)])

    def plot(self, ax=None, runs: Sequence[int] | None = None, signal: str = "angle_deg"):
        """Overlay ``signal`` of some runs (default up to 8) with their desired angles."""
        import matplotlib.pyplot as plt

        if ax is None:
            _, ax = plt.subplots(figsize=(9, 4))
        idx = list(range(min(self.n_runs, 8))) if runs is None else list(runs)
        for j, i in enumerate(idx):
            n = int(self.n_samples[i])
            t = self.time_s[:n]
            spec = self.runs[i]
            ax.plot(t, self.signal(signal, i), lw=0.9, color=f"C{j % 10}",
                    label=f"{self.labels[i]}, {spec.frequency_Hz:g} Hz, seed {spec.seed}")
            if signal.startswith("angle"):
                ax.plot(t, self.signal("theta_d_deg", i), lw=0.7, ls="--", color=f"C{j % 10}")
        ax.set_xlabel("time [s]")
        units = {"angle_deg": "angle [deg]", "angle_true_deg": "true angle [deg]", "fibre_C": "fibre [degC]",
                 "wire_C": "winding [degC]", "v_in_V": "command [V]", "dT_est_K": "estimated rise [K]"}
        ax.set_ylabel(units.get(signal, signal))
        ax.legend(fontsize=7, loc="upper right")
        return ax.figure


# =========================================================================== the loop
def run_batch(rig: BatchedRig, controller: BatchedController, trajectories: np.ndarray,
              record: Sequence[str] = RECORDABLE, progress: ProgressLike = False) -> dict[str, np.ndarray]:
    """Advance all runs together, as :func:`tpf.loop.run` advances one.

    Parameters
    ----------
    rig, controller
        Of the same number of runs.
    trajectories
        Desired angle [deg], shape ``(n_steps, n_runs)`` (one row per sample).
    record
        Names from :data:`RECORDABLE` to keep.
    progress
        ``True``: a tqdm bar on stderr; ``None``/``False``: silent; or a bar
        factory (:mod:`tpf.progress`). It counts time steps.

    Returns
    -------
    dict
        Each recorded signal as ``(n_runs, n_steps)``.
    """
    unknown = set(record) - set(RECORDABLE)
    if unknown:
        raise ParameterError(f"cannot record {sorted(unknown)}; choose from {', '.join(RECORDABLE)}")
    thd = np.asarray(trajectories, dtype=float)
    n_steps, n_runs = thd.shape
    if n_runs != rig.n_runs or n_runs != controller.n_runs:
        raise ParameterError("rig, controller and trajectories must have the same number of runs")
    rec = {name: np.empty((n_steps, n_runs)) for name in record}
    truth_names = [k for k in ("wire_C", "fibre_C", "wire_opposing_C", "fibre_opposing_C", "angle_true_deg")
                   if k in rec]
    snap_index = {"wire_C": 0, "fibre_C": 1, "wire_opposing_C": 2, "fibre_opposing_C": 3, "angle_true_deg": 4}
    want_applied = "v_applied_V" in rec
    ctrl_attr = {field: key for key, field in TRACE_FIELDS.items()}
    ctrl_names = [k for k in ctrl_attr if k in rec]
    rec_angle = rec.get("angle_deg")
    rec_vin = rec.get("v_in_V")
    rec_vout = rec.get("v_out_V")
    v_out, _, angle = rig.reset()
    controller.reset(v_out)
    steps = range(n_steps)
    bar = open_bar(progress, n_steps, f"{n_runs} runs", unit="step", leave=False, mininterval=0.5)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for k in steps:
            if rec_angle is not None:
                rec_angle[k] = angle
            if rec_vout is not None:
                rec_vout[k] = v_out
            if truth_names:
                snap = rig.snapshot()
                for name in truth_names:
                    rec[name][k] = snap[snap_index[name]]
            v = controller.command(v_out, thd[k])
            if rec_vin is not None:
                rec_vin[k] = v
            for name in ctrl_names:
                rec[name][k] = getattr(controller, ctrl_attr[name])
            v_out, _, angle = rig.step(v)
            if want_applied:
                rec["v_applied_V"][k] = rig._v_a   # applied over [t_k, t_k+1] (snapshot k+1)
            if k % 500 == 499:
                bar.update(500)
    bar.update(n_steps % 500)
    bar.close()
    out = {}
    for name, arr in rec.items():
        a = np.ascontiguousarray(arr.T)
        if name == "angle_true_deg":
            a = np.degrees(a)
        out[name] = a
    return out


def run_open_loop(rig: BatchedRig, commands: np.ndarray, commands_opposing: np.ndarray | None = None
                  ) -> dict[str, np.ndarray]:
    """Drive every run of ``rig`` open loop and record readings and truth.

    As stepping each :class:`~tpf.rig.VirtualRig` with ``rig.step(commands[k])``
    after ``rig.reset()`` (the experiments of :mod:`tpf.experiments`).

    Parameters
    ----------
    rig
        The batched rig (it is reset first).
    commands, commands_opposing
        Drive commands [V], ``(n_steps, n_runs)``: row ``k`` is applied over
        ``[t_k, t_k+1]``.

    Returns
    -------
    dict
        ``(n_runs, n_steps + 1)`` arrays, column ``k`` at ``t_k`` (the reset
        reading first): ``v_out_V``, ``v_out_opposing_V``, ``angle_deg``
        (encoder), ``angle_true_deg``, ``wire_C``, ``fibre_C``,
        ``wire_opposing_C``, ``fibre_opposing_C``.
    """
    cmd = np.asarray(commands, dtype=float)
    n_steps, n_runs = cmd.shape
    if n_runs != rig.n_runs:
        raise ParameterError(f"commands are for {n_runs} runs, the rig has {rig.n_runs}")
    opp = None if commands_opposing is None else np.asarray(commands_opposing, dtype=float)
    if opp is not None and opp.shape != cmd.shape:
        raise ParameterError("commands_opposing must have the shape of commands")
    names = ("v_out_V", "v_out_opposing_V", "angle_deg", "angle_true_deg", "wire_C", "fibre_C",
             "wire_opposing_C", "fibre_opposing_C")
    rec = {k: np.empty((n_steps + 1, n_runs)) for k in names}

    def store(k: int, reading) -> None:
        rec["v_out_V"][k], rec["v_out_opposing_V"][k], rec["angle_deg"][k] = reading
        snap = rig.snapshot()
        for j, name in enumerate(("wire_C", "fibre_C", "wire_opposing_C", "fibre_opposing_C", "angle_true_deg")):
            rec[name][k] = snap[j]

    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        store(0, rig.reset())
        for k in range(n_steps):
            store(k + 1, rig.step(cmd[k], None if opp is None else opp[k]))
    out = {k: np.ascontiguousarray(v.T) for k, v in rec.items()}
    out["angle_true_deg"] = np.degrees(out["angle_true_deg"])
    return out


def _concat(parts: Sequence[BatchResult], wall_s: float) -> BatchResult:
    """One :class:`BatchResult` from the results of consecutive groups of runs."""
    n_max = max(len(p.time_s) for p in parts)
    signals = {}
    for name in parts[0].signals:
        blocks = []
        for p in parts:
            a = p.signals[name]
            if a.shape[1] < n_max:
                a = np.concatenate([a, np.full((a.shape[0], n_max - a.shape[1]), np.nan)], axis=1)
            blocks.append(a)
        signals[name] = np.concatenate(blocks, axis=0)
    longest = max(parts, key=lambda p: len(p.time_s))
    return BatchResult(runs=tuple(r for p in parts for r in p.runs), labels=tuple(lb for p in parts for lb in p.labels),
                       time_s=longest.time_s, n_samples=np.concatenate([p.n_samples for p in parts]),
                       windows=np.concatenate([p.windows for p in parts]), signals=signals,
                       v_max_V=np.concatenate([p.v_max_V for p in parts]), wall_s=wall_s)


def _batch_worker(args: tuple) -> BatchResult:
    runs, record = args
    return tracking_batch(runs, record=record, progress=False, workers=1)


def tracking_batch(runs: Sequence[RunSpec], record: Sequence[str] | str = "all",
                   progress: ProgressLike = False, workers: int = 1) -> BatchResult:
    """Run the paper's tracking experiment (section IV) for every :class:`RunSpec`, batched.

    Each run's result equals ``tpf.loop.tracking_run`` (or :func:`tpf.loop.run`)
    with a ``VirtualRig(rig_params, seed, ambient=ambient_C, camera=False)``
    and ``spec.controller.build(rig.bridge)``. Runs of different lengths are
    advanced together and each is cut at its own end.

    Parameters
    ----------
    runs
        The runs.
    record
        ``"all"`` (:data:`RECORDABLE`), ``"score"`` (the encoder angle only:
        enough for :meth:`BatchResult.rms` and :meth:`BatchResult.phase_lag_s`),
        or a list of names.
    progress
        A bar over the time steps (see :func:`run_batch`; one process only).
    workers
        Processes to share the runs among (runs are independent, so the result
        does not depend on this). ``1`` runs in this process.
    """
    runs = tuple(runs)
    if not runs:
        raise ParameterError("no runs")
    workers = check_workers(workers)
    if workers > 1 and len(runs) >= 2 * workers:
        t_start = time.perf_counter()
        bounds = np.linspace(0, len(runs), workers + 1).round().astype(int)
        groups = [(runs[a:b], record) for a, b in zip(bounds[:-1], bounds[1:])]
        with process_pool(workers) as pool:   # its workers end with this process (SIGTERM, Ctrl-C)
            parts = list(pool.map(_batch_worker, groups))
        return _concat(parts, time.perf_counter() - t_start)
    default = RigParams()
    params = [r.rig_params if r.rig_params is not None else default for r in runs]
    if record == "all":
        record = RECORDABLE
    elif record == "score":
        record = ("angle_deg",)
    t_start = time.perf_counter()
    rig = BatchedRig(params, [r.seed for r in runs], [r.ambient_C for r in runs])
    dt = rig.sample_period_s
    timing = [r.timing(dt) for r in runs]
    n_samples = np.array([n for n, _ in timing])
    n_max = int(n_samples.max())
    thd = np.empty((n_max, len(runs)))
    for j, (r, (n, _)) in enumerate(zip(runs, timing)):
        traj = r.trajectory(n, dt)
        thd[:n, j] = traj
        thd[n:, j] = traj[-1]
    ctrl = BatchedController([r.controller for r in runs], rig.bridges)
    signals = run_batch(rig, ctrl, thd, record=record, progress=progress)
    signals["theta_d_deg"] = np.ascontiguousarray(thd.T)
    for j, n in enumerate(n_samples):
        for a in signals.values():
            a[j, n:] = np.nan
    return BatchResult(runs=runs, labels=tuple(r.controller.label for r in runs), time_s=np.arange(n_max) * dt,
                       n_samples=n_samples, windows=np.array([w for _, w in timing]), signals=signals,
                       v_max_V=np.array([r.controller.config.v_max_V for r in runs]),
                       wall_s=time.perf_counter() - t_start)

"""Book-side computations for the chapter "Why the paper's proposed row differs" (06b).

Hypotheses for the paper's proposed row of Table III (1.286 / 1.262 deg at
0.03 / 0.06 Hz), each tested on the virtual rig *without changing the rig or
its calibration*: only the controller's models, its implementation details or
the scoring window change.

A hypothesis is a *test*, not a fit, only when it must match more numbers
than it has free parameters. Table III has four: the proposed row it should
explain, and the feedback row, which the rig was calibrated to and which any
explanation must leave near the paper's. :func:`fit_hypothesis` fits a
hypothesis's parameter(s) to the proposed row on a noise seed that is not
scored (:data:`FIT_SEED`), scores both rows on the printed seed
(:data:`SCORE_SEED`) and applies :func:`survives`, whose tolerance
(:data:`TOLERANCE_DEG`) was fixed before any hypothesis was run.

* :class:`FeedForwardVariant`: the proposed controller with an error only in
  its feed-forward path (eq. 8's coefficients, ``tau`` of the feed-forward's
  reference, the feed-forward's timing, eq. 7 in the feed-forward wrong
  mainly at the top of the stroke); the feedback path, and therefore the
  feedback-only controller, is the paper's.
* :func:`mismatch_rows`, :func:`fit_all_four`: both controllers with eq. (1)
  scaled (:func:`scaled_angle`); the inverse of eq. (4) is shared, so the
  feedback row moves too.
* :func:`camera_gain_study`: identification records regenerated with another
  camera gain (an emissivity error), identified, and both controllers run.

The chapter's three long studies are stored (:mod:`tpfbook.stored`): the fits of the feed-forward
hypotheses (:func:`stored_hypotheses`), eq. (1)'s map with the fit to all four numbers
(:func:`stored_angle_map`) and the camera-gain study (:func:`stored_camera_gains`), each remade by
``python -m tpfbook stored NAME --force`` and recomputed in part by ``tests/test_stored_fidelity.py``.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy import optimize

from tpf import (AngleInverse, AngleModel, ControllerSpec, EstimatedTemperatureController, IdentificationResult,
                 ParameterError, RigParams, RunResult, ThermalModel, VirtualRig, build_controller,
                 generate_identification_data, identify, tracking_run)
from tpf.control import CTRL_PARAMS, SinusoidReference
from tpf.paper import TABLE_III_RMS_DEG, TRAJECTORY_START_S

from . import stored

FREQS = (0.03, 0.06)
CONTROLLERS = ("feedback", "proposed")
#: Table III of the paper, ``{controller: {f: rms [deg]}}``.
PAPER = {k: {f: TABLE_III_RMS_DEG[f"{f:g}"][k] for f in FREQS} for k in CONTROLLERS}
PAPER_PROPOSED = PAPER["proposed"]
#: The criterion, fixed before any hypothesis was run: a hypothesis survives if
#: all four numbers of Table III (both controllers, both frequencies) lie within
#: this many degrees of the paper's. It is a little wider than the calibrated
#: rig's own miss on the feedback row (about 0.11 deg at 0.03 Hz).
TOLERANCE_DEG = 0.15
#: Seed the parameters are fitted on (not scored), and the seed that is scored
#: (the one ``python -m tpf reproduce`` prints).
FIT_SEED, SCORE_SEED = 2, 1
_A1 = CTRL_PARAMS.index("a1")   # a1, a2, a3 of eq. (4) in a controller's params


# --------------------------------------------------------------------------- windows
def window_rms(result: RunResult) -> dict[str, float]:
    """The same run scored over different windows [deg].

    ``"whole run"`` (from t = 0, with the 5 s rest), ``"from start of trajectory"``,
    ``"first period"``, ``"last period"``, ``"last two periods"`` (this book's),
    ``"all but first period"``.
    """
    f = result.frequency_Hz
    period = 1.0 / f
    t_end = float(result.time_s[-1])
    t0 = TRAJECTORY_START_S
    n = int(round((t_end + result.time_s[1] - t0) * f))
    windows = {"whole run": (0.0, t_end), "from start of trajectory": (t0, t_end),
               "first period": (t0, t0 + period), "last period": (t_end - period, t_end),
               "last two periods": result.rms_window_s, "all but first period": (t0 + period, t_end)}
    if n < 3:
        windows.pop("all but first period")
    return {k: result.rms(w) for k, w in windows.items()}


# --------------------------------------------------------------------------- implementation variants
class DelayedCommand:
    """A controller whose command reaches the amplifier one sample late (a DA latency)."""

    def __init__(self, inner: EstimatedTemperatureController, v_rest: float) -> None:
        self.inner = inner
        self.name = inner.name + "+delay"
        self._v_rest = v_rest

    def reset(self, first) -> None:
        self.inner.reset(first)
        self._pending = self._applied = (self._v_rest, 0.0)

    def command(self, reading, theta_d_deg: float):
        # the controller knows which drive excited this reading (the one it sent a sample earlier)
        self.inner.v_last = self._applied[0]
        out, self._pending = self._pending, self.inner.command(reading, theta_d_deg)
        self._applied = out
        return out

    def trace(self):
        return self.inner.trace()


class TustinInverse:
    """Eq. (3) discretised by the bilinear (Tustin) rule instead of eq. (4)'s backward difference."""

    def __init__(self, model: AngleModel, tau_s: float, dt_s: float) -> None:
        k = 2.0 / dt_s
        # (b s + k_s) / (c (1 + tau s)), s = k (1 - z^-1) / (1 + z^-1)
        n0, n1 = model.b * k + model.k_s, -model.b * k + model.k_s
        d0, d1 = model.c * (1 + tau_s * k), model.c * (1 - tau_s * k)
        self.c0, self.c1, self.a1 = n0 / d0, n1 / d0, -d1 / d0
        self.reset()

    def reset(self, theta0_rad: float = 0.0, dT0_K: float = 0.0) -> None:
        self._theta, self._dT = theta0_rad, dT0_K

    def step(self, theta_rad: float) -> float:
        dT = self.a1 * self._dT + self.c0 * theta_rad + self.c1 * self._theta
        self._theta, self._dT = theta_rad, dT
        return dT


def scaled_angle(angle: AngleModel, gain: float = 1.0, lag: float = 1.0) -> AngleModel:
    """Eq. (1) with ``c/k_s`` times ``gain`` and ``b/k_s`` times ``lag`` (``k_s`` kept)."""
    return AngleModel(c=angle.c * gain, b=angle.b * lag, k_s=angle.k_s)


def scaled_cooling(thermal: ThermalModel, factor: float) -> ThermalModel:
    """Eq. (7) whose time constant ``-dt/ln b1`` is ``factor`` times the identified one.

    The static gains ``b_i/(1 - b1)`` are kept, so only the speed of heating and
    cooling changes: what a thermal model wrong mainly at the flexion point
    (heating to cooling) does.
    """
    b1 = thermal.b1
    b1n = math.exp(math.log(b1) / factor)
    s = (1 - b1n) / (1 - b1)
    return ThermalModel(b1n, thermal.b2 * s, thermal.b3 * s, thermal.b4 * s, thermal.b5 * s, dt_s=thermal.dt_s)


@dataclass(frozen=True)
class Variant:
    """One hypothesis, its label and its RMS at each frequency [deg]."""

    name: str
    rms: dict[float, float]

    @property
    def distance(self) -> float:
        """RMS distance from the paper's row [deg]."""
        return math.sqrt(np.mean([(self.rms[f] - PAPER_PROPOSED[f]) ** 2 for f in FREQS]))


def run_variant(thermal: ThermalModel, angle: AngleModel, frequency: float, seed: int = 1, *,
                ff_previous: str = "desired", delay: bool = False, tustin: bool = False,
                ff_thermal: ThermalModel | None = None, window=None) -> RunResult:
    """The proposed controller on the default virtual rig, with one or more implementation variants."""
    rig = VirtualRig(seed=seed, camera=False)
    ctrl = build_controller("proposed", thermal, angle, rig, ff_previous=ff_previous)
    if ff_thermal is not None:  # a different eq. (7) in the feed-forward only
        ctrl.ff_coefficients = (ff_thermal.b1, ff_thermal.b2, ff_thermal.b3, ff_thermal.b4, ff_thermal.b5)
    if tustin:  # the same recursion as eq. (4), other coefficients: set them in the public params vector
        t = TustinInverse(angle, ctrl.config.tau_s, ctrl.config.dt_s)
        ctrl.params[_A1:_A1 + 3] = (t.a1, t.c0, -t.c1)
    c = DelayedCommand(ctrl, ctrl.config.v_min_V) if delay else ctrl
    return tracking_run(c, frequency, rig=rig, seed=seed)


def both(fn, **kw) -> dict[float, float]:
    """``{f: rms}`` of ``fn(f, **kw)`` at both frequencies."""
    return {f: fn(f, **kw).rms() for f in FREQS}


def angle_grid(thermal: ThermalModel, angle: AngleModel, gains: Sequence[float], lags: Sequence[float],
               seed: int = 1, controller: str = "proposed") -> dict[float, np.ndarray]:
    """RMS [deg] of ``controller`` whose eq. (1) is scaled (rig unchanged), ``{f: (n_gain, n_lag)}``."""
    out = {f: np.empty((len(gains), len(lags))) for f in FREQS}
    for i, g in enumerate(gains):
        for j, l in enumerate(lags):
            model = scaled_angle(angle, g, l)
            for f in FREQS:
                out[f][i, j] = tracking_run(controller, f, thermal, model, seed=seed).rms()
    return out


def fold(result: RunResult, values: np.ndarray, bins: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """Mean of ``values`` over the scored periods of ``result``, by phase (0.5: the peak, the flexion point)."""
    m = result.scored_mask()
    phase = ((result.time_s[m] - TRAJECTORY_START_S) * result.frequency_Hz) % 1.0
    idx = np.minimum((phase * bins).astype(int), bins - 1)
    count = np.bincount(idx, minlength=bins).astype(float)
    return (np.arange(bins) + 0.5) / bins, np.bincount(idx, weights=np.asarray(values)[m], minlength=bins) / count


# --------------------------------------------------------------------------- the criterion
def survives(rows: dict[str, dict[float, float]], tolerance_deg: float = TOLERANCE_DEG) -> bool:
    """``True`` if every ``rows[controller][f]`` is within ``tolerance_deg`` of the paper's."""
    return all(abs(rows[k][f] - PAPER[k][f]) <= tolerance_deg for k in CONTROLLERS for f in FREQS)


def largest_miss(rows: dict[str, dict[float, float]], controller: str) -> float:
    """Largest ``|ours - paper|`` [deg] of one row over the two frequencies."""
    return max(abs(rows[controller][f] - PAPER[controller][f]) for f in FREQS)


# --------------------------------------------------------------------------- feed-forward errors
class FeedForwardVariant(EstimatedTemperatureController):
    """The proposed controller with an error only in its feed-forward path.

    The feedback path (eq. 4 with the paper's ``tau``, eqs. 7, 9, 10, 14) is
    untouched, so with ``feedforward=False`` this is the paper's
    feedback-only controller whatever the options.

    Parameters
    ----------
    thermal, angle, bridge, config
        As :class:`~tpf.control.EstimatedTemperatureController`.
    frequency_Hz
        The trajectory (needed only for ``ff_shift_s``, which reads it ahead).
    ff_gain
        Eq. (8)'s input coefficients ``b3, b5`` divided by this: the
        feed-forward drive ``u_FF`` times ``ff_gain``.
    ff_time_constant
        Eq. (7) in the feed-forward with its time constant times this, static
        gains kept (:func:`scaled_cooling`).
    ff_nonlinear
        Eq. (7)'s temperature-dependent coefficients ``b4, b5`` in the
        feed-forward times this: a model wrong mainly where ``dR`` is largest,
        at the top of the stroke, where heating turns into cooling.
    ff_tau_s
        ``tau`` of eq. (3) for the feed-forward's desired rise only (``None``:
        the controller's).
    ff_shift_s
        The feed-forward computed for the desired angle this much later (> 0:
        a lead, read ahead on the known trajectory; < 0: a lag).
    """

    def __init__(self, thermal: ThermalModel, angle: AngleModel, bridge, config=None, *,
                 frequency_Hz: float | None = None, ff_gain: float = 1.0, ff_time_constant: float = 1.0,
                 ff_nonlinear: float = 1.0, ff_tau_s: float | None = None, ff_shift_s: float = 0.0,
                 **kwargs) -> None:
        super().__init__(thermal, angle, bridge, config=config, **kwargs)
        if ff_gain <= 0 or ff_time_constant <= 0:
            raise ParameterError("ff_gain and ff_time_constant must be > 0")
        if ff_shift_s != 0.0 and frequency_Hz is None:
            raise ParameterError("ff_shift_s needs the trajectory's frequency_Hz")
        th = scaled_cooling(thermal, ff_time_constant) if ff_time_constant != 1.0 else thermal
        self.ff_coefficients = (th.b1, th.b2, th.b3 / ff_gain, th.b4 * ff_nonlinear, th.b5 * ff_nonlinear / ff_gain)
        c = self.config
        separate = ff_shift_s != 0.0 or (ff_tau_s is not None and ff_tau_s != c.tau_s)
        tau = c.tau_s if ff_tau_s is None else float(ff_tau_s)
        self._ff_inverse = AngleInverse(angle, tau, c.dt_s) if separate else None
        self._reference = SinusoidReference(frequency_Hz) if frequency_Hz is not None else None
        self._shift = float(ff_shift_s)
        self.name = "proposed (ff variant)" if self.feedforward else "feedback"

    def reset(self, first) -> None:
        super().reset(first)
        self._k = 0
        self._dT_ff = self._dT_ff_prev = 0.0
        if self._ff_inverse is not None:
            self._ff_inverse.reset()

    def command(self, reading, theta_d_deg: float):
        if self._ff_inverse is not None:
            theta = theta_d_deg
            if self._shift != 0.0:
                t = self._k * self.config.dt_s
                if abs(float(self._reference.angle_deg(t)) - theta_d_deg) > 1e-9:
                    raise ParameterError("FeedForwardVariant: the run's trajectory is not the one it was given")
                theta = float(self._reference.angle_deg(t + self._shift))
            self._dT_ff_prev = self._dT_ff
            self._dT_ff = self._ff_inverse.step(math.radians(theta))
        self._k += 1
        return super().command(reading, theta_d_deg)

    def _feedforward(self, dT_d: float, dT_est: float, dR: float, R: float) -> float:
        """Eqs. (8) and (11) with this variant's coefficients and, if it has one, its own desired rise."""
        if self._ff_inverse is None:
            return super()._feedforward(dT_d, dT_est, dR, R)
        b1, b2, b3, b4, b5 = self.ff_coefficients
        prev = self._dT_ff_prev if self.ff_previous == "desired" else dT_est
        den = b3 + b5 * dR
        num = self._dT_ff - b1 * prev - dR * (b2 + b4 * dR)
        lim = self.u_ff_limit
        if den <= 1e-9:
            return lim if num > 0 else -lim
        scale = (R + self.bridge.R2_ohm) / self.bridge.R2_ohm
        u = scale * scale * num / den
        return lim if u > lim else (-lim if u < -lim else u)


def ff_variant_run(thermal: ThermalModel, angle: AngleModel, kind: str, frequency_Hz: float, seed: int = 1,
                   **options: float) -> RunResult:
    """One run of :class:`FeedForwardVariant` (``kind``: ``"feedback"`` or ``"proposed"``) on a fresh rig."""
    rig = VirtualRig(seed=seed, camera=False)
    spec = ControllerSpec.of(kind, thermal, angle)
    plain = spec.build(rig.bridge)   # the estimator exactly as the library builds it
    ctrl = FeedForwardVariant(thermal, angle, rig.bridge, spec.config, feedforward=(kind == "proposed"),
                              estimator=plain.estimator, frequency_Hz=frequency_Hz, **options)
    return tracking_run(ctrl, frequency_Hz, rig=rig, seed=seed)


# --------------------------------------------------------------------------- hypotheses
@dataclass(frozen=True)
class Hypothesis:
    """A candidate explanation with its free parameters.

    Attributes
    ----------
    name
        Label.
    parameters
        Names of the free parameters.
    bounds
        ``(low, high)`` per parameter.
    run
        ``run(thermal, angle, kind, f, seed, values) -> RunResult``.
    path
        ``"feed-forward"`` (the feedback row cannot move) or ``"both"``.
    start
        Starting values of a two-parameter fit.
    title
        The panel title of :func:`plot_hypotheses` (default: ``name``).
    """

    name: str
    parameters: tuple[str, ...]
    bounds: tuple[tuple[float, float], ...]
    run: Callable[..., RunResult]
    path: str = "feed-forward"
    start: tuple[float, ...] = ()
    title: str = ""


def _ff(option: str):
    def run(thermal, angle, kind, f, seed, values):
        return ff_variant_run(thermal, angle, kind, f, seed, **{option: float(values[0])})
    return run


def _gain_and_lead(thermal, angle, kind, f, seed, values):
    return ff_variant_run(thermal, angle, kind, f, seed, ff_gain=float(values[0]), ff_shift_s=float(values[1]))


def _angle_run(thermal, angle, kind, f, seed, values):
    return tracking_run(kind, f, thermal, scaled_angle(angle, *values), seed=seed)


#: The hypotheses of the chapter: one free parameter each in the feed-forward
#: path, two of them together, and eq. (1)'s gain and time constant (both
#: paths, two parameters).
HYPOTHESES: tuple[Hypothesis, ...] = (
    Hypothesis("eq. (8)'s b3, b5 / g: u_FF x g", ("g",), ((0.25, 6.25),), _ff("ff_gain"),
               title="feed-forward drive\ntimes $g$"),
    Hypothesis("eq. (7) time constant in the feed-forward x s", ("s",), ((0.25, 3.25),),
               _ff("ff_time_constant"), title="eq. (7)'s time constant\nin the feed-forward times $s$"),
    Hypothesis("eq. (7) b4, b5 in the feed-forward x n", ("n",), ((0.0, 6.0),), _ff("ff_nonlinear"),
               title="eq. (7)'s $b_4, b_5$\nin the feed-forward times $n$"),
    Hypothesis("tau of the feed-forward's reference [s]", ("tau",), ((0.1, 2.5),), _ff("ff_tau_s"),
               title="$\\tau$ of the feed-forward's\nreference [s]"),
    Hypothesis("feed-forward timing: lead [s]", ("lead",), ((-1.5, 3.3),), _ff("ff_shift_s"),
               title="feed-forward\nlead [s]"),
    Hypothesis("u_FF x g and a lead [s], together", ("g", "lead"), ((0.25, 4.25), (-1.0, 3.0)),
               _gain_and_lead),
    Hypothesis("eq. (1): c/k_s x g, b/k_s x l", ("g", "l"), ((0.7, 1.0), (1.0, 5.0)), _angle_run,
               path="both", start=(0.9, 2.5)),
)


@dataclass(frozen=True)
class HypothesisResult:
    """A fitted hypothesis scored on both rows.

    Attributes
    ----------
    hypothesis
        What was fitted.
    values
        The fitted parameters (on :data:`FIT_SEED`).
    rows
        ``{controller: {f: rms [deg]}}`` on :data:`SCORE_SEED`.
    lag_s
        ``{controller: {f: phase lag [s]}}``, likewise.
    grid, grid_rms
        For one parameter: the scanned values and the proposed controller's
        RMS at each frequency, ``{f: array}`` (empty for two parameters).
    """

    hypothesis: Hypothesis
    values: tuple[float, ...]
    rows: dict[str, dict[float, float]]
    lag_s: dict[str, dict[float, float]]
    grid: np.ndarray = field(default_factory=lambda: np.empty(0))
    grid_rms: dict[float, np.ndarray] = field(default_factory=dict)

    @property
    def degrees_of_freedom(self) -> int:
        """Numbers that test it minus its free parameters.

        A feed-forward hypothesis cannot move the feedback row, so only the
        proposed row's two numbers test it.
        """
        n = 4 if self.hypothesis.path == "both" else 2
        return n - len(self.values)

    @property
    def survives(self) -> bool:
        """:func:`survives` on :attr:`rows`."""
        return survives(self.rows)


def _proposed_miss(h: Hypothesis, thermal, angle, values, seed: int) -> np.ndarray:
    return np.array([h.run(thermal, angle, "proposed", f, seed, values).rms() - PAPER_PROPOSED[f]
                     for f in FREQS])


def _grid(h: Hypothesis, points: int) -> list[tuple[float, ...]]:
    axes = [np.linspace(lo, hi, points) for lo, hi in h.bounds]
    return [tuple(float(x) for x in p) for p in np.array(np.meshgrid(*axes, indexing="ij")).reshape(len(axes), -1).T]


def fit_hypothesis(h: Hypothesis, thermal: ThermalModel, angle: AngleModel, points: int | None = None,
                   fit_seed: int = FIT_SEED, score_seed: int = SCORE_SEED) -> HypothesisResult:
    """Fit ``h``'s parameters to the paper's proposed row on ``fit_seed``; score both rows on ``score_seed``.

    A feed-forward hypothesis: the best point (least squares over the two
    frequencies) of a grid over its bounds, ``points`` per parameter (default
    49 for one parameter, 9 for two), so that the fitted value is a grid
    point and prints alike on every machine. Eq. (1)'s mismatch:
    :func:`scipy.optimize.least_squares` from ``h.start``, which meets both
    numbers.
    """
    grid, grid_rms = np.empty(0), {}
    if h.path == "feed-forward":
        pts = _grid(h, points or (49 if len(h.parameters) == 1 else 9))
        misses = np.array([_proposed_miss(h, thermal, angle, v, fit_seed) for v in pts])
        values = pts[int(np.argmin((misses ** 2).sum(axis=1)))]
        if len(h.parameters) == 1:
            grid = np.array([v[0] for v in pts])
            grid_rms = {f: misses[:, j] + PAPER_PROPOSED[f] for j, f in enumerate(FREQS)}
    else:
        lo, hi = zip(*h.bounds)
        res = optimize.least_squares(lambda x: _proposed_miss(h, thermal, angle, tuple(x), fit_seed), h.start,
                                     bounds=(lo, hi), diff_step=1e-2, xtol=1e-4)
        values = tuple(float(x) for x in res.x)
    runs = {k: {f: h.run(thermal, angle, k, f, score_seed, values) for f in FREQS} for k in CONTROLLERS}
    return HypothesisResult(h, values, {k: {f: r.rms() for f, r in v.items()} for k, v in runs.items()},
                            {k: {f: r.phase_lag_s() for f, r in v.items()} for k, v in runs.items()},
                            grid, grid_rms)


def fit_all_four(thermal: ThermalModel, angle: AngleModel, start: Sequence[float] = (0.9, 2.5),
                 fit_seed: int = FIT_SEED, score_seed: int = SCORE_SEED
                 ) -> tuple[tuple[float, float], dict[str, dict[float, float]]]:
    """Eq. (1)'s ``(g, l)`` fitted to all four numbers of Table III (two degrees of freedom).

    Returns the fitted ``(g, l)`` and the rows at that point on ``score_seed``.
    """
    def miss(x):
        model = scaled_angle(angle, *x)
        return [tracking_run(k, f, thermal, model, seed=fit_seed).rms() - PAPER[k][f]
                for k in CONTROLLERS for f in FREQS]

    res = optimize.least_squares(miss, start, bounds=([0.5, 0.2], [1.5, 5.0]), diff_step=1e-2, xtol=1e-4)
    g, l = (float(x) for x in res.x)
    return (g, l), mismatch_rows(thermal, angle, g, l, seed=score_seed)["rms"]


def mismatch_rows(thermal: ThermalModel, angle: AngleModel, gain: float, lag: float, seed: int = SCORE_SEED
                  ) -> dict[str, dict[str, dict[float, float]]]:
    """Both controllers with eq. (1) scaled by ``(gain, lag)``: ``{"rms"|"lag_s": {controller: {f: value}}}``."""
    model = scaled_angle(angle, gain, lag)
    runs = {k: {f: tracking_run(k, f, thermal, model, seed=seed) for f in FREQS} for k in CONTROLLERS}
    return {"rms": {k: {f: r.rms() for f, r in v.items()} for k, v in runs.items()},
            "lag_s": {k: {f: r.phase_lag_s() for f, r in v.items()} for k, v in runs.items()}}


# --------------------------------------------------------------------------- the camera's gain
@dataclass(frozen=True)
class CameraGainRow:
    """Identification records made with camera gain ``camera_gain``, identified, both controllers run.

    ``gain_ratio``: the identified ``c/k_s`` relative to the first row's;
    ``static_ratio``: eq. (7)'s static input gain ``b3/(1 - b1)`` relative
    likewise; ``time_constant_s``: the identified ``b/k_s``; ``rows``:
    ``{controller: {f: rms [deg]}}``.
    """

    camera_gain: float
    gain_ratio: float
    static_ratio: float
    time_constant_s: float
    rows: dict[str, dict[float, float]]


def camera_gain_study(gains: Sequence[float], data_seed: int = 0, seed: int = SCORE_SEED,
                      params: RigParams | None = None) -> list[CameraGainRow]:
    """Regenerate the Table I records with each camera gain, identify, and run both controllers.

    The camera's gain (an emissivity error, say) scales the temperature
    eq. (7) is fitted to and, inversely, eq. (1)'s ``c/k_s``. The first gain
    is the reference of the ratios. The tracking rig is the same for all
    (the camera is not in the loop); ``data_seed`` is that of the shipped
    records (``generate-data --seed 0``).
    """
    params = params if params is not None else RigParams()
    out, ref = [], None
    for g in gains:
        p = replace(params, instruments=replace(params.instruments, camera_gain=float(g)))
        with tempfile.TemporaryDirectory() as tmp:
            generate_identification_data(tmp, seed=data_seed, params=p, force=True)
            ident = identify(tmp)
        th, an = ident.thermal, ident.angle
        static = th.b3 / (1.0 - th.b1)
        if ref is None:
            ref = (an.gain_rad_per_K, static)
        rows = {k: {f: tracking_run(k, f, th, an, seed=seed).rms() for f in FREQS} for k in CONTROLLERS}
        out.append(CameraGainRow(float(g), an.gain_rad_per_K / ref[0], static / ref[1], an.time_constant_s, rows))
    return out


# --------------------------------------------------------------------------- stored studies
#: The stored studies' names (``book/data/stored/NAME.json``).
HYPOTHESES_STUDY, ANGLE_MAP_STUDY, CAMERA_STUDY = "fidelity-hypotheses", "fidelity-angle-map", "fidelity-camera-gain"
#: Eq. (1)'s factors of the chapter's map: gain ``g`` of ``c/k_s`` and ``l`` of ``b/k_s``.
MAP_GAINS = (0.8, 0.85, 0.9, 0.95, 1.0, 1.05, 1.1)
MAP_LAGS = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5)
#: The camera gains of the chapter's study: the shipped records' first, then one lower, one higher.
CAMERA_GAINS = (0.98, 0.86, 1.12)


def feed_forward_hypotheses() -> tuple[Hypothesis, ...]:
    """The hypotheses whose error is confined to the feed-forward path (grid fits; what is stored)."""
    return tuple(h for h in HYPOTHESES if h.path == "feed-forward")


def _str_keys(obj: Any) -> Any:
    """Nested dicts with their float keys (frequencies) as strings, for JSON."""
    if isinstance(obj, dict):
        return {repr(k) if isinstance(k, float) else k: _str_keys(v) for k, v in obj.items()}
    return obj


def _float_keys(obj: Any) -> Any:
    """The inverse of :func:`_str_keys`: keys that read as numbers become floats again."""
    if not isinstance(obj, dict):
        return obj
    out = {}
    for k, v in obj.items():
        try:
            key = float(k)
        except ValueError:
            key = k
        out[key] = _float_keys(v)
    return out


def _rig_inputs(params: RigParams | None = None) -> dict:
    """The virtual rig's parameters, as inputs of a stored study (every run here is on the default rig)."""
    return asdict(params if params is not None else RigParams())


def _hypotheses_inputs(ident: IdentificationResult, fit_seed: int, score_seed: int) -> dict:
    hyps = [{"name": h.name, "bounds": [list(b) for b in h.bounds],
             "points": 49 if len(h.parameters) == 1 else 9} for h in feed_forward_hypotheses()]
    return {**stored.identification_inputs(ident), "rig": _rig_inputs(), "fit_seed": fit_seed,
            "score_seed": score_seed, "hypotheses": hyps}


def save_hypotheses(ident: IdentificationResult, force: bool = False) -> Path:
    """:func:`fit_hypothesis` for each of :func:`feed_forward_hypotheses` on ``ident``'s models, stored."""
    results = [fit_hypothesis(h, ident.thermal, ident.angle) for h in feed_forward_hypotheses()]
    data = [_str_keys({"name": r.hypothesis.name, "values": list(r.values), "rows": r.rows, "lag_s": r.lag_s,
                       "grid": r.grid, "grid_rms": r.grid_rms}) for r in results]
    return stored.save(HYPOTHESES_STUDY, data, _hypotheses_inputs(ident, FIT_SEED, SCORE_SEED), force=force)


def stored_hypotheses(ident: IdentificationResult) -> list[HypothesisResult]:
    """The stored fits of :func:`feed_forward_hypotheses`, as :func:`fit_hypothesis` returns them.

    StaleResultError if they were made from another identification, rig or hypothesis list.
    """
    by_name = {h.name: h for h in HYPOTHESES}
    out = []
    for d in stored.load(HYPOTHESES_STUDY, _hypotheses_inputs(ident, FIT_SEED, SCORE_SEED)):
        d = _float_keys(d)
        out.append(HypothesisResult(by_name[d["name"]], tuple(d["values"]), d["rows"], d["lag_s"],
                                    d["grid"], d["grid_rms"]))
    return out


@dataclass(frozen=True)
class AngleMap:
    """Eq. (1)'s mismatch over a grid of ``(g, l)`` and fitted to all four numbers of Table III.

    ``grids``: :func:`angle_grids`, ``{controller: {f: (n_gain, n_lag) RMS [deg]}}``; ``all_four``
    and ``all_four_rows``: :func:`fit_all_four`'s ``(g, l)`` and rows.
    """

    gains: tuple[float, ...]
    lags: tuple[float, ...]
    grids: dict[str, dict[float, np.ndarray]]
    all_four: tuple[float, float]
    all_four_rows: dict[str, dict[float, float]]

    def plot(self, point=None):
        """:func:`plot_mismatch_grid` of the map, ``point`` ``(g, l)`` starred."""
        return plot_mismatch_grid(self.grids, list(self.gains), list(self.lags), point=point)


def compute_angle_map(thermal: ThermalModel, angle: AngleModel, gains: Sequence[float] = MAP_GAINS,
                      lags: Sequence[float] = MAP_LAGS) -> AngleMap:
    """:func:`angle_grids` over ``gains`` x ``lags`` and :func:`fit_all_four` (what is stored)."""
    grids = angle_grids(thermal, angle, gains, lags)
    all_four, rows = fit_all_four(thermal, angle)
    return AngleMap(tuple(map(float, gains)), tuple(map(float, lags)), grids, all_four, rows)


def _map_inputs(ident: IdentificationResult) -> dict:
    return {**stored.identification_inputs(ident), "rig": _rig_inputs(), "gains": list(MAP_GAINS),
            "lags": list(MAP_LAGS), "fit_seed": FIT_SEED, "score_seed": SCORE_SEED}


def save_angle_map(ident: IdentificationResult, force: bool = False) -> Path:
    """:func:`compute_angle_map` on ``ident``'s models over the chapter's grid, stored."""
    m = compute_angle_map(ident.thermal, ident.angle)
    data = _str_keys({"gains": list(m.gains), "lags": list(m.lags), "grids": m.grids,
                      "all_four": list(m.all_four), "all_four_rows": m.all_four_rows})
    return stored.save(ANGLE_MAP_STUDY, data, _map_inputs(ident), force=force)


def stored_angle_map(ident: IdentificationResult) -> AngleMap:
    """The stored :func:`compute_angle_map` over :data:`MAP_GAINS` x :data:`MAP_LAGS` (StaleResultError if
    made from another identification or rig)."""
    d = _float_keys(stored.load(ANGLE_MAP_STUDY, _map_inputs(ident)))
    return AngleMap(tuple(d["gains"]), tuple(d["lags"]), d["grids"], tuple(d["all_four"]), d["all_four_rows"])


def _camera_inputs() -> dict:
    return {"rig": _rig_inputs(), "gains": list(CAMERA_GAINS), "data_seed": 0, "score_seed": SCORE_SEED}


def save_camera_gains(ident: IdentificationResult | None = None, force: bool = False) -> Path:
    """:func:`camera_gain_study` over :data:`CAMERA_GAINS`, stored (``ident`` unused: the study identifies
    its own records)."""
    rows = [_str_keys(asdict(r)) for r in camera_gain_study(CAMERA_GAINS)]
    return stored.save(CAMERA_STUDY, rows, _camera_inputs(), force=force)


def stored_camera_gains() -> list[CameraGainRow]:
    """The stored :func:`camera_gain_study` over :data:`CAMERA_GAINS` (StaleResultError if made from
    another rig)."""
    return [CameraGainRow(**_float_keys(d)) for d in stored.load(CAMERA_STUDY, _camera_inputs())]


# --------------------------------------------------------------------------- tables
def _row_cells(rows: dict[str, dict[float, float]], fmt: str = "10.2f") -> str:
    return "".join(f"{rows[k][f]:{fmt}}" for k in CONTROLLERS for f in FREQS)


def _lag_cells(rows: dict[str, dict[float, float]]) -> str:
    return _row_cells(rows, "10.1f")


def rows_header(first: str, width: int) -> str:
    """Column header for four numbers: feedback and proposed at 0.03 and 0.06 Hz."""
    return f"{first:{width}s}" + "".join(f"{k[:4]} {f:.2f}".rjust(10) for k in CONTROLLERS for f in FREQS)


def rows_line(label: str, rows: dict[str, dict[float, float]], width: int, extra: str = "") -> str:
    """One line: ``label`` and the four RMS values [deg], two decimals (what holds across machines)."""
    return f"{label:{width}s}" + _row_cells(rows) + extra


def verdict_table(results: Sequence[HypothesisResult]) -> str:
    """The verdict on each hypothesis: degrees of freedom, each row's largest miss, survives.

    The misses print to one decimal: a fitted grid point of a hypothesis whose
    objective is flat can move by a grid step on another machine (a few 1e-4 deg
    in a run decide between two nearly equal points), and its row by about a
    hundredth of a degree; the verdict and the tenths do not move.
    """
    w = 56
    lines = [f"{'hypothesis':{w}s} dof  largest miss [deg]  survives",
             f"{'':{w}s}      proposed  feedback"]
    for r in results:
        lines.append(f"{r.hypothesis.name:{w}s}{r.degrees_of_freedom:4d}  {largest_miss(r.rows, 'proposed'):8.1f}"
                     f"{largest_miss(r.rows, 'feedback'):10.1f}  {'yes' if r.survives else 'no':>8s}")
    return "\n".join(lines)


def hypotheses_table(results: Sequence[HypothesisResult]) -> str:
    """One line per hypothesis: fitted values, degrees of freedom, both rows, verdict."""
    w = 58
    lines = [rows_header("hypothesis, fitted value", w) + "   dof  survives", rows_line("paper", PAPER, w)]
    for r in results:
        vals = ", ".join(f"{p} = {v:.2f}" for p, v in zip(r.hypothesis.parameters, r.values))
        lines.append(rows_line(f"{r.hypothesis.name}; {vals}", r.rows, w,
                               f"{r.degrees_of_freedom:6d}  {'yes' if r.survives else 'no'}"))
    return "\n".join(lines)


def window_table(rows: dict[float, dict[str, float]]) -> str:
    """:func:`window_rms` of the runs at both frequencies, one line per window [deg]."""
    lines = [f"{'window':28s}" + "".join(f"{f:g} Hz".rjust(10) for f in FREQS)]
    for k in rows[FREQS[0]]:
        lines.append(f"{k:28s}" + "".join(f"{rows[f].get(k, math.nan):10.2f}" for f in FREQS))
    return "\n".join(lines)


def mismatch_table(identified: dict, fitted: dict, label: str) -> str:
    """Both rows and the phase lags with the identified eq. (1) and with a mismatch (:func:`mismatch_rows`).

    RMS to two decimals [deg], phase lags to one [s] (what holds on every machine).
    """
    w = 30
    lines = [rows_header("RMS [deg]", w), rows_line("paper", PAPER, w)]
    pairs = (("eq. (1) identified", identified), (label, fitted))
    lines += [rows_line(name, res["rms"], w) for name, res in pairs]
    lines += ["", rows_header("phase lag [s]", w)]
    lines += [f"{name:{w}s}" + _lag_cells(res["lag_s"]) for name, res in pairs]
    return "\n".join(lines)


def camera_table(rows: Sequence[CameraGainRow]) -> str:
    """:func:`camera_gain_study` as text: the identified ``c/k_s`` and eq. (7)'s static gain (change
    from the first row, in %, one decimal), and both rows (two decimals)."""
    w = 36
    lines = [rows_header("camera gain  c/k_s   b3/(1-b1)", w), rows_line("paper", PAPER, w)]
    for r in rows:
        lab = f"{r.camera_gain:11.2f}  {100 * (r.gain_ratio - 1):+5.1f} %  {100 * (r.static_ratio - 1):+5.1f} %"
        lines.append(rows_line(lab, r.rows, w))
    return "\n".join(lines)


# --------------------------------------------------------------------------- figures
def plot_windows(rows: dict[float, dict[str, float]], ax=None):
    """Bars of :func:`window_rms` at both frequencies, the paper's proposed row dashed."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(7, 3.2))
    keys = list(rows[FREQS[0]])
    x = np.arange(len(keys))
    for i, f in enumerate(FREQS):
        ax.bar(x + 0.38 * i, [rows[f].get(k, np.nan) for k in keys], 0.38, label=f"{f} Hz")
        ax.axhline(PAPER_PROPOSED[f], color=f"C{i}", ls="--", lw=1)
    ax.plot([], [], color="0.3", ls="--", lw=1, label="paper, proposed")
    ax.set_xticks(x + 0.19, keys, rotation=20, fontsize=8)
    ax.set_ylabel("proposed RMS [deg]")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    ax.figure.tight_layout()
    return ax.figure


def angle_grids(thermal: ThermalModel, angle: AngleModel, gains: Sequence[float], lags: Sequence[float],
                seed: int = SCORE_SEED) -> dict[str, dict[float, np.ndarray]]:
    """:func:`angle_grid` for both controllers: ``{controller: {f: (n_gain, n_lag)}}``."""
    return {k: angle_grid(thermal, angle, gains, lags, seed=seed, controller=k) for k in CONTROLLERS}


def plot_mismatch_grid(grids: dict[str, dict[float, np.ndarray]], gains, lags, point=None):
    """Proposed RMS over eq. (1)'s ``(g, l)``; where each controller meets the paper (contours)."""
    import matplotlib.pyplot as plt

    from matplotlib.lines import Line2D

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4), layout="constrained")
    for ax, f in zip(axes, FREQS):
        im = ax.pcolormesh(lags, gains, grids["proposed"][f], shading="nearest", vmin=0, vmax=3)
        for k, style in (("proposed", dict(color="w", ls="-")), ("feedback", dict(color="r", ls="--"))):
            for line in _level_lines(lags, gains, grids[k][f], PAPER[k][f]):
                ax.plot(line[:, 0], line[:, 1], lw=1.5, **style)
        if point is not None:
            ax.plot(point[1], point[0], "w*", ms=12, mec="k", mew=0.5)
        ax.set_title(f"f = {f} Hz", fontsize=10)
        ax.set_xlabel("$b/k_s$ factor $l$")
        ax.set_ylabel("$c/k_s$ factor $g$")
    fig.colorbar(im, ax=axes, label="proposed RMS [deg]")
    handles = [Line2D([], [], color="w", mec="k", label="proposed RMS = paper's proposed row"),
               Line2D([], [], color="r", ls="--", label="feedback RMS = paper's feedback row"),
               Line2D([], [], color="w", marker="*", ms=11, mec="k", ls="", label="fit to the proposed row")]
    leg = fig.legend(handles=handles, loc="outside lower center", ncol=3, fontsize=8, facecolor="0.75")
    leg.get_frame().set_edgecolor("0.5")
    return fig


def _level_lines(x, y, z, level: float, min_points: int = 3) -> list[np.ndarray]:
    """The lines where the grid ``z(y, x)`` crosses ``level`` ((n, 2) arrays of x, y), without the
    two-point fragments a coarse grid leaves in its corners."""
    import contourpy

    lines = contourpy.contour_generator(np.asarray(x, float), np.asarray(y, float), np.asarray(z, float)).lines(level)
    return [np.asarray(line) for line in lines if len(line) >= min_points]


def plot_mismatch_runs(thermal: ThermalModel, angle: AngleModel, gain: float, lag: float,
                       frequency_Hz: float = 0.06, seed: int = SCORE_SEED):
    """Both controllers' runs at ``frequency_Hz``, identified eq. (1) against the scaled one."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(10, 5.5), sharex=True)
    for ax, kind in zip(axes, CONTROLLERS):
        for i, (name, model) in enumerate((("identified", angle), (f"g={gain:.2f}, l={lag:.2f}",
                                                                   scaled_angle(angle, gain, lag)))):
            r = tracking_run(kind, frequency_Hz, thermal, model, seed=seed)
            m = r.scored_mask()
            if i == 0:
                ax.plot(r.time_s[m], r.theta_d_deg[m], "k", lw=1, label="desired")
            ax.plot(r.time_s[m], r.angle_deg[m], f"C{3 * i}", lw=1,
                    label=f"{name}: RMS {r.rms():.2f} deg, lag {r.phase_lag_s():.1f} s")
        ax.set_ylabel("angle [deg]")
        ax.set_title(f"{kind}, {frequency_Hz} Hz (paper {PAPER[kind][frequency_Hz]} deg)", fontsize=9)
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    axes[1].set_xlabel("time [s]")
    fig.tight_layout()
    return fig


_AXIS_LABELS = {"g": "$g$", "s": "$s$", "n": "$n$", "tau": r"$\tau$ [s]", "lead": "lead [s]"}


def plot_hypotheses(results: Sequence[HypothesisResult]):
    """Each one-parameter hypothesis: the proposed RMS at both frequencies against its parameter."""
    import matplotlib.pyplot as plt

    one = [r for r in results if r.grid.size]
    fig, axes = plt.subplots(1, len(one), figsize=(3.1 * len(one), 3.6), sharey=True, layout="constrained")
    for ax, r in zip(np.atleast_1d(axes), one):
        for i, f in enumerate(FREQS):
            ax.plot(r.grid, r.grid_rms[f], "-o", ms=2.5, color=f"C{i}", label=f"{f} Hz")
            ax.axhline(PAPER_PROPOSED[f], color=f"C{i}", ls="--", lw=0.8, label=f"paper, {f} Hz")
        ax.axvline(r.values[0], color="0.5", ls=":", lw=1, label="fitted value")
        ax.set_xlabel(_AXIS_LABELS.get(r.hypothesis.parameters[0], r.hypothesis.parameters[0]))
        ax.set_title(r.hypothesis.title or r.hypothesis.name, fontsize=8)
        ax.set_ylabel("proposed RMS [deg]")
        ax.tick_params(labelleft=True)
    handles, labels = np.atleast_1d(axes)[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=5, fontsize=8, frameon=False)
    return fig


def plot_flexion(runs: dict[float, RunResult]):
    """Eq. (7)'s estimate and the desired rise against the true fibre, by phase (0.5: the flexion point)."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(runs), figsize=(11, 3.2), sharey=True)
    for ax, (f, r) in zip(axes, runs.items()):
        ph, et = fold(r, r.dT_est_K - r.dT_true_K)
        ax.plot(ph, et, "k", label="eq. (7) estimate - true fibre")
        ph, ed = fold(r, r.dT_d_K - r.dT_true_K)
        ax.plot(ph, ed, "C3", label="desired - true fibre")
        ax.axvline(0.5, color="0.6", ls=":", lw=1)
        ax.axhline(0, color="k", lw=0.5)
        ax.set_title(f"proposed, {f} Hz", fontsize=9)
        ax.set_xlabel("phase of the period (0.5: the peak)")
        ax.set_ylabel("temperature error [K]")
        ax.tick_params(labelleft=True)
    axes[0].legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig


def surviving_range(result: HypothesisResult, tolerance_deg: float = TOLERANCE_DEG) -> tuple[float, float] | None:
    """Smallest and largest grid value of a one-parameter feed-forward hypothesis whose
    proposed row (on the fitting seed) is within ``tolerance_deg`` of the paper's at both
    frequencies; ``None`` if there is none. Its feedback row cannot move (see :func:`survives`)."""
    if not result.grid.size:
        raise ParameterError("surviving_range needs a one-parameter hypothesis")
    ok = np.all([np.abs(result.grid_rms[f] - PAPER_PROPOSED[f]) <= tolerance_deg for f in FREQS], axis=0)
    return (float(result.grid[ok].min()), float(result.grid[ok].max())) if ok.any() else None


def plot_ff_runs(thermal: ThermalModel, angle: AngleModel, result: HypothesisResult, seed: int = SCORE_SEED):
    """The proposed controller with a one-parameter feed-forward error against the plain one, both frequencies.

    Top: angles; bottom: the command ``V_in``.
    """
    import matplotlib.pyplot as plt

    h = result.hypothesis
    fig, axes = plt.subplots(2, len(FREQS), figsize=(12, 5.5), sharex="col")
    for j, f in enumerate(FREQS):
        plain = tracking_run("proposed", f, thermal, angle, seed=seed)
        var = h.run(thermal, angle, "proposed", f, seed, result.values)
        m = plain.scored_mask()
        axes[0, j].plot(plain.time_s[m], plain.theta_d_deg[m], "k", lw=1, label="desired")
        vals = ", ".join(f"{p} = {v:.2f}" for p, v in zip(h.parameters, result.values))
        for i, (name, r) in enumerate((("as identified", plain), (vals, var))):
            axes[0, j].plot(r.time_s[m], r.angle_deg[m], f"C{3 * i}", lw=1, label=f"{name}: {r.rms():.2f} deg")
            axes[1, j].plot(r.time_s[m], r.v_in_V[m], f"C{3 * i}", lw=0.8)
        axes[0, j].set_title(f"proposed, {f} Hz (paper {PAPER_PROPOSED[f]} deg)", fontsize=9, pad=20)
        axes[0, j].legend(fontsize=7, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=3, frameon=False)
        axes[1, j].set_xlabel("time [s]")
        axes[0, j].set_ylabel("angle [deg]")
        axes[1, j].set_ylabel("$V_{in}$ [V]")
    fig.tight_layout()
    return fig

"""Batched simulation: many closed loops, the rig core and the controller kernel looped over runs. Each run is that of
:func:`tpf.loop.run` on ``VirtualRig(camera=False)``, its noise from its own ``np.random.default_rng(seed)``;
controllers without a compiled kernel run one by one."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import paper
from ._jit import njit_cached
from .control.factory import ControllerSpec
from .control.pi import controller_step
from .errors import ParameterError
from .experiments import desired_angle_deg
from .loop import DEFAULT_PERIODS, SCORED_PERIODS, TRAJECTORY_START_S, RunResult, run
from .params import RigParams
from .progress import ProgressLike, open_bar
from .rig import core
from .rig.interface import Reading
from .rig.virtual import VirtualRig

__all__ = ["RunSpec", "BatchedRig", "BatchResult", "RECORDABLE", "noise_blocks", "tracking_batch"]

#: Signals a batch can record, one value per run and sample.
RECORDABLE = ("angle_deg", "angle_true_deg", "wire_C", "fibre_C", "wire_opposing_C", "fibre_opposing_C",
              "v_in_V", "v_applied_V", "v_out_V", "dT_d_K", "dT_est_K", "u_ff", "u_fb", "R_ohm", "fault")


@dataclass(frozen=True)
class RunSpec:
    """One tracking run of a batch (section IV), as :func:`tpf.loop.tracking_run`; ``duration_s`` replaces the rest and
    ``periods`` periods, ``trajectory_deg(t)`` [deg] the paper's trajectory (needs ``duration_s``)."""

    controller: ControllerSpec | Callable[[Any], Any]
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
        if not self.frequency_Hz > 0:
            raise ParameterError(f"frequency must be > 0 Hz, got {self.frequency_Hz}")
        if not 1 <= self.scored_periods <= self.periods:
            raise ParameterError("need 1 <= scored_periods <= periods")
        period = 1.0 / self.frequency_Hz   # the rest, then periods periods, scored over the last scored_periods
        duration = TRAJECTORY_START_S + self.periods * period
        window = (TRAJECTORY_START_S + (self.periods - self.scored_periods) * period, duration - dt_s)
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
        return np.asarray(desired_angle_deg(t, self.frequency_Hz, self.amplitude_deg, TRAJECTORY_START_S), dtype=float)


_PER_CHUNK = core.NOISE_CHUNK // 2  # readings per chunk of normals


class BatchedRig:
    """``n_runs`` virtual rigs (camera off, constant ambient) as one array, row ``j`` run ``j``'s core array."""

    def __init__(self, params: Sequence[RigParams], seeds: Sequence[int],
                 ambient_C: Sequence[float | None] | None = None) -> None:
        params = list(params)
        n = len(params)
        if n == 0:
            raise ParameterError("a batch needs at least one run")
        self.seeds, amb = [int(s) for s in seeds], [None] * n if ambient_C is None else list(ambient_C)
        if len(self.seeds) != n or len(amb) != n:
            raise ParameterError(f"{n} parameter sets but {len(self.seeds)} seeds and {len(amb)} ambient temperatures")
        dts = {p.sample_period_s for p in params}
        if len(dts) != 1:
            raise ParameterError(f"all runs of a batch need the same sample period, got {sorted(dts)}")
        self.n_runs, self.sample_period_s, self.params = n, dts.pop(), params
        cache: dict[tuple, tuple] = {}
        rows = []
        for p, a in zip(params, amb):
            key = (p, p.ambient_C if a is None else float(a))
            if key not in cache:
                rig = VirtualRig(p, seed=0, ambient=key[1], camera=False)
                cache[key] = (rig.core_array(), rig.bridge)
            rows.append(cache[key])
        self.bridges, self._rest = [r[1] for r in rows], np.stack([r[0] for r in rows])
        self.reset()

    def reset(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every run at rest, noise re-seeded; returns the first readings ``(v_out, v_out_opposing, angle_deg)``."""
        self.arrays = self._rest.copy()
        self._rngs = [np.random.default_rng(s) for s in self.seeds]
        self._chunk = -1
        self.refill(0)
        return _read_all(self.arrays)

    def refill(self, chunk: int) -> None:
        """Draw noise chunk number ``chunk`` of every run (readings ``2048 chunk`` to ``2048 chunk + 2047``)."""
        while self._chunk < chunk:
            for g, row in zip(self._rngs, self.arrays):
                g.standard_normal(out=row[core.NOISE:])
            self._chunk += 1


@njit_cached
def _read_all(C):  # pragma: no cover - compiled
    n = C.shape[0]
    out = np.empty((3, n))
    for j in range(n):
        out[0, j], out[1, j], out[2, j] = core.read(C[j], 0, C[j, core.V_A], 0.0)
    return out[0], out[1], out[2]


@njit_cached
def _closed_block(C, P, S, EP, ES, thd, n_samples, k0, k1, state, rec, slots):  # pragma: no cover - compiled
    """Steps ``k0 <= k < k1`` of every run: record, command (:func:`controller_step`), rig step (core)."""
    deg = 180.0 / math.pi
    truth = (core.ANGLE, core.TW_A, core.TF_A, core.TW_B, core.TF_B)  # RECORDABLE[1:6]
    any_truth = (slots[1:6] >= 0).any()
    any_ctrl = slots[6] >= 0 or (slots[8:] >= 0).any()
    for j in range(C.shape[0]):
        c, p, s, ep, es = C[j], P[j], S[j], EP[j], ES[j]
        v_out, angle = state[0, j], state[1, j]
        for k in range(k0, min(k1, n_samples[j])):
            if slots[0] >= 0:
                rec[slots[0], j, k] = angle
            if any_truth:
                for f in range(5):
                    if slots[1 + f] >= 0:
                        rec[slots[1 + f], j, k] = c[truth[f]] * (deg if f == 0 else 1.0)
            v = controller_step(p, s, ep, es, v_out, thd[j, k])
            if any_ctrl:
                for f, x in ((6, v[0]), (8, v_out), (9, v[1]), (10, v[2]), (11, v[3]), (12, v[4]), (13, v[5]),
                             (14, v[6])):
                    if slots[f] >= 0:
                        rec[slots[f], j, k] = x
            v_out, _, angle = core.step(c, 2 * ((k + 1) % 2048), v[0], 0.0)
            if slots[7] >= 0:
                rec[slots[7], j, k] = c[core.V_A]
        state[0, j], state[1, j] = v_out, angle


def noise_blocks(n_steps: int):
    """``(chunk, k0, k1)``: the steps ``k`` whose reading ``k + 1`` uses noise chunk ``chunk``."""
    for m in range((n_steps + _PER_CHUNK) // _PER_CHUNK + 1):
        k0, k1 = max(0, m * _PER_CHUNK - 1), min(n_steps, (m + 1) * _PER_CHUNK - 1)
        if k0 < k1:
            yield m, k0, k1


@dataclass(frozen=True)
class BatchResult:
    """The runs of a batch: ``signals`` ``(n_runs, n_max)`` (padded with ``nan``); ``single`` the runs run one by one."""

    runs: tuple[RunSpec, ...]
    labels: tuple[str, ...]
    time_s: np.ndarray
    n_samples: np.ndarray
    windows: np.ndarray
    signals: dict[str, np.ndarray]
    v_max_V: np.ndarray
    wall_s: float = 0.0
    single: dict[int, RunResult] = field(default_factory=dict)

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
        if i in self.single:
            return self.single[i]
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
            dT_d_K=get("dT_d_K"), dT_est_K=get("dT_est_K"), dT_true_K=fibre - fibre[0], fibre_true_C=fibre,
            wire_true_C=get("wire_C"), v_in_V=get("v_in_V"), v_in_opposing_V=np.zeros(n),
            v_applied_V=get("v_applied_V"), u_ff=get("u_ff"), u_fb=get("u_fb"), R_ohm=get("R_ohm"), fault=get("fault"),
            v_max_V=float(self.v_max_V[i]),
            rms_window_s=(float(self.windows[i, 0]), float(self.windows[i, 1])), extra=extra,
            meta={"seed": spec.seed, "periods": spec.periods, "scored_periods": spec.scored_periods, "batched": True})

    def rms(self, true_angle: bool = False) -> np.ndarray:
        """RMS tracking error [deg] of every run (:meth:`tpf.loop.RunResult.rms`)."""
        return np.array([self.run_result(i).rms(true_angle=true_angle) for i in range(self.n_runs)])

    def phase_lag_s(self) -> np.ndarray:
        """Phase lag [s] of every run (:meth:`tpf.loop.RunResult.phase_lag_s`)."""
        return np.array([self.run_result(i).phase_lag_s() for i in range(self.n_runs)])

    def max_fibre_temperature_C(self) -> np.ndarray:
        """Highest true fibre temperature of every run [degC]."""
        return np.array([float(np.max(self.signal("fibre_C", i))) for i in range(self.n_runs)])


_FIELDS = {"angle_true_deg": "angle_true_deg", "wire_C": "wire_true_C", "fibre_C": "fibre_true_C",
           "v_in_V": "v_in_V", "v_applied_V": "v_applied_V", "dT_d_K": "dT_d_K", "dT_est_K": "dT_est_K",
           "u_ff": "u_ff", "u_fb": "u_fb", "R_ohm": "R_ohm", "fault": "fault", "angle_deg": "angle_deg"}


def _one_by_one(runs, idx, params, dt, timing):
    """Runs ``idx`` through :func:`tpf.loop.run`, each on its own :class:`~tpf.rig.VirtualRig`."""
    out = {}
    for j in idx:
        spec = runs[j]
        rig = VirtualRig(params[j], seed=spec.seed, ambient=spec.ambient_C, camera=False)
        make = spec.controller
        ctrl = make.build(rig.bridge) if isinstance(make, ControllerSpec) else make(rig)
        n, window = timing[j]
        out[j] = run(rig, ctrl, spec.trajectory(n, dt), n * dt, rms_window_s=window, frequency_Hz=spec.frequency_Hz,
                     meta={"seed": spec.seed, "periods": spec.periods, "scored_periods": spec.scored_periods})
    return out


def _simulate(runs: Sequence[RunSpec], record: Sequence[str], progress: ProgressLike) -> tuple:
    """Signals, trajectories, samples, windows, labels, ``V_max`` and run-by-run results of ``runs`` (one process)."""
    default = RigParams()
    params = [r.rig_params if r.rig_params is not None else default for r in runs]
    dts = {p.sample_period_s for p in params}
    if len(dts) != 1:
        raise ParameterError(f"all runs of a batch need the same sample period, got {sorted(dts)}")
    dt = dts.pop()
    timing = [r.timing(dt) for r in runs]
    n_samples = np.array([n for n, _ in timing])
    n_max = int(n_samples.max())
    thd = np.empty((len(runs), n_max))
    for j, (r, (n, _)) in enumerate(zip(runs, timing)):
        thd[j, :n] = r.trajectory(n, dt)
        thd[j, n:] = thd[j, n - 1]
    ctrls = [r.controller.build(p.bridge) if isinstance(r.controller, ControllerSpec) else None
             for r, p in zip(runs, params)]
    fast = [j for j, c in enumerate(ctrls) if c is not None and c.compiled() is not None]
    slow = [j for j in range(len(runs)) if j not in set(fast)]
    if fast and not np.all(np.abs(thd[fast]) <= 180.0):
        raise ParameterError("a desired angle beyond half a turn (180 deg): degrees passed as radians?")
    rec = np.full((len(record), len(runs), n_max), np.nan)
    labels: list = [None] * len(runs)
    vmax = np.full(len(runs), np.nan)
    single = _one_by_one(runs, slow, params, dt, timing)
    for j, res in single.items():
        labels[j], vmax[j] = res.controller, res.v_max_V
        for f, name in enumerate(record):
            val = getattr(res, _FIELDS[name]) if name in _FIELDS else res.extra.get(name)
            if val is not None:
                rec[f, j, :len(val)] = val
    if fast:
        sel = np.array(fast)
        rig = BatchedRig([params[j] for j in fast], [runs[j].seed for j in fast], [runs[j].ambient_C for j in fast])
        first = _read_all(rig.arrays)
        for i, j in enumerate(fast):
            ctrls[j].reset(Reading(first[0][i], first[1][i], first[2][i], math.nan))
            labels[j], vmax[j] = runs[j].controller.label, ctrls[j].config.v_max_V
        P, EP = (np.stack([ctrls[j].compiled()[i] for j in fast]) for i in (0, 1))
        S, ES = np.stack([ctrls[j].state for j in fast]), np.stack([ctrls[j].estimator.state for j in fast])
        state = np.array([first[0], first[2]])
        slots = np.array([record.index(f) if f in record else -1 for f in RECORDABLE])
        sub = rec if len(fast) == len(runs) else np.ascontiguousarray(rec[:, sel])
        t_thd, n_fast = np.ascontiguousarray(thd[sel]), n_samples[sel]
        bar = open_bar(progress, n_max, f"{len(fast)} runs", unit="step", leave=False, mininterval=0.5)
        for m, k0, k1 in noise_blocks(n_max):
            rig.refill(m)
            _closed_block(rig.arrays, P, S, EP, ES, t_thd, n_fast, k0, k1, state, sub, slots)
            bar.update(k1 - k0)
        bar.close()
        rec[:, sel] = sub
    return dict(zip(record, rec)), thd, n_samples, np.array([w for _, w in timing]), tuple(labels), vmax, single, dt


def tracking_batch(runs: Sequence[RunSpec], record: Sequence[str] | str = "all",
                   progress: ProgressLike = False) -> BatchResult:
    """The paper's tracking experiment (section IV) for every :class:`RunSpec`; ``record``: ``"all"``
    (:data:`RECORDABLE`), ``"score"`` (the encoder angle) or names."""
    runs = tuple(runs)
    if not runs:
        raise ParameterError("no runs")
    record = RECORDABLE if record == "all" else ("angle_deg",) if record == "score" else tuple(record)
    unknown = set(record) - set(RECORDABLE)
    if unknown:
        raise ParameterError(f"cannot record {sorted(unknown)}; choose from {', '.join(RECORDABLE)}")
    t_start = time.perf_counter()
    signals, thd, n_samples, windows, labels, vmax, single, dt = _simulate(runs, record, progress)
    signals["theta_d_deg"] = thd
    for j, n in enumerate(n_samples):
        for a in signals.values():
            a[j, n:] = np.nan
    return BatchResult(runs=runs, labels=labels, time_s=np.arange(thd.shape[1]) * dt, n_samples=n_samples,
                       windows=windows, signals=signals, v_max_V=vmax, wall_s=time.perf_counter() - t_start,
                       single=single)

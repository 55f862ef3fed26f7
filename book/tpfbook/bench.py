"""Benchmarks: wall time of closed-loop runs, reported as medians.

Timing depends on the machine and on what else it is doing, so the figures
are medians over repeats, with the spread beside them, and never a pass/fail
test. ``python -m tpfbook bench`` (``make bench``) prints them.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import time

import numpy as np

from tpf import (AngleModel, ControllerSpec, IdentificationResult, RunSpec, ThermalModel, VirtualRig,
                 build_controller, data_dir as shipped_data_dir, desired_angle_deg, identify, run)
from tpf.control import PREDICTIVE_CONTROLLERS, KalmanDesign
from tpf.control.preview import SinusoidReference
from tpf.errors import MissingFileError
from tpfbook.batchtools import parallel_batch
from tpfbook.designs import kalman_design
from tpfbook.stored import StaleResultError
from tpf.validate import MAX_REPEATS, check_int

__all__ = ["check_repeats", "bench", "import_times", "closed_loop_times", "rig_only_times", "controller_step_times",
           "STEP_CONTROLLERS", "REAL_TIME_BUDGET_S"]


def check_repeats(repeats, name: str = "repeats") -> int:
    """A number of benchmark repeats: an integer from 1 to :data:`tpf.validate.MAX_REPEATS`."""
    return check_int(repeats, name, 1, MAX_REPEATS)


#: Controllers whose compute per sample ``bench`` measures (``controller_step_s``).
STEP_CONTROLLERS = ("feedback", "proposed", "kalman", "antagonistic", "preview", "mpc")
#: Compute budget per sample for real time: half the 10 ms sample period [s].
REAL_TIME_BUDGET_S = 0.005


def _proposed_run(ident, seed: int, duration_s: float):
    """The benchmark's run: the proposed controller tracking 0.03 Hz on a virtual rig (camera off)."""
    rig = VirtualRig(seed=seed, camera=False)
    return run(rig, build_controller("proposed", ident.thermal, ident.angle, rig),
               lambda t: desired_angle_deg(t, 0.03), duration_s)


def _identified(data_dir=None):
    """The models identified from ``data_dir`` (default: the committed data), after one short untimed run.

    The untimed run loads (or, in a fresh checkout, compiles) the rig's
    compiled core, so that no timed run pays for it.
    """
    ident = identify(data_dir if data_dir is not None else shipped_data_dir())
    _proposed_run(ident, 0, 1.0)
    return ident


def closed_loop_times(repeats: int = 9, duration_s: float = 100.0, data_dir=None) -> list[float]:
    """Wall times [s] of ``repeats`` closed-loop runs of ``duration_s`` (rig, proposed controller, recording)."""
    ident = _identified(data_dir)
    times = []
    for seed in range(repeats):
        t0 = time.perf_counter()
        _proposed_run(ident, seed, duration_s)
        times.append(time.perf_counter() - t0)
    return times


def rig_only_times(repeats: int = 9, duration_s: float = 100.0, data_dir=None) -> list[float]:
    """Wall times [s] of the rig alone for ``duration_s``: the same steps as a closed loop, without the controller.

    The commands are those of one proposed-controller run, played back open
    loop, so the rig does the same work; the difference from
    :func:`closed_loop_times` is the controller's and the runner's share.
    """
    commands = _proposed_run(_identified(data_dir), 0, duration_s).v_in_V.tolist()
    times = []
    for seed in range(repeats):
        step = VirtualRig(seed=seed, camera=False).step
        t0 = time.perf_counter()
        for v in commands:
            step(v, 0.0)
        times.append(time.perf_counter() - t0)
    return times


class _TimedController:
    """Wraps a controller and records the wall time of every ``command`` call."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.name = inner.name
        self.config = getattr(inner, "config", None)
        self.times: list[float] = []
        if hasattr(inner, "set_reference"):
            self.set_reference = inner.set_reference

    def reset(self, first):
        self.inner.reset(first)

    def command(self, reading, theta_d_deg):
        t0 = time.perf_counter()
        out = self.inner.command(reading, theta_d_deg)
        self.times.append(time.perf_counter() - t0)
        return out

    def trace(self):
        return self.inner.trace()


def controller_step_times(names=STEP_CONTROLLERS, frequency_Hz: float = 0.06, duration_s: float = 60.0,
                          data_dir=None, ident: IdentificationResult | None = None,
                          design: KalmanDesign | None = None,
                          predictive_angle: AngleModel | None = None) -> dict[str, list[float]]:
    """Wall time [s] of each controller's ``command`` (one 10 ms sample: estimate and control law), per sample.

    Each controller tracks ``frequency_Hz`` for ``duration_s`` on a virtual
    rig (camera off), its commands timed one by one; the rig is not timed.
    Every model comes from ``ident`` (default: identified from ``data_dir``,
    the committed data if ``None``); the Kalman controller's filter is
    ``design`` if given, else ``design_kalman(ident)``, and the predictive
    controllers' angle model ``predictive_angle`` if given, else the one
    :func:`tpf.control.angle_model_for` selects from ``ident``'s records.
    """
    if ident is None:
        ident = _identified(data_dir if data_dir is not None else shipped_data_dir())
    else:
        _proposed_run(ident, 0, 1.0)        # loads the rig's compiled core, untimed
    out: dict[str, list[float]] = {}
    for name in names:
        rig = VirtualRig(seed=0, camera=False)
        if name in PREDICTIVE_CONTROLLERS and predictive_angle is not None:
            inner = build_controller(name, ident.thermal, predictive_angle, rig)
        else:
            extra = {"design": design} if name == "kalman" and design is not None else {}
            inner = build_controller(name, ident, rig, **extra)
        ctrl = _TimedController(inner)
        run(rig, ctrl, SinusoidReference(frequency_Hz), duration_s)
        out[name] = ctrl.times
    return out


def _step_summary(times: list[float]) -> dict[str, float]:

    a = np.asarray(times)
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)), "max": float(a.max()),
            "samples": int(a.size), "real_time": bool(np.percentile(a, 99) < REAL_TIME_BUDGET_S)}


def import_times(repeats: int = 9) -> list[float]:
    """Wall times [s] of ``python -c "import tpf"``, each in a fresh interpreter (its start-up included).

    The interpreter and its environment are this process's (``sys.executable``, ``os.environ``).
    """
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "import tpf"], check=True, capture_output=True, timeout=120)
        times.append(time.perf_counter() - t0)
    return times


def _shipped_step_times() -> dict[str, list[float]]:
    """:func:`controller_step_times` on the shipped identification, with the book's stored Kalman design
    (:func:`tpfbook.designs.kalman_design`, equal to ``design_kalman(ident)``; computed afresh if it is missing
    or was made from other records) and the softening spring, the angle model the predictive controllers'
    selection picks on these records (``tests/test_stored_predictive.py``): the compute is timed, not the
    design."""
    ident = _identified(shipped_data_dir())
    try:
        design = kalman_design(ident)
    except (MissingFileError, StaleResultError):
        design = None
    return controller_step_times(ident=ident, design=design, predictive_angle=ident.angle_softening)


def bench(repeats: int = 9, batched: bool = True, batched_repeats: int = 3) -> dict[str, float]:
    """The benchmark figures (the ``bench --json`` contract).

    ``closed_loop_100s_median_s``: median wall time of one 100 s closed loop
    (10,000 steps, rig included). ``rig_only_100s_median_s``: the rig's share
    (:func:`rig_only_times`). ``batched_1000x100s_median_s``: median wall
    time of 1,000 such runs advanced together (:func:`bench_batched`).
    ``controller_step_s``: per controller, the median and 99th percentile
    (and maximum) of one sample's compute [s] (:func:`controller_step_times`),
    and whether the 99th percentile is inside :data:`REAL_TIME_BUDGET_S`.
    ``import_median_s``: median wall time of ``python -c "import tpf"`` in a
    fresh process (:func:`import_times`). ``load_average_1min``: the
    machine's load when measured (other work slows every figure).
    """
    check_repeats(repeats)
    check_repeats(batched_repeats, "batched_repeats")
    times = closed_loop_times(repeats)
    med = statistics.median(times)
    out: dict[str, float] = {
        "closed_loop_100s_median_s": med,
        "closed_loop_100s_min_s": min(times),
        "closed_loop_100s_max_s": max(times),
        "real_time_factor": 100.0 / med,
        "rig_only_100s_median_s": statistics.median(rig_only_times(repeats)),
        "repeats": repeats,
        "import_median_s": statistics.median(import_times(repeats)),
    }
    out["controller_step_s"] = {name: _step_summary(t) for name, t in _shipped_step_times().items()}
    out["load_average_1min"] = os.getloadavg()[0]
    if batched:
        b = bench_batched(n_runs=1000, duration_s=100.0, repeats=batched_repeats)
        out.update({k: v for k, v in b.items() if k.startswith("batched")})
    return out


def bench_batched(n_runs: int = 1000, duration_s: float = 100.0, repeats: int = 3, thermal: ThermalModel | None = None,
                  angle: AngleModel | None = None, frequency_Hz: float = 0.03, workers: int = 1) -> dict[str, float]:
    """Median wall time of ``n_runs`` closed-loop runs of ``duration_s`` each, batched.

    The runs are those of :func:`tpfbook.bench.closed_loop_times` (the proposed
    controller on the 0.03 Hz trajectory, one noise seed per run), with the
    encoder angle recorded and every run's RMS computed. The models default to
    those identified from the committed data (identification is not timed).
    ``workers`` processes share the runs: on an idle two-core machine two
    halve the time, but when other work holds the second core they are
    slower than one, so one (the default) gives the steadier figure.

    Returns
    -------
    dict
        ``"batched_1000x100s_median_s"`` (wall time, named for the default
        sizes; the actual ones are beside it), min, max, the median CPU time
        of this process and its workers, runs, duration, workers and the
        speed-up over real time.
    """
    if repeats < 1 or n_runs < 1:
        raise ValueError("repeats and n_runs must be >= 1")
    if thermal is None or angle is None:
        ident = identify(shipped_data_dir())
        thermal, angle = ident.thermal, ident.angle
    spec = ControllerSpec.of("proposed", thermal, angle)
    runs = [RunSpec(spec, frequency_Hz, seed=s, duration_s=duration_s) for s in range(n_runs)]
    times, cpu = [], []
    for _ in range(repeats):
        c0 = os.times()
        t0 = time.perf_counter()
        res = parallel_batch(runs, record="score", workers=workers)
        res.rms()
        times.append(time.perf_counter() - t0)
        c1 = os.times()
        cpu.append((c1.user - c0.user) + (c1.system - c0.system)
                   + (c1.children_user - c0.children_user) + (c1.children_system - c0.children_system))
    med = statistics.median(times)
    return {
        "batched_1000x100s_median_s": med,
        "batched_min_s": min(times),
        "batched_max_s": max(times),
        "batched_cpu_median_s": statistics.median(cpu),
        "batched_workers": workers,
        "batched_runs": n_runs,
        "batched_duration_s": duration_s,
        "batched_repeats": repeats,
        "batched_real_time_factor": n_runs * duration_s / med,
    }

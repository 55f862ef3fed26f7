"""Benchmarks: wall time of closed-loop runs, reported as medians.

Timing depends on the machine and on what else it is doing, so the figures
are medians over repeats, with the spread beside them, and never a pass/fail
test. ``python -m tpf bench`` (``make bench``) prints them.
"""

from __future__ import annotations

import statistics
import time

from ..experiments import desired_angle_deg
from ..identify import identify
from ..loop import make_controller, run
from ..rig.virtual import VirtualRig

__all__ = ["bench", "closed_loop_times", "rig_only_times"]


def _proposed_run(ident, seed: int, duration_s: float):
    """The benchmark's run: the proposed controller tracking 0.03 Hz on a virtual rig (camera off)."""
    rig = VirtualRig(seed=seed, camera=False)
    return run(rig, make_controller("proposed", ident.thermal, ident.angle, rig),
               lambda t: desired_angle_deg(t, 0.03), duration_s)


def _identified(data_dir=None):
    """The models identified from ``data_dir`` (default: the committed data), after one short untimed run.

    The untimed run loads (or, in a fresh checkout, compiles) the rig's
    compiled core, so that no timed run pays for it.
    """
    from ..cli import default_data_dir

    ident = identify(data_dir if data_dir is not None else default_data_dir())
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


def bench(repeats: int = 9, batched: bool = True, batched_repeats: int = 3) -> dict[str, float]:
    """The benchmark figures (the ``bench --json`` contract).

    ``closed_loop_100s_median_s``: median wall time of one 100 s closed loop
    (10,000 steps, rig included). ``rig_only_100s_median_s``: the rig's share
    (:func:`rig_only_times`). ``batched_1000x100s_median_s``: median wall
    time of 1,000 such runs advanced together (:func:`tpf.batch.bench_batched`).
    """
    if repeats < 1 or batched_repeats < 1:
        raise ValueError("repeats must be >= 1")
    times = closed_loop_times(repeats)
    med = statistics.median(times)
    out: dict[str, float] = {
        "closed_loop_100s_median_s": med,
        "closed_loop_100s_min_s": min(times),
        "closed_loop_100s_max_s": max(times),
        "real_time_factor": 100.0 / med,
        "rig_only_100s_median_s": statistics.median(rig_only_times(repeats)),
        "repeats": repeats,
    }
    if batched:
        from ..batch import bench_batched

        b = bench_batched(n_runs=1000, duration_s=100.0, repeats=batched_repeats)
        out.update({k: v for k, v in b.items() if k.startswith("batched")})
    return out

"""Helpers only the book uses: batches over worker processes, open-loop batches, a batch's plot, the textbook
convection relations."""

from __future__ import annotations

import ctypes
import ctypes.util
import math
import multiprocessing as mp
import os
import signal
import sys
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import replace

import numpy as np
from numba import njit

from tpf.batch import BatchedRig, BatchResult, RunSpec, noise_blocks, tracking_batch
from tpf.errors import ParameterError
from tpf.rig import core as rigcore
from tpf.rig.physics import CB_FACTOR, KELVIN, NU0, mixed_convection_h
from tpf.validate import check_workers

__all__ = ["parallel_batch", "process_pool", "run_open_loop", "plot_batch", "air_conductivity",
           "air_kinematic_viscosity", "churchill_chu_h",
           "churchill_bernstein_nu"]


_PR_SET_PDEATHSIG = 1   # linux/prctl.h


def _die_with_parent(parent: int) -> None:
    """Linux: have the kernel send this process SIGTERM when its parent dies (``prctl(PR_SET_PDEATHSIG)``)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    except (OSError, AttributeError):  # pragma: no cover - no libc to ask
        return
    if os.getppid() != parent:  # the parent died before the request took effect
        os._exit(143)


def _worker_start(parent: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)    # the parent reports Ctrl-C and ends its workers
    signal.signal(signal.SIGTERM, signal.SIG_DFL)   # a fork inherits the command line's handler
    _die_with_parent(parent)


def _end(pool: ProcessPoolExecutor) -> None:
    """Terminate the pool's workers at once (pending work is cancelled), then reap them."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for p in procs:
        try:
            p.terminate()
        except (OSError, ValueError, AttributeError):
            pass
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        try:
            p.join(timeout=5)
            if p.is_alive():
                p.kill()
                p.join(timeout=5)
        except (OSError, ValueError, AttributeError, AssertionError):
            pass


@contextmanager
def process_pool(workers: int) -> Iterator[ProcessPoolExecutor]:
    """A ``ProcessPoolExecutor`` of ``workers`` processes that end with the caller (forked where possible).

    Workers ignore SIGINT, are terminated when the ``with`` block raises, and on Linux get SIGTERM when the
    parent dies (``prctl(PR_SET_PDEATHSIG)``).
    """
    workers = check_workers(workers)
    method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context(method),
                               initializer=_worker_start, initargs=(os.getpid(),))
    try:
        yield pool
    except BaseException:
        _end(pool)
        raise
    pool.shutdown(wait=True)


_PENDING: list = []  # the runs handed to forked workers (read, not pickled)


def _batch_part(bounds: tuple[int, int]) -> BatchResult:
    runs, record = _PENDING[0]
    return replace(tracking_batch(runs[bounds[0]:bounds[1]], record=record), runs=())


def parallel_batch(runs: Sequence[RunSpec], record: Sequence[str] | str = "all", progress=False,
                   workers: int = 1) -> BatchResult:
    """:func:`tpf.tracking_batch` with ``workers`` processes sharing the runs (the result does not depend on it)."""
    runs = tuple(runs)
    workers = check_workers(workers)
    if workers == 1 or len(runs) < 2 * workers:
        return tracking_batch(runs, record=record, progress=progress)
    t_start = time.perf_counter()
    edges = np.linspace(0, len(runs), workers + 1).round().astype(int).tolist()
    _PENDING[:] = [(runs, record)]
    try:
        with process_pool(workers) as pool:   # its workers end with this process (SIGTERM, Ctrl-C)
            parts = list(pool.map(_batch_part, list(zip(edges[:-1], edges[1:]))))
    finally:
        _PENDING.clear()
    longest = max(parts, key=lambda p: p.time_s.size)
    n_max = longest.time_s.size

    def pad(a):
        return np.concatenate([a, np.full(a.shape[:-1] + (n_max - a.shape[-1],), np.nan)], axis=-1)

    return BatchResult(
        runs=runs, labels=tuple(lb for p in parts for lb in p.labels), time_s=longest.time_s,
        n_samples=np.concatenate([p.n_samples for p in parts]), windows=np.concatenate([p.windows for p in parts]),
        signals={k: np.concatenate([pad(p.signals[k]) for p in parts]) for k in parts[0].signals},
        v_max_V=np.concatenate([p.v_max_V for p in parts]), wall_s=time.perf_counter() - t_start,
        single={k + lo: v for p, lo in zip(parts, edges) for k, v in p.single.items()})


@njit(cache=True)
def _open_block(C, cmd, opp, k0, k1, rec):  # pragma: no cover - compiled
    deg = 180.0 / math.pi
    for j in range(C.shape[0]):
        c = C[j]
        for k in range(k0, k1):
            va, vb, angle = rigcore.step(c, 2 * ((k + 1) % 2048), cmd[k, j], opp[k, j])
            vals = (va, vb, angle, c[rigcore.ANGLE] * deg, c[rigcore.TW_A], c[rigcore.TF_A], c[rigcore.TW_B],
                    c[rigcore.TF_B])
            for f in range(8):
                rec[f, j, k + 1] = vals[f]


def run_open_loop(rig: BatchedRig, commands: np.ndarray, commands_opposing: np.ndarray | None = None
                  ) -> dict[str, np.ndarray]:
    """Drive every run open loop after a reset: ``commands`` ``(n_steps, n_runs)`` [V] -> ``(n_runs, n_steps + 1)``
    arrays of readings and true state (column ``k`` at ``t_k``).
    """
    cmd = np.ascontiguousarray(commands, dtype=float)
    n_steps, n_runs = cmd.shape
    if n_runs != rig.n_runs:
        raise ParameterError(f"commands are for {n_runs} runs, the rig has {rig.n_runs}")
    opp = np.zeros_like(cmd) if commands_opposing is None else np.ascontiguousarray(commands_opposing, dtype=float)
    if opp.shape != cmd.shape:
        raise ParameterError("commands_opposing must have the shape of commands")
    names = ("v_out_V", "v_out_opposing_V", "angle_deg", "angle_true_deg", "wire_C", "fibre_C",
             "wire_opposing_C", "fibre_opposing_C")
    rec = np.empty((8, n_runs, n_steps + 1))
    rec[:3, :, 0] = rig.reset()
    c = rig.arrays
    rec[3:, :, 0] = (np.degrees(c[:, rigcore.ANGLE]), c[:, rigcore.TW_A], c[:, rigcore.TF_A], c[:, rigcore.TW_B],
                     c[:, rigcore.TF_B])
    for m, k0, k1 in noise_blocks(n_steps):
        rig.refill(m)
        _open_block(rig.arrays, cmd, opp, k0, k1, rec)
    return dict(zip(names, rec))


_UNITS = {"angle_deg": "angle [deg]", "angle_true_deg": "true angle [deg]", "fibre_C": "fibre [degC]",
          "wire_C": "winding [degC]", "v_in_V": "command [V]", "dT_est_K": "estimated rise [K]"}


def plot_batch(batch, ax=None, runs: Sequence[int] | None = None, signal: str = "angle_deg"):
    """Overlay ``signal`` of some runs of ``batch`` (default up to 8) with their desired angles; returns the figure."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(9, 4))
    idx = list(range(min(batch.n_runs, 8))) if runs is None else list(runs)
    for j, i in enumerate(idx):
        t = batch.time_s[: int(batch.n_samples[i])]
        spec = batch.runs[i]
        ax.plot(t, batch.signal(signal, i), lw=0.9, color=f"C{j % 10}",
                label=f"{batch.labels[i]}, {spec.frequency_Hz:g} Hz, seed {spec.seed}")
        if signal.startswith("angle"):
            ax.plot(t, batch.signal("theta_d_deg", i), lw=0.7, ls="--", color=f"C{j % 10}")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(_UNITS.get(signal, signal))
    ax.legend(fontsize=7, loc="upper right")
    return ax.figure


def air_conductivity(film_C: float) -> float:
    """Thermal conductivity of air [W/(m K)] at the film temperature (fit: 0.0241 at 0 degC, 0.0314 at 100)."""
    return 0.0241 * ((film_C + KELVIN) / KELVIN) ** 0.81


def air_kinematic_viscosity(film_C: float) -> float:
    """Kinematic viscosity of air [m^2/s] at the film temperature (fit: 1.33e-5 at 0 degC, 2.30e-5 at 100)."""
    return NU0 * ((film_C + KELVIN) / KELVIN) ** 1.75


def churchill_chu_h(surface_C: float, ambient_C: float, diameter_m: float) -> float:
    """Natural convection of a long horizontal cylinder [W/(m^2 K)] (Churchill and Chu, 1975)."""
    return mixed_convection_h(surface_C, ambient_C, diameter_m, 0.0)


def churchill_bernstein_nu(reynolds: float) -> float:
    """Forced-convection Nusselt number of a cylinder in cross flow (Churchill and Bernstein, 1977; Re < 50)."""
    return 0.3 + CB_FACTOR * reynolds**0.5

"""Helpers only the book uses: open-loop batches, a batch's plot, the textbook convection relations."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import njit

from tpf.batch import BatchedRig, noise_blocks
from tpf.errors import ParameterError
from tpf.rig import core as rigcore
from tpf.rig.physics import CB_FACTOR, KELVIN, NU0, mixed_convection_h

__all__ = ["run_open_loop", "plot_batch", "air_conductivity", "air_kinematic_viscosity", "churchill_chu_h",
           "churchill_bernstein_nu"]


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

"""Batch helpers only the book uses: plotting a :class:`tpf.BatchResult`."""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["plot_batch"]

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

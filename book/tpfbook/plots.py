"""Figure styling shared by the chapters: the chapter computes the curves, these functions draw them."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

__all__ = ["bode", "mark_frequencies", "time_traces", "fault_run", "railed_drive"]

_STYLES = ("-", "--", ":", "-.")


def mark_frequencies(ax, frequencies: Sequence[float]) -> None:
    """Thin grey vertical lines at ``frequencies`` (the trajectories' frequencies)."""
    for f in frequencies:
        ax.axvline(f, color="0.7", lw=0.8, zorder=0)


def bode(axes, f_Hz: np.ndarray, curves: Mapping[str, np.ndarray], marks: Sequence[float] = (),
         db: bool = False, unit: str = "K/deg", reference: str | None = "continuous",
         legend: bool = True) -> None:
    """Magnitude (``axes[0]``) and phase (``axes[1]``) of complex responses against frequency.

    ``curves`` maps a label to a complex response on ``f_Hz`` (or to a pair
    ``(f, response)`` for a curve on its own grid). The curve named
    ``reference`` is drawn thick and black, the others with distinct line styles.
    """
    styles = iter(_STYLES)
    for label, h in curves.items():
        f, h = h if isinstance(h, tuple) else (f_Hz, h)
        ref = label == reference
        kw = dict(color="k", lw=2.2) if ref else dict(ls=next(styles, "-"), lw=1.4)
        mag = 20 * np.log10(np.abs(h)) if db else np.abs(h)
        axes[0].semilogx(f, mag, label=label, **kw)
        axes[1].semilogx(f, np.degrees(np.angle(h)), **kw)
    for ax in axes:
        mark_frequencies(ax, marks)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel(f"|H| [dB re 1 {unit}]" if db else f"|H| [{unit}]")
    axes[1].set_ylabel("phase [deg]")
    axes[-1].set_xlabel("frequency [Hz]")
    if legend:
        axes[0].legend(fontsize=8)


def time_traces(ax, t_s: np.ndarray, traces: Mapping[str, np.ndarray], reference: str | None = None,
                xlabel: str = "time [s]", ylabel: str = "", legend: dict | None = None) -> None:
    """Signals against time; the one named ``reference`` thick and black, dashed if it is a model."""
    for label, y in traces.items():
        kw = dict(color="k", lw=2.0) if label == reference else dict(lw=1.3)
        ax.plot(t_s, y, label=label, **kw)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=8, **(legend or {}))


def fault_run(res, nominal, faults: Sequence, v_max_V: float, t_range: tuple[float, float]):
    """A run with a fault against the same run without it: angle, rise, drive and fault code.

    ``faults`` are the scenario's faults (their ``start_s`` and ``end_s`` are shaded).
    Returns the figure.
    """
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(4, 1, figsize=(9, 8), sharex=True,
                           gridspec_kw={"height_ratios": [2, 1.5, 1.2, 0.6]})
    t = res.time_s
    for a in ax:
        for f in faults:
            a.axvspan(f.start_s, min(f.end_s, t[-1]), color="C3", alpha=0.12, lw=0)
    ax[0].plot(t, res.theta_d_deg, "k", lw=1.2, label="desired")
    ax[0].plot(t, nominal.angle_deg, color="0.6", lw=1.0, label="without the fault")
    ax[0].plot(t, res.angle_deg, "C0", lw=1.0, label="with the fault")
    ax[0].set_ylabel("angle [deg]")
    ax[1].plot(t, res.dT_d_K, "k", lw=1.0, label="desired")
    ax[1].plot(t, res.dT_est_K, "C1", lw=1.0, label="estimated")
    ax[1].plot(t, res.dT_true_K, "C3", lw=1.0, ls="--", label="true (fibre)")
    ax[1].set_ylabel("rise [K]")
    ax[2].plot(t, res.v_in_V, "C2", lw=1.0, label="commanded")
    ax[2].plot(t, res.v_applied_V, "C4", lw=0.8, ls=":", label="applied to the heater")
    ax[2].axhline(v_max_V, color="0.5", lw=0.6, ls=":", label="$V_{max}$")
    ax[2].set_ylabel("drive [V]")
    ax[3].step(t, res.fault, "C3", where="post", lw=1.0)
    ax[3].set_yticks([0, 1, 2, 3])
    ax[3].set_ylabel("fault code")
    ax[3].set_xlabel("time [s]")
    for a in ax[:3]:
        a.legend(loc="upper right", fontsize=8)
    ax[0].set_xlim(*t_range)
    fig.tight_layout()
    return fig


def railed_drive(bare, guarded, ceiling_C: float, trip_C: float, damage_C: float | None = None):
    """Fibre and winding temperatures and the drive, a railed drive stage without and with the interlock."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    for res, colour, what in ((bare, "C3", "no interlock"), (guarded, "C0", "with the interlock")):
        ax[0].plot(res.time_s, res.fibre_true_C, colour, label=f"fibre, {what}")
        ax[0].plot(res.time_s, res.wire_true_C, colour, lw=0.7, ls=":", label=f"winding, {what}")
        ax[1].plot(res.time_s, res.v_applied_V, colour, lw=0.8, label=f"applied, {what}")
    ax[0].axhline(ceiling_C, color="k", lw=0.8, ls="--", label="safe ceiling")
    ax[0].axhline(trip_C, color="0.5", lw=0.8, ls="-.", label="interlock trip (winding)")
    if damage_C is not None:
        ax[0].axhline(damage_C, color="C3", lw=0.8, ls="--", label="damage (the rig stops)")
    ax[0].set_ylim(20, 260)
    ax[0].set_ylabel("temperature [degC]")
    ax[0].legend(loc="upper left", fontsize=8, ncol=2)
    ax[1].plot(guarded.time_s, guarded.v_in_V, "k", lw=1.0, label="commanded (both)")
    ax[1].set_ylabel("drive [V]")
    ax[1].set_xlabel("time [s]")
    ax[1].set_xlim(4, 8)
    ax[1].legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    return fig

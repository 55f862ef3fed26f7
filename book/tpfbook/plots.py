"""Figure styling shared by the chapters: the chapter computes the curves, these functions draw them."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

__all__ = ["bode", "mark_frequencies", "time_traces"]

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

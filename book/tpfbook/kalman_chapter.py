"""Helpers of the Kalman chapter (07_kalman): scores, tables, glue and figures.

The chapter computes every number it shows; these functions only score the
replayed estimators, lay the numbers out as :class:`tpfbook.show.Table` and
draw the figures.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from tpfbook.estimation import low_drive_mask, nis_bounds, readings_of_run
from tpfbook.show import Table

__all__ = ["rms", "score", "pooled", "glue_all", "legend_above", "rms_table", "score_table", "seeds_table",
           "nis_row", "frequency_table", "plot_listen", "plot_step", "plot_estimates", "plot_ambient",
           "plot_nis", "plot_tracking"]

#: how the chapter names the estimators in its figures and tables
LABELS = {"model": "eq. (7)", "kf": "one-node KF", "ekf": "two-node EKF", "ekf-no-ref": "EKF without beta"}


def rms(x) -> float:
    """Root mean square of ``x``."""
    return float(np.sqrt(np.mean(np.square(x))))


def score(result, traces: Mapping[str, Any], bridge, v_min: float) -> dict[str, dict[str, np.ndarray]]:
    """Errors against the true fibre rise over the scored window (``"all"``) and its low-drive part
    (``"low"``), and the NIS over the window, per estimator trace."""
    win = result.scored_mask()
    low = win & low_drive_mask(readings_of_run(result, bridge, v_min)[1], v_min)
    return {k: {"all": tr.estimate_K[win] - result.dT_true_K[win],
                "low": tr.estimate_K[low] - result.dT_true_K[low], "nis": tr.nis[win]}
            for k, tr in traces.items()}


def pooled(scores: Mapping[float, Mapping[str, Any]], kind: str) -> tuple[float, float]:
    """RMS of ``kind``'s ``"all"`` and ``"low"`` errors pooled over the frequencies of ``scores``."""
    return tuple(rms(np.concatenate([s[kind][w] for s in scores.values()])) for w in ("all", "low"))


def glue_all(**values: Any) -> None:
    """``myst_nb.glue`` each value under its keyword, without display."""
    from myst_nb import glue

    for name, value in values.items():
        glue(name, value, display=False)


def legend_above(ax, ncol: int = 4, **kw) -> None:
    """A legend in one row above ``ax``, where it covers no data."""
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=ncol, fontsize=8, frameon=False, **kw)


# --------------------------------------------------------------------------- tables
def rms_table(scores, est_rms: Mapping[str, tuple[float, float]], caption: str) -> Table:
    """Estimation RMS per frequency (all, low drive) and pooled, one row per estimator."""
    cols = [f"{f} Hz {w}" for f in scores for w in ("all", "low")]
    rows = [(k, *(rms(scores[f][k][w]) for f in scores for w in ("all", "low")), *est_rms[k])
            for k in est_rms]
    return Table(["", *cols, "pooled all", "pooled low"], rows, formats=[""] + [".2f"] * (len(cols) + 2),
                 caption=caption)


def score_table(scores: Mapping[str, Mapping[str, np.ndarray]], caption: str, nis: bool = False) -> Table:
    """RMS over the scored window and its low-drive part, and optionally the mean NIS, per estimator."""
    rows = []
    for k, sc in scores.items():
        row = [k, rms(sc["all"]), rms(sc["low"])]
        if nis:
            x = sc["nis"][np.isfinite(sc["nis"])]
            row.append(float(x.mean()) if x.size else None)
        rows.append(row)
    header = ["", "all [K]", "low drive [K]"] + (["mean NIS"] if nis else [])
    return Table(header, rows, formats=["", ".2f", ".2f"] + ([".2f"] if nis else []), caption=caption)


def seeds_table(across: Mapping[str, Mapping[str, Any]], seeds: Sequence[int]) -> Table:
    """The band's coverage across seeds with the design's noise and with the median rule alone."""
    d, a = across["design"], across["alone"]
    rows = []
    for f, c in d["per_frequency"].items():
        b = a["per_frequency"][f]
        rms_d = float(np.mean(d["rms_deg"][f]))
        rows.append((f"{f:.2f} Hz ({c['n']} runs)", c["mean"], c["min"], b["mean"], b["min"],
                     float(np.mean(d["mean_error_K"][f])), rms_d, rms_d - float(np.mean(a["rms_deg"][f]))))
    header = ["", "coverage: mean", "lowest", "rule alone: mean", "lowest", "mean error [K]",
              "RMS [deg]", "RMS change [deg]"]
    return Table(header, rows, formats=["", ".2f", ".2f", ".2f", ".2f", "+.2f", ".3f", "+.3f"],
                 caption=f"seeds {seeds[0]}-{seeds[-1]}: the design's fibre noise against the median rule alone")


def nis_row(name: str, arrays: Sequence[np.ndarray]) -> tuple[str, float, float, float, str]:
    """Mean NIS of the finite samples of ``arrays`` with its 95 % chi-square bounds."""
    x = np.concatenate(arrays)
    x = x[np.isfinite(x)]
    lo, hi = nis_bounds(x.size)
    mean = float(x.mean())
    return name, mean, lo, hi, "inside" if lo <= mean <= hi else "outside"


def frequency_table(title: str, rows: Mapping[str, Sequence[float]], frequencies: Sequence[float],
                    fmt: str = ".2f") -> Table:
    """One row per label, one column per frequency."""
    return Table([title, *(f"{f} Hz" for f in frequencies)], [(k, *v) for k, v in rows.items()],
                 formats=[""] + [fmt] * len(frequencies))


# --------------------------------------------------------------------------- figures
def _window(ax, result) -> None:
    ax.axvspan(*result.rms_window_s, color="0.93", zorder=0, label="scored window")


def plot_listen(r, raw_rise: np.ndarray):
    """fig-kalman-listen: eq. (7), the bridge and the rig's two bodies over one tracking run."""
    import matplotlib.pyplot as plt

    wire = r.wire_true_C - r.wire_true_C[0]
    fig, ax = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    ax[0].plot(r.time_s, raw_rise, ".", ms=1, color="0.6", label="winding, read by eq. (14)")
    ax[0].plot(r.time_s, wire, "C3", lw=1, label="winding, true")
    ax[0].plot(r.time_s, r.dT_true_K, "k", lw=1.2, label="fibre, true")
    ax[0].plot(r.time_s, r.dT_est_K, "C1", lw=1.2, label="eq. (7) estimate")
    ax[0].set_ylim(-8, 45)
    ax[0].set_ylabel("rise [K]")
    legend_above(ax[0], markerscale=8)
    ax[1].plot(r.time_s, r.dT_est_K - r.dT_true_K, "C1", lw=1, label="eq. (7) - true fibre")
    ax[1].plot(r.time_s, wire - r.dT_true_K, "C3", lw=1, label="true winding - true fibre")
    ax[1].axhline(0, color="k", lw=0.5)
    ax[1].set_ylabel("difference [K]")
    ax[1].set_xlabel("time [s]")
    legend_above(ax[1], ncol=2)
    fig.tight_layout()
    return fig


def plot_step(time_s: np.ndarray, measured: np.ndarray, wire: np.ndarray, fibre: np.ndarray):
    """fig-kalman-step: the start and end of the 4 V step, bridge against the two-node model."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
    for a, (t0, t1), title in zip(ax, ((4.8, 7.0), (39.8, 42.0)), ("4 V step: heating", "... and cooling")):
        sel = (time_s >= t0) & (time_s <= t1)
        a.plot(time_s[sel], measured[sel], ".", ms=3, color="0.5", label="winding, bridge")
        a.plot(time_s[sel], wire[sel], "C3", label="winding, two-node model")
        a.plot(time_s[sel], fibre[sel], "k", label="fibre, two-node model")
        a.set_xlabel("time [s]")
        a.set_title(title)
    ax[0].set_ylabel("rise [K]")
    ax[0].legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_estimates(runs: Mapping[float, Any], traces: Mapping[float, Mapping[str, Any]]):
    """fig-kalman-estimates: estimation errors with the two-node filter's 2-sigma band."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(10, 6.8))
    for ax, (f, r) in zip(axes, runs.items()):
        tr, t = traces[f], r.time_s
        band = 2 * tr["ekf"].sigma_K
        ax.fill_between(t, -band, band, color="C2", alpha=0.25, lw=0, label="EKF $\\pm 2\\sigma$")
        for k, c, lw in (("model", "C1", 1), ("kf", "C0", 0.8), ("ekf", "C2", 1)):
            ax.plot(t, tr[k].estimate_K - r.dT_true_K, c, lw=lw, label=LABELS[k])
        ax.axhline(0, color="k", lw=0.5)
        ax.set_ylim(-2, 2)
        _window(ax, r)
        ax.set_ylabel("estimate - true fibre [K]")
        ax.set_title(f"{f} Hz", fontsize=10)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=5, fontsize=8, frameon=False)
    axes[1].set_xlabel("time [s]")
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    return fig


def plot_ambient(r, traces: Mapping[str, Any], t_step: float):
    """fig-kalman-ambient: the estimates after the chamber's step, and the EKF's reference error."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 1, figsize=(10, 6.2), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    t = r.time_s
    ax[0].plot(t, r.dT_true_K, "k", lw=1.2, label="true fibre")
    for k, c in (("model", "C1"), ("ekf", "C2"), ("ekf-no-ref", "C4")):
        ax[0].plot(t, traces[k].estimate_K, c, lw=1, label=LABELS[k].replace("beta", "$\\beta$"))
    ax[1].plot(t, traces["ekf"].history["reference"], "C2", label="EKF's reference error $\\beta$")
    for a in ax:
        a.axvline(t_step, color="0.5", ls=":", label="chamber 25 -> 30 °C")
    ax[0].set_ylabel("rise [K]")
    legend_above(ax[0], ncol=5)
    ax[1].set_ylabel("reference error $\\beta$ [K]")
    ax[1].set_xlabel("time [s]")
    ax[1].legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    return fig


def plot_nis(curves: Sequence[tuple[str, Any, Any, str]], window: int):
    """fig-kalman-nis: the NIS averaged over ``window`` samples, with its 95 % bounds."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 3.9))
    ones = np.ones(window)
    for label, tr, r, c in curves:
        x = np.where(np.isfinite(tr.nis), tr.nis, 0.0)
        cnt = np.convolve(np.isfinite(tr.nis).astype(float), ones, "same")
        avg = np.where(cnt > window / 2, np.convolve(x, ones, "same") / np.maximum(cnt, 1), np.nan)
        ax.semilogy(r.time_s, avg, c, lw=1, label=label)
    lo, hi = nis_bounds(window)
    ax.axhspan(lo, hi, color="0.85", zorder=0, label=f"95 % bounds for {window} samples")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"NIS, {window}-sample mean")
    legend_above(ax)
    fig.tight_layout()
    return fig


def plot_tracking(runs: Mapping[float, Any], k_runs: Mapping[float, Any]):
    """fig-kalman-tracking: angle errors with eq. (7) and with the two-node filter's estimate."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(10, 6.8))
    for a, f in zip(axes, runs):
        for r, c, lab in ((runs[f], "C1", "proposed (eq. 7)"), (k_runs[f], "C2", "proposed with the EKF")):
            a.plot(r.time_s, r.angle_deg - r.theta_d_deg, c, lw=1, label=f"{lab}: RMS {r.rms():.3f} deg")
        _window(a, runs[f])
        a.axhline(0, color="k", lw=0.5)
        a.set_ylabel("angle error [deg]")
        legend_above(a, ncol=3, title=f"{f} Hz", title_fontsize=9)
    axes[1].set_xlabel("time [s]")
    fig.tight_layout()
    return fig

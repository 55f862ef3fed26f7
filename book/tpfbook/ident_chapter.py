"""Figures and tables of the identification chapter and of the virtual-rig appendix.

The chapters compute; these functions draw the figures and lay out the tables
(:class:`tpfbook.show.Table`) so that each notebook cell stays short.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from tpf.paper import STEP_OFF_S, STEP_ON_S, TABLE_I_VOLTAGES_V
from tpfbook.show import Table

__all__ = ["COLOURS", "time_constant_s", "plot_trials", "step_rise_table", "plot_bias", "bias_table",
           "plot_residuals", "plot_valley", "plot_one_two_node", "node_table", "surface_points",
           "plot_surface", "surface_table", "loss_table", "holdout_table"]

#: One colour per Table I voltage, shared by the chapter's figures.
COLOURS = {v: f"C{i}" for i, v in enumerate(TABLE_I_VOLTAGES_V)}
_TRIAL_STYLES = {1: "-", 2: "--", 3: ":"}


def time_constant_s(b1: float, dt_s: float = 0.01) -> float:
    """The thermal time constant ``-dt / ln b1`` of eq. (7) [s]."""
    return -dt_s / math.log(b1)


def _shade_step(axes) -> None:
    for a in axes:
        a.axvspan(STEP_ON_S, STEP_OFF_S, color="0.95", zorder=0)


def plot_trials(trials: Sequence, prepared: Sequence) -> None:
    """The fifteen step trials: camera, encoder, bridge output and resistance by eq. (14)."""
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    fig, ax = plt.subplots(4, 1, figsize=(9, 11), sharex=True)
    for trial, p in zip(trials, prepared):
        kw = dict(color=COLOURS[trial.v_ref], ls=_TRIAL_STYLES[trial.trial], lw=0.9)
        for a, y in zip(ax, (trial.temperature_C, trial.angle_deg, trial.v_out_V, p.R)):
            a.plot(trial.time_s, y, **kw)
    volts = [Line2D([], [], color=c, label=f"{v} V") for v, c in COLOURS.items()]
    styles = [Line2D([], [], color="k", ls=s, lw=0.9, label=f"trial {n}") for n, s in _TRIAL_STYLES.items()]
    ax[0].legend(handles=volts, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax[1].legend(handles=styles, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    labels = ("camera [°C]", "encoder angle [deg]", "bridge output $V_{out}$ [V]", "R by eq. (14) [ohm]")
    for a, label in zip(ax, labels):
        a.set_ylabel(label)
    ax[3].set_xlabel("time [s]")
    _shade_step(ax)
    fig.tight_layout()
    plt.show()


def step_rise_table(prepared: Sequence, dt_s: float) -> Table:
    """The camera's rise and the angle at the end of the step, mean of the trials of each voltage."""
    k = int(round(STEP_OFF_S / dt_s))
    rows = []
    for v in TABLE_I_VOLTAGES_V:
        ps = [p for p in prepared if p.v_ref == v]
        rows.append((v, np.mean([p.dT[k] for p in ps]), np.mean([math.degrees(p.theta[k]) for p in ps])))
    return Table(["V_ref [V]", "camera rise at 40 s [K]", "angle at 40 s [deg]"], rows,
                 formats=[".1f", ".2f", ".2f"], caption="mean of the three trials of each voltage")


def bias_table(bias: Sequence) -> Table:
    """Time constants and simulation errors of both fits against the added noise."""
    rows = [(b.noise_K, time_constant_s(b.equation_error.b1), time_constant_s(b.output_error.b1),
             b.equation_error_sim_rmse_K, b.output_error_sim_rmse_K) for b in bias]
    return Table(["noise [K]", "tau, equation error [s]", "tau, output error [s]",
                  "sim. error, equation [K]", "sim. error, output [K]"], rows,
                 formats=[".2f", ".3f", ".3f", ".3f", ".4f"])


def plot_bias(bias: Sequence, tau_true_s: float) -> None:
    """The identified time constant against the noise, on a symmetric-log axis from zero."""
    import matplotlib.pyplot as plt

    noise = [b.noise_K for b in bias]
    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    for key, marker, label in (("equation_error", "o-", "equation error"), ("output_error", "s-", "output error")):
        ax.plot(noise, [time_constant_s(getattr(b, key).b1) for b in bias], marker, label=label)
    ax.axhline(tau_true_s, color="k", ls=":", lw=1, label="truth")
    ax.set_xscale("symlog", linthresh=0.01)
    ax.set_xlim(0, 1.1 * max(noise))
    ax.set_xticks(noise, [f"{x:g}" for x in noise])
    ax.xaxis.set_minor_locator(plt.NullLocator())
    ax.set_xlabel("noise added to the temperature [K]")
    ax.set_ylabel("identified time constant [s]")
    ax.legend()
    plt.show()


def plot_residuals(held: Sequence, smooth_s: float = 0.2) -> None:
    """Residuals of the held-out trials: temperature (raw in grey, its ``smooth_s`` mean in colour), angle."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for s in held:
        ax[0].plot(s.time_s, s.temperature_residual_K, color="0.82", lw=0.4, zorder=1)
    for s in sorted(held, key=lambda s: -s.v_ref):
        n = max(int(round(smooth_s / (s.time_s[1] - s.time_s[0]))), 1)
        mean = np.convolve(s.temperature_residual_K, np.ones(n) / n, mode="same")
        ax[0].plot(s.time_s, mean, color=COLOURS[s.v_ref], lw=1.0, label=f"{s.v_ref} V", zorder=3)
        ax[1].plot(s.time_s, s.angle_residual_deg, color=COLOURS[s.v_ref], lw=1.0)
    handles, labels = ax[0].get_legend_handles_labels()
    ax[0].legend(handles[::-1], labels[::-1], ncol=5, fontsize=8, loc="lower center",
                 bbox_to_anchor=(0.5, 1.0), frameon=False)
    ax[0].set_ylabel("camera - model [K]")
    ax[1].set_ylabel("encoder - model [deg]")
    ax[1].set_xlabel("time [s]")
    for a in ax:
        a.axhline(0, color="k", lw=0.5, zorder=2)
    _shade_step(ax)
    fig.tight_layout()
    plt.show()


def plot_valley(prof: Mapping[str, np.ndarray], rho: float) -> None:
    """The refitted ``b2`` and the RMSE increase along the ``b1`` profile."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 3.4))
    ax[0].plot(prof["b1"], prof["coefficients"][:, 0], "o-")
    ax[0].set_ylabel("refitted $b_2$ [K/ohm]")
    ax[0].set_title(f"the valley: $b_1 + \\rho b_2$ fixed, $\\rho$ = {rho:.3g} ohm/K")
    ax[1].plot(prof["b1"], 1e3 * (prof["rmse_K"] - prof["rmse_K"].min()), "o-")
    ax[1].set_ylabel("RMSE increase [mK]")
    ax[1].set_title("cost along the valley (grid: +/- 8 std. errors)")
    for a in ax:
        a.set_xlabel("$b_1$ (held)")
        a.xaxis.set_major_locator(plt.MaxNLocator(4))
    fig.tight_layout()
    plt.show()


def plot_one_two_node(nc) -> None:
    """The model's estimate against the camera and the rig's true winding and fibre, with two close-ups."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(13, 3.8), gridspec_kw={"width_ratios": [2, 1, 1]})
    traces = (("camera_K", dict(color="0.6", lw=0.6), "camera"), ("wire_K", dict(color="C3"), "true winding"),
              ("fibre_K", dict(color="C2"), "true fibre"), ("estimate_K", dict(color="C0", ls="--"), "model estimate"))
    for a, (t0, t1) in zip(ax, [(0, 70), (4.5, 9), (39.5, 44)]):
        m = (nc.time_s >= t0) & (nc.time_s <= t1)
        for key, kw, label in traces:
            a.plot(nc.time_s[m], getattr(nc, key)[m], label=label, **kw)
        a.set_xlabel("time [s]")
    ax[0].set_ylabel("rise above the start [K]")
    ax[0].legend(fontsize=8)
    ax[1].set_title("heating begins")
    ax[2].set_title("cooling begins")
    fig.tight_layout()
    plt.show()


def node_table(nc) -> Table:
    """RMS differences between the model's estimate, the camera and the rig's true temperatures."""
    pairs = (("model estimate", "camera", "estimate_K", "camera_K"),
             ("model estimate", "true winding", "estimate_K", "wire_K"),
             ("model estimate", "true fibre", "estimate_K", "fibre_K"),
             ("true winding", "true fibre", "wire_K", "fibre_K"))
    rows = [(a, b, nc.rms(x, y), float(np.max(np.abs(getattr(nc, x) - getattr(nc, y)))))
            for a, b, x, y in pairs]
    angle = float(np.sqrt(np.mean((nc.angle_model_deg - nc.angle_deg) ** 2)))
    rows.append(("eq. (1) on the estimate [deg]", "encoder [deg]", angle, float("nan")))
    return Table(["", "against", "RMS [K]", "largest gap [K]"], rows, formats=["", "", ".3f", ".2f"])


def surface_points(surf: Mapping[str, Any], r2: float) -> tuple[list[dict], np.ndarray]:
    """The stored calibration points of one ``R2``, by air speed, and their air speeds [m/s]."""
    pts = sorted((p for p in surf["points"] if p["values"]["R2_ohm"] == r2),
                 key=lambda p: p["values"]["chamber_air_speed_m_per_s"])
    return pts, np.array([p["values"]["chamber_air_speed_m_per_s"] for p in pts])


def _r2_values(surf: Mapping[str, Any]) -> list[float]:
    return sorted({p["values"]["R2_ohm"] for p in surf["points"]})


def plot_surface(surf: Mapping[str, Any], calibrated_m_per_s: float = 0.5, peak_deg: float = 16.0) -> None:
    """Cost, feedback-only RMS errors and steady angle at V_max over the stored calibration surface."""
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    fig, ax = plt.subplots(1, 3, figsize=(13, 3.8))
    freqs = (("0.03", "-"), ("0.06", "--"))
    for i, r2 in enumerate(_r2_values(surf)):
        pts, v = surface_points(surf, r2)
        cost, hold = np.array([p["cost"] for p in pts]), np.array([p["holds_peak"] for p in pts])
        ax[0].semilogy(v, cost, "-", color=f"C{i}", label=f"R2 = {r2} ohm")
        ax[0].semilogy(v[hold], cost[hold], "o", color=f"C{i}")
        ax[0].semilogy(v[~hold], cost[~hold], "x", color=f"C{i}")
        for f, ls in freqs:
            ax[1].plot(v, [p["feedback_rms_deg"][f] for p in pts], ls, color=f"C{i}")
        ax[2].plot(v, [p["steady_angle_at_vmax_deg"] for p in pts], "-o", color=f"C{i}", ms=3)
    for f, ls in freqs:
        ax[1].axhline(surf["targets_deg"][f], color="k", ls=ls, lw=0.8)
    ax[2].axhline(peak_deg, color="k", lw=0.8)
    ax[0].set_title(f"cost (o: holds the {peak_deg:g} deg peak, x: does not)")
    ax[1].set_title("feedback-only RMS (black: paper)")
    ax[2].set_title(f"steady angle at V_max (black: {peak_deg:g} deg)")
    for a in ax:
        a.set_xlabel("chamber air speed [m/s]")
        a.axvline(calibrated_m_per_s, color="0.6", lw=0.8, ls=":")
    ax[0].legend(fontsize=8)
    ax[1].legend(handles=[Line2D([], [], color="0.3", ls=ls, label=f"{f} Hz") for f, ls in freqs], fontsize=8)
    ax[1].set_ylabel("RMS error [deg]")
    ax[2].set_ylabel("angle [deg]")
    fig.tight_layout()
    plt.show()


def surface_table(surf: Mapping[str, Any]) -> Table:
    """Per ``R2`` the least cost over the whole grid and the least among the rigs that hold the peak."""
    rows = []
    for r2 in _r2_values(surf):
        pts, _ = surface_points(surf, r2)
        a = min(pts, key=lambda p: p["cost"])
        ok = [p for p in pts if p["holds_peak"]]
        b = min(ok, key=lambda p: p["cost"]) if ok else None
        rows.append((r2, a["values"]["chamber_air_speed_m_per_s"], a["cost"], a["holds_peak"],
                     b and b["values"]["chamber_air_speed_m_per_s"], b and b["cost"]))
    return Table(["R2 [ohm]", "least cost at [m/s]", "cost", "holds the peak",
                  "least holding the peak at [m/s]", "its cost"], rows,
                 formats=[".1f", ".2f", ".4f", "", ".2f", ".4f"])


def loss_table(lb) -> Table:
    """The steady heat-loss budget by path [mW] and as a share of the Joule power."""
    rows = [(name, 1e3 * w, 100 * w / lb.joule_W) for name, w in lb.paths.items()]
    rows.append(("sum of losses", 1e3 * lb.total_loss_W, 100 * lb.total_loss_W / lb.joule_W))
    return Table(["path", "heat flow [mW]", "share of the Joule power [%]"], rows,
                 formats=["", ".2f", ".1f"])


def holdout_table(hv: Mapping[str, Any], full) -> Table:
    """Errors of the hold-out fit on its training and test trials, beside the fit on all trials.

    ``hv`` is :func:`tpfbook.identification.holdout_validation`'s result, ``full`` the fit on all trials.
    """
    cases = (("training fit, on its trials", hv["train"], hv["thermal"]),
             ("training fit, on the held-out trials", hv["test"], hv["thermal"]),
             ("fit on all trials, on all trials", full.fit, full.thermal))
    rows = [(name, len(q.per_trial), q.temperature_rmse_K, q.angle_rmse_deg, q.angle_from_camera_rmse_deg,
             th.b2) for name, q, th in cases]
    return Table(["", "trials", "temperature RMSE [K]", "angle RMSE, whole chain [deg]",
                  "angle RMSE, from camera [deg]", "its b2 [K/ohm]"], rows,
                 formats=["", "", ".4f", ".4f", ".4f", ".3e"])

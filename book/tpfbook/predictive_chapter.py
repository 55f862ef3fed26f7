"""Figures and tables of chapter 10 (preview and model-predictive control): the chapter computes, these draw."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from tpf.models import simulate_angle
from tpf.paper import STEP_OFF_S, TRAJECTORY_START_S

__all__ = ["settled_gains", "softening_figure", "per_voltage_rmse", "run_figure", "split_error",
           "split_figure", "compute_figure", "monte_carlo_figure", "rms", "sweep_figure"]


def rms(x: np.ndarray) -> float:
    """Root mean square of ``x``."""
    return float(np.sqrt(np.mean(np.asarray(x) ** 2)))


def settled_gains(trials) -> tuple[np.ndarray, np.ndarray]:
    """Each step record's settled rise [K] and angle [deg]: means over the last 5 s of the heating phase."""
    rises, angles = [], []
    for p in trials:
        late = (p.time_s > STEP_OFF_S - 5.0) & (p.time_s <= STEP_OFF_S - 0.1)
        rises.append(p.dT[late].mean())
        angles.append(np.degrees(p.theta[late]).mean())
    return np.array(rises), np.array(angles)


def softening_figure(ident):
    """Static gain against rise (records, eq. (1), softening spring) and the camera-to-angle residuals."""
    import matplotlib.pyplot as plt

    an, soft = ident.angle, ident.angle_softening
    fig, axes = plt.subplots(1, 2, figsize=(12, 3.8))
    rises, angles = settled_gains(ident.trials)
    x = np.linspace(0.0, 1.05 * rises.max(), 100)
    axes[0].plot(rises, angles / rises, "ko", ms=4, label="records: settled angle / rise")
    axes[0].plot(x, np.full_like(x, np.degrees(an.gain_rad_per_K)), "C0", label="eq. (1), the paper's")
    axes[0].plot(x, np.degrees(soft.gain_rad_per_K) / soft.stiffness_factor(x), "C3",
                 label="eq. (1), softening spring")
    axes[0].set_xlabel("temperature rise (camera) [K]")
    axes[0].set_ylabel("static gain [deg/K]")
    axes[0].legend(fontsize=8)
    for model, colour, label in ((an, "C0", "paper's eq. (1)"), (soft, "C3", "softening spring")):
        res = np.concatenate([np.degrees(simulate_angle(model, p.dT, p.dt) - p.theta) for p in ident.trials])
        t = np.arange(res.size) * ident.trials[0].dt
        axes[1].plot(t, res, color=colour, lw=0.5, label=f"{label}: RMSE {rms(res):.3f} deg")
    axes[1].set_xlabel("time, the 15 records one after another [s]")
    axes[1].set_ylabel("model - encoder [deg]")
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    return fig


def per_voltage_rmse(ident) -> list[tuple[float, float, float]]:
    """Rows ``(voltage, eq. (1) RMSE, softening RMSE)``: mean camera-to-angle RMSE [deg] per Table I voltage."""
    rows = []
    for v in sorted({p.v_ref for p in ident.trials}, reverse=True):
        names = [p.name for p in ident.trials if p.v_ref == v]
        rows.append((v, *(np.mean([fit.per_trial[n]["angle_from_camera_rmse_deg"] for n in names])
                          for fit in (ident.fit, ident.fit_softening))))
    return rows


def run_figure(res, bound):
    """A run's three panels (:meth:`tpf.RunResult.plot`) with the bound's optimal squared drive beneath the input."""
    fig = res.plot()
    fig.axes[0].set_title("")  # the caption names the run
    v_opt, _ = bound.sample_commands(res.time_s, res.time_s[1] - res.time_s[0],
                                     phase_origin_s=TRAJECTORY_START_S)
    ax = fig.axes[2]
    ax.plot(res.time_s, v_opt**2, color="0.6", lw=2.4, zorder=1, label="bound's optimal $V^2$")
    v2 = res.v_max_V**2
    ax.set_ylim(-0.08 * v2, 1.12 * v2)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8, frameon=False)
    fig.tight_layout()
    return fig


def split_error(res, model, dt_s: float = 0.01):
    """The MPC's angle error split into plan, estimate and angle model (eq-split), over the scored window.

    Returns ``(parts, time_s, total)``: ``parts`` maps each name to its error [deg].
    """
    theta = lambda dT: np.degrees(simulate_angle(model, dT, dt_s))  # eq. (1) as identified and planned
    m = res.scored_mask()
    th_est, th_true = theta(res.dT_est_K), theta(res.dT_true_K)
    parts = {"plan": th_est - res.theta_d_deg, "estimate": -(th_est - th_true),
             "angle model": res.angle_true_deg - th_true}
    return {k: v[m] for k, v in parts.items()}, res.time_s[m], (res.angle_true_deg - res.theta_d_deg)[m]


def split_figure(splits: Mapping[float, tuple]):
    """One panel per frequency: the total error, its three parts and their model-chain sum ``both``."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(splits), 1, figsize=(9, 2.7 * len(splits)))
    for ax, (f, (parts, t, total)) in zip(np.atleast_1d(axes), splits.items()):
        ax.plot(t, total, "k", lw=1.0, label="total (true angle)")
        for k, v in parts.items():
            ax.plot(t, v, lw=0.8, label=k)
        ax.plot(t, parts["estimate"] + parts["angle model"], color="C4", lw=0.8, ls="--", label="both")
        ax.text(0.01, 0.95, f"{f:g} Hz", transform=ax.transAxes, va="top", fontsize=9)
        ax.set_ylabel("angle error [deg]")
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8, frameon=False)
    axes[-1].set_xlabel("time [s]")
    fig.tight_layout()
    return fig


def compute_figure(steps: Mapping[str, Sequence[float]], budget_s: float):
    """Step histograms of each controller's compute per sample (log axis), with the budget."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 3.5))
    bins = np.logspace(-7, -1.5, 80)
    for name, t in steps.items():
        ax.hist(t, bins=bins, histtype="step", label=f"{name}: p99 {1e3 * np.percentile(t, 99):.3f} ms")
    ax.axvline(budget_s, color="k", ls=":", label="budget: half the sample")
    ax.set_xscale("log")
    ax.set_xlabel("compute per sample [s]")
    ax.set_ylabel("samples")
    ax.legend(fontsize=8)
    return fig


def monte_carlo_figure(mc, names: Sequence[str], own_name: str):
    """Histograms of the RMS error; RMS against the angle gain; calibrated against own models."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 3.8))
    for name in names:
        axes[0].hist(mc.rms_deg[name][:, 0], bins=30, histtype="step", label=name)
    axes[0].set_xlabel("RMS at 0.06 Hz [deg]")
    axes[0].set_ylabel("rigs")
    for name in ("mpc", own_name):
        axes[1].scatter(mc.gain_factor, mc.rms_deg[name][:, 0], s=6, label=name)
    axes[1].set_xlabel("rig's angle gain / calibrated rig's")
    axes[1].set_ylabel("RMS [deg]")
    own, cal = mc.rms_deg[own_name][:, 0], mc.rms_deg["mpc"][:, 0]
    axes[2].scatter(own, cal, s=6, color="C2", label="one rig")
    lim = [0, 1.05 * max(own.max(), cal.max())]
    axes[2].plot(lim, lim, "k:", lw=0.8, label="equal")
    axes[2].set_xlabel("MPC on the rig's own models [deg]")
    axes[2].set_ylabel("MPC on the calibrated\nrig's models [deg]")
    for ax in axes:
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def sweep_figure(frequency_Hz: Sequence[float], ratio: Mapping[str, np.ndarray], goal_ratio: np.ndarray):
    """Every controller's RMS over the bound against frequency (log scale), with the goal's ratio dashed."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4))
    for name, r in ratio.items():
        ax.plot(frequency_Hz, r, marker="o", lw=1, label=name)
    ax.plot(frequency_Hz, goal_ratio, "k--", label="goal: 1.1 bound + 0.05 deg")
    ax.set_yscale("log")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("RMS / bound")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8, frameon=False)
    fig.tight_layout()
    return fig

"""Helpers of chapter 4 (the virtual rig): the convection relations it plots and its figures.

The chapter computes what it shows; these functions hold the textbook relations behind
the convection figure and draw the chapter's figures, so that its cells stay short.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np

from tpf import RigParams
from tpf.rig import physics

from .batchtools import air_conductivity, air_kinematic_viscosity, churchill_bernstein_nu, churchill_chu_h

__all__ = ["convection_coefficients", "flow_numbers", "plot_joule", "plot_convection", "plot_steady_angle",
           "plot_steps", "plot_bridge", "plot_sensing_noise", "plot_free_cooling"]


def convection_coefficients(params: RigParams, surface_C: np.ndarray) -> dict[str, np.ndarray]:
    """Heat-transfer coefficients of the wound fibre [W/(m^2 K)] at each surface temperature.

    Returns natural convection (Churchill-Chu), forced convection in the chamber's draught
    (Churchill-Bernstein, air properties at the film temperature), the mixed coefficient the
    rig uses, and radiation written as an equivalent coefficient, keyed by those names.
    """
    D, Ta, u = params.active.outer_diameter_m, params.ambient_C, params.chamber_air_speed_m_per_s
    film = 0.5 * (np.asarray(surface_C) + Ta)
    return {
        "natural": np.array([churchill_chu_h(t, Ta, D) for t in surface_C]),
        "forced": np.array([churchill_bernstein_nu(u * D / air_kinematic_viscosity(f))
                            * air_conductivity(f) / D for f in film]),
        "mixed": np.array([physics.mixed_convection_h(t, Ta, D, u) for t in surface_C]),
        "radiation": np.array([physics.radiative_flux(t, Ta, params.active.emissivity) / (t - Ta)
                               for t in surface_C]),
    }


def flow_numbers(params: RigParams, surface_C: float) -> tuple[float, float]:
    """Rayleigh and Reynolds numbers of the air around the fibre at a surface temperature."""
    D, Ta, u = params.active.outer_diameter_m, params.ambient_C, params.chamber_air_speed_m_per_s
    film_K = 0.5 * (surface_C + Ta) + physics.KELVIN
    nu = air_kinematic_viscosity(film_K - physics.KELVIN)
    ra = physics.GRAVITY * (surface_C - Ta) / film_K * D**3 * physics.AIR_PRANDTL / nu**2
    return ra, u * D / nu


def plot_joule(v: np.ndarray, power_W: Mapping[float, np.ndarray], T_C: np.ndarray, R_ohm: np.ndarray) -> None:
    """Heater power against the drive for each ``R2`` (left) and copper resistance against temperature."""
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    for r2, p in power_W.items():
        ax[0].plot(v, 1e3 * p, label=f"$R_2$ = {r2} Ω")
    ax[0].set_xlabel("drive $V_{in}$ [V]"); ax[0].set_ylabel("heater power [mW]"); ax[0].legend()
    ax[0].set_title("Joule power at 25 °C")
    ax[1].plot(T_C, R_ohm)
    ax[1].set_xlabel("winding temperature [°C]"); ax[1].set_ylabel("R [Ω]")
    ax[1].set_title("copper resistance")
    fig.tight_layout()


def plot_convection(Ts: np.ndarray, h: Mapping[str, np.ndarray], air_speed: float) -> None:
    """The coefficients of :func:`convection_coefficients` against the surface temperature."""
    fig, ax = plt.subplots(figsize=(7, 3.8))
    ax.plot(Ts, h["natural"], label="natural (Churchill-Chu)")
    ax.plot(Ts, h["forced"], label=f"forced, {air_speed} m/s (Churchill-Bernstein)")
    ax.plot(Ts, h["mixed"], "k", lw=2, label="mixed, used by the rig")
    ax.plot(Ts, h["radiation"], "--", label="radiation, as an equivalent coefficient")
    ax.set_xlabel("surface temperature [°C]"); ax.set_ylabel("h [W/(m$^2$ K)]")
    ax.set_ylim(0, None); ax.legend(fontsize=8)


def plot_steady_angle(drives: np.ndarray, angle: np.ndarray, rise_K: np.ndarray, gain_deg_per_K: float) -> None:
    """Steady angle against the drive (left) and against the fibre's rise, with a constant stiffness."""
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    ax[0].plot(drives, angle, "o-")
    ax[0].axhline(16, color="k", ls=":", lw=1); ax[0].axvline(4.0, color="0.5", ls=":", lw=1)
    ax[0].set_xlabel("constant drive [V]"); ax[0].set_ylabel("steady angle [deg]")
    ax[0].set_title("the 16 deg peak and V_max (dotted)")
    ax[1].plot(rise_K, angle, "o-", label="rig (softening)")
    ax[1].plot(rise_K, gain_deg_per_K * rise_K, "--", label="constant stiffness")
    ax[1].set_xlabel("fibre temperature rise [K]"); ax[1].set_ylabel("steady angle [deg]"); ax[1].legend()
    fig.tight_layout()


def plot_steps(records: Mapping[float, object]) -> None:
    """Step experiments: true temperatures and camera, the winding's lead, the angle (one time axis)."""
    fig, ax = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for v_ref, rec in records.items():
        line, = ax[0].plot(rec.time_s, rec.true_wire_C, lw=1.4, label=f"{v_ref} V: winding")
        c = line.get_color()
        ax[0].plot(rec.time_s, rec.true_fibre_C, "--", color=c, lw=1.2, label=f"{v_ref} V: fibre")
        ax[0].plot(rec.time_s, rec.temperature_C, color=c, lw=0.4, alpha=0.6)
        ax[1].plot(rec.time_s, rec.true_wire_C - rec.true_fibre_C, color=c)
        ax[2].plot(rec.time_s, rec.angle_deg, color=c)
    ax[0].set_ylabel("temperature [°C]"); ax[0].legend(fontsize=7, ncol=3)
    ax[0].set_title("true winding (solid), true fibre (dashed), camera (thin)")
    ax[1].set_ylabel("winding - fibre [K]")
    ax[2].set_ylabel("encoder angle [deg]"); ax[2].set_xlabel("time [s]")
    ax[2].set_xlim(0, max(rec.time_s[-1] for rec in records.values()))
    fig.tight_layout()


def plot_bridge(R_grid: np.ndarray, v_out: Mapping[float, np.ndarray], band_ohm: tuple[float, float]) -> None:
    """Bridge output against the resistance (left) and the same divided by the drive (right)."""
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    styles = iter(("-", "--", ":"))
    for ve, y in v_out.items():
        ls = next(styles)
        ax[0].plot(R_grid, y, ls, label=f"$V_e$ = {ve} V")
        ax[1].plot(R_grid, y / ve, ls, lw=2.5 if ls == "-" else 1.5, label=f"$V_e$ = {ve} V")
    for a in ax:
        a.axvspan(*band_ohm, color="0.9", label="25 to 150 °C")
        a.set_xlabel("heater resistance R [Ω]")
    ax[0].set_ylabel("$V_{out}$ [V]"); ax[0].legend(fontsize=8)
    ax[1].set_ylabel("$V_{out}/V_e$ [V/V]"); ax[1].set_title("divided by the drive: one curve")
    fig.tight_layout()


def plot_sensing_noise(sn) -> None:
    """Temperature-equivalent scatter (log-log, with its prediction) and bias of one reading."""
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    ax[0].loglog(sn.drive_V, sn.temperature_std_K, "o", label="measured on the rig")
    ax[0].loglog(sn.drive_V, sn.predicted_std_K, "-", label="noise / sensitivity")
    ax[0].set_xlabel("drive [V]"); ax[0].set_ylabel("temperature-equivalent noise [K]"); ax[0].legend()
    ax[1].semilogx(sn.drive_V, sn.temperature_bias_K, "o-")
    ax[1].axhline(0, color="k", lw=0.6)
    ax[1].set_xlabel("drive [V]"); ax[1].set_ylabel("temperature-equivalent bias [K]")
    fig.tight_layout()


def plot_free_cooling(cool, rate: np.ndarray, demand: Mapping[float, np.ndarray], angles: np.ndarray,
                      frequencies: Sequence[float] = (0.03, 0.06)) -> None:
    """Falling speed against the angle (left); the descent in periods (right).

    In periods the trajectory's descent is the same half cosine at every frequency, so it is
    drawn once, with free cooling on the time scale of each frequency.
    """
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    falling = cool.angle_deg < 15.9
    ax[0].plot(cool.angle_deg[falling], rate[falling], "k", lw=2, label="free cooling (V_min)")
    for f, d in demand.items():
        ax[0].plot(angles, d, label=f"trajectory demand, {f:.3f} Hz")
    ax[0].invert_xaxis(); ax[0].set_xlabel("angle on the way down [deg]")
    ax[0].set_ylabel("falling speed [deg/s]"); ax[0].legend(fontsize=8)
    phase = np.linspace(0, 0.5, 200)
    ax[1].plot(phase, 8 + 8 * np.cos(2 * np.pi * phase), "k", lw=2, label="trajectory (any frequency)")
    for f in frequencies:
        half = cool.time_s <= 0.5 / f
        ax[1].plot(cool.time_s[half] * f, cool.angle_deg[half], "--", label=f"free cooling, {f} Hz time scale")
    ax[1].set_xlabel("time [periods]"); ax[1].set_ylabel("angle [deg]"); ax[1].legend(fontsize=8)
    fig.tight_layout()

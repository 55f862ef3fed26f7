"""The paper's discussion (section V), measured on the simulated rig.

Section V.C, *effect of input saturation*, reports two observations and
leaves them "one of the future works to clarify ... theoretically":

1. "the square value of the input voltage seems to be proportional to the
   response speed": :func:`vmax_study` measures the speed of the response
   while the drive is saturated, open loop (the initial heating and turning
   rates when ``V_max`` is applied from rest) and closed loop (the 10-90 %
   rise time of the proposed controller's response to a step of the desired
   angle, during which eq. (13) holds the drive at ``V_max``), against
   ``V_max^2``;
2. "the limitation of the input voltage seems to be proportional to the
   maximum angular change during heating": the largest angle change under
   ``V_max``, after the heating half-period of the 0.06 Hz trajectory and in
   steady state, against ``V_max``.

Each is summarised by a power law ``y = a V_max^n`` fitted in log-log
(:class:`PowerFit`), so "proportional to V_max^2" reads ``n = 2`` and
"proportional to V_max" reads ``n = 1``; the tracking RMS at the paper's
frequencies is measured beside them.

Section V.B, *windup*: "the integral gain is set to be small enough not to
induce such a windup phenomenon ... the response performance is not
improved enough even if the integral gain is set to be high".
:func:`windup_study` runs both controllers with larger ``K_i`` (up to 10x),
with and without anti-windup (:class:`tpf.control.VariantController`:
conditional integration and back-calculation), and measures the RMS, the
phase lag and how far the integral runs away.

All runs are batched (:func:`tpf.tracking_batch`) on the simulated rig.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from tpf import (AngleModel, BatchedRig, BatchResult, ControllerConfig, ControllerSpec, ParameterError, RigParams,
                 RunResult, RunSpec, ThermalModel, tracking_batch)
from tpf.control import ANTI_WINDUP
from tpf.paper import TRAJECTORY_START_S
from tpfbook.batchtools import run_open_loop

__all__ = [
    "PowerFit",
    "fit_power_law",
    "LineFit",
    "fit_line",
    "rise_time_s",
    "VmaxStudy",
    "vmax_study",
    "WindupStudy",
    "windup_study",
    "DEFAULT_V_MAX",
    "DEFAULT_KI",
]

#: The V_max sweep: 3.0 to 5.0 V (the paper's 4.0 V in the middle).
DEFAULT_V_MAX: tuple[float, ...] = tuple(np.round(np.linspace(3.0, 5.0, 9), 3))
#: Integral gains of the windup study: the paper's 0.14, 3x and 10x.
DEFAULT_KI: tuple[float, ...] = (0.14, 0.42, 1.4)


# --------------------------------------------------------------------------- fits
@dataclass(frozen=True)
class PowerFit:
    """``y = a x^n`` fitted by least squares in ``log y`` against ``log x``.

    Attributes
    ----------
    a, n
        Prefactor and exponent.
    r2
        Coefficient of determination of the log-log fit.
    """

    a: float
    n: float
    r2: float

    def __call__(self, x):
        return self.a * np.asarray(x, dtype=float) ** self.n


def fit_power_law(x: Sequence[float], y: Sequence[float]) -> PowerFit:
    """Fit ``y = a x^n`` (all values positive)."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.shape != y.shape or x.size < 2 or not ((x > 0).all() and (y > 0).all()):
        raise ParameterError("fit_power_law needs at least two positive (x, y) pairs")
    lx, ly = np.log(x), np.log(y)
    n, la = np.polyfit(lx, ly, 1)
    resid = ly - (la + n * lx)
    ss = float(np.sum((ly - ly.mean()) ** 2))
    return PowerFit(a=float(np.exp(la)), n=float(n), r2=1.0 - float(np.sum(resid**2)) / ss if ss > 0 else 1.0)


@dataclass(frozen=True)
class LineFit:
    """``y = slope x + intercept`` by least squares, with ``r2``.

    ``x0 = -intercept / slope`` is where the line crosses zero: "proportional" means ``x0 = 0``.
    """

    slope: float
    intercept: float
    r2: float

    @property
    def x0(self) -> float:
        return -self.intercept / self.slope if self.slope != 0 else math.nan


def fit_line(x: Sequence[float], y: Sequence[float]) -> LineFit:
    """Least-squares straight line through ``(x, y)``."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.shape != y.shape or x.size < 2:
        raise ParameterError("fit_line needs at least two (x, y) pairs")
    slope, intercept = np.polyfit(x, y, 1)
    resid = y - (slope * x + intercept)
    ss = float(np.sum((y - y.mean()) ** 2))
    return LineFit(float(slope), float(intercept), 1.0 - float(np.sum(resid**2)) / ss if ss > 0 else 1.0)


def rise_time_s(time_s: np.ndarray, y: np.ndarray, start_s: float, final: float,
                low: float = 0.1, high: float = 0.9) -> tuple[float, float, float]:
    """10-90 % rise time of ``y`` towards ``final`` after ``start_s``.

    Returns ``(t_low, t_high, t_high - t_low)`` [s], the first times after
    ``start_s`` at which ``y`` reaches ``low`` and ``high`` of ``final``
    (linearly interpolated between samples); ``nan`` if never reached.
    """
    t = np.asarray(time_s, dtype=float)
    y = np.asarray(y, dtype=float)
    out = []
    for frac in (low, high):
        level = frac * final
        idx = np.nonzero((t >= start_s) & (y >= level))[0]
        if idx.size == 0 or idx[0] == 0:
            out.append(math.nan)
            continue
        k = idx[0]
        y0, y1 = y[k - 1], y[k]
        out.append(float(t[k - 1] + (level - y0) / (y1 - y0) * (t[k] - t[k - 1])) if y1 != y0 else float(t[k]))
    return out[0], out[1], out[1] - out[0]


# --------------------------------------------------------------------------- section V.C
@dataclass(frozen=True)
class VmaxStudy:
    """Section V.C measured over a sweep of ``V_max``.

    Attributes
    ----------
    v_max_V
        The limits.
    time_s, open_angle_deg, open_fibre_C
        Open loop: ``V_max`` applied from rest at ``TRAJECTORY_START_S``
        (after the rest at ``V_min``), true angle and fibre temperature, one
        row per ``V_max``.
    heating_rate_K_per_s, turning_rate_deg_per_s
        Mean fibre heating rate and turning rate over the first
        ``rate_window_s`` of the open-loop step (the drive is saturated).
    angle_after_heating_deg
        Open-loop angle change after ``heating_s`` (the heating half-period
        of the 0.06 Hz trajectory).
    steady_angle_deg
        Open-loop angle at the end of the step (nearly steady).
    step
        The closed-loop step responses (proposed controller): a
        :class:`~tpf.BatchResult`, one run per ``V_max``.
    step_deg, step_rise_s, step_speed_deg_per_s, step_saturated_s
        Step height, 10-90 % rise time of the true angle, the mean speed
        over it (``0.8 step / rise``), and how long the drive sat at
        ``V_max`` after the step.
    tracking_rms_deg
        ``{"controller@f": (n_vmax,)}``: RMS tracking error at the paper's
        frequencies for each ``V_max``.
    fits
        Power laws of each measure against ``V_max`` (:class:`PowerFit`);
        ``"step_speed"`` only over the ``V_max`` whose step kept the drive
        saturated for at least ``saturated_min_s`` (the regime the paper's
        claim is about).
    lines
        Straight lines of the angle changes against ``V_max`` and against
        ``V_max^2`` (:class:`LineFit`): "proportional" means a line through
        the origin.
    """

    v_max_V: np.ndarray
    time_s: np.ndarray
    open_angle_deg: np.ndarray
    open_fibre_C: np.ndarray
    heating_rate_K_per_s: np.ndarray
    turning_rate_deg_per_s: np.ndarray
    angle_after_heating_deg: np.ndarray
    steady_angle_deg: np.ndarray
    heating_s: float
    rate_window_s: float
    step: BatchResult
    step_deg: float
    step_rise_s: np.ndarray
    step_speed_deg_per_s: np.ndarray
    step_saturated_s: np.ndarray
    tracking_rms_deg: dict[str, np.ndarray]
    fits: dict[str, PowerFit] = field(default_factory=dict)
    lines: dict[str, LineFit] = field(default_factory=dict)
    saturated_min_s: float = 1.0

    def summary(self) -> dict[str, dict[str, float]]:
        """Exponent ``n`` and ``r2`` of every power law; slope, zero crossing and ``r2`` of every line."""
        out = {k: {"n": f.n, "r2": f.r2} for k, f in self.fits.items()}
        out.update({k: {"slope": f.slope, "x0": f.x0, "r2": f.r2} for k, f in self.lines.items()})
        return out

    def plot(self, axes=None):
        """Four panels: open-loop steps, speed against ``V_max^2``, stroke against ``V_max``, tracking RMS."""
        import matplotlib.pyplot as plt

        if axes is None:
            fig, axes = plt.subplots(2, 2, figsize=(12, 8))
            axes = axes.ravel()
        else:
            fig = axes[0].figure
        v = self.v_max_V
        cmap = plt.get_cmap("viridis")
        ax = axes[0]
        for i, vm in enumerate(v):
            ax.plot(self.time_s, self.open_angle_deg[i], color=cmap(i / max(1, len(v) - 1)), lw=1.0,
                    label=f"{vm:.2f} V" if i % 2 == 0 else None)
        ax.axvline(TRAJECTORY_START_S + self.heating_s, color="0.5", ls=":", lw=0.8)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("angle [deg]")
        ax.set_title("open loop: V_max applied from rest")
        ax.legend(fontsize=7, title="V_max", title_fontsize=7)
        ax = axes[1]
        v2 = v * v
        sat = self.step_saturated_s >= self.saturated_min_s
        for key, y, style, lab, m in (
                ("turning_rate", self.turning_rate_deg_per_s, "o", "open loop, initial turning rate",
                 np.ones_like(sat)),
                ("step_speed", self.step_speed_deg_per_s, "s", "closed-loop step, 10-90 % speed", sat)):
            ref = y[np.argmin(np.abs(v - 4.0))]
            n_txt = f" (n = {self.fits[key].n:.2f})" if key in self.fits else ""
            ax.plot(v2[m], (y / ref)[m], style, color="C0" if key == "turning_rate" else "C1", label=lab + n_txt)
        ax.plot(v2[~sat], (self.step_speed_deg_per_s / self.step_speed_deg_per_s[np.argmin(np.abs(v - 4.0))])[~sat],
                "s", mfc="white", color="C1", label=f"closed loop, saturated < {self.saturated_min_s:g} s (not fitted)")
        ax.plot(v2, v2 / 16.0, "k--", lw=0.8, label=r"$\propto V_{max}^2$")
        ax.set_xlabel(r"$V_{max}^2$ [V$^2$]")
        ax.set_ylabel("speed / speed at 4 V")
        ax.set_title("V.C: response speed against $V_{max}^2$")
        ax.legend(fontsize=7)
        ax = axes[2]
        for key, y, style, lab in (("angle_after_heating", self.angle_after_heating_deg, "o",
                                    f"after {self.heating_s:.2f} s of heating"),
                                   ("steady_angle", self.steady_angle_deg, "s", "steady state")):
            ax.plot(v, y, style + "-", ms=4, lw=0.8, label=f"{lab} (n = {self.fits[key].n:.2f})")
        ax.set_xlabel(r"$V_{max}$ [V]")
        ax.set_ylabel("largest angle change [deg]")
        ax.set_title("V.C: angle change during heating against $V_{max}$")
        ax.legend(fontsize=7)
        ax = axes[3]
        for i, (k, y) in enumerate(self.tracking_rms_deg.items()):
            ax.plot(v, y, "-o", ms=3.5, color=f"C{i}", label=k)
        ax.axvline(4.0, color="0.5", ls=":", lw=0.8)
        ax.set_xlabel(r"$V_{max}$ [V]")
        ax.set_ylabel("RMS error [deg]")
        ax.set_title("tracking error against the input limit")
        ax.legend(fontsize=7)
        fig.tight_layout()
        return fig


def _step_trajectory(step_deg: float):
    def traj(t):
        return np.where(np.asarray(t) < TRAJECTORY_START_S, 0.0, step_deg)

    return traj


def vmax_study(thermal: ThermalModel, angle: AngleModel, v_max: Sequence[float] = DEFAULT_V_MAX, seed: int = 1,
               rig_params: RigParams | None = None, step_deg: float = 8.0, step_duration_s: float = 30.0,
               open_duration_s: float = 60.0, heating_s: float = 1.0 / (2 * 0.06), rate_window_s: float = 0.5,
               frequencies: Sequence[float] = (0.03, 0.06),
               controllers: Sequence[str] = ("feedback", "proposed"), saturated_min_s: float = 1.0) -> VmaxStudy:
    """Measure section V.C over ``v_max`` (see the module docstring).

    Parameters
    ----------
    thermal, angle
        Identified models.
    v_max
        The limits ``V_max`` [V] (``V_min`` stays the paper's 0.1 V).
    seed
        Noise seed of every run.
    rig_params
        The rig (default calibrated).
    step_deg, step_duration_s
        Closed-loop step of the desired angle at ``TRAJECTORY_START_S``, and
        the run's length.
    open_duration_s
        Length of the open-loop runs (``V_max`` from ``TRAJECTORY_START_S`` on).
    heating_s
        Heating time after which the open-loop angle change is read (default
        the heating half-period at 0.06 Hz, 8.33 s).
    rate_window_s
        Window after the open-loop step over which the initial rates are averaged.
    frequencies, controllers
        The tracking runs measured for each ``V_max``.
    saturated_min_s
        Least time at ``V_max`` for a step to count as input-limited in the
        ``"step_speed"`` fit.
    """
    v = np.asarray(list(v_max), dtype=float)
    if v.size < 2 or not (v > 0.1).all():
        raise ParameterError("v_max needs at least two values above V_min = 0.1 V")
    params = rig_params if rig_params is not None else RigParams()
    dt = params.sample_period_s
    # ---- open loop: V_min rest, then V_max held
    n = int(round(open_duration_s / dt))
    t = np.arange(n + 1) * dt
    k_on = int(round(TRAJECTORY_START_S / dt))
    cmd = np.full((n, v.size), params.rest_voltage_V)
    cmd[k_on:, :] = v
    rig = BatchedRig([params] * v.size, [seed] * v.size)
    ol = run_open_loop(rig, cmd)
    ang = ol["angle_true_deg"]
    fib = ol["fibre_C"]
    k_w = k_on + 1 + int(round(rate_window_s / dt))   # the drive of row k_on acts from t_k_on
    heating_rate = (fib[:, k_w] - fib[:, k_on]) / (t[k_w] - t[k_on])
    turning_rate = (ang[:, k_w] - ang[:, k_on]) / (t[k_w] - t[k_on])
    k_h = k_on + int(round(heating_s / dt))
    after = ang[:, k_h] - ang[:, k_on]
    steady = ang[:, -1] - ang[:, k_on]
    # ---- closed loop: a step of the desired angle, proposed controller, each V_max
    base = ControllerConfig()
    step_runs = [RunSpec(ControllerSpec.of("proposed", thermal, angle, config=base.replace(v_max_V=float(vm))),
                         0.0, seed=seed, rig_params=params, duration_s=step_duration_s,
                         trajectory_deg=_step_trajectory(step_deg)) for vm in v]
    step = tracking_batch(step_runs, record=("angle_true_deg", "v_in_V", "fibre_C", "angle_deg"))
    rise, speed, sat = [], [], []
    for i, vm in enumerate(v):
        tt = step.time_s[: int(step.n_samples[i])]
        _, _, r = rise_time_s(tt, step.signal("angle_true_deg", i), TRAJECTORY_START_S, step_deg)
        rise.append(r)
        speed.append(0.8 * step_deg / r if r > 0 else math.nan)
        vin = step.signal("v_in_V", i)
        sat.append(float(np.sum((tt >= TRAJECTORY_START_S) & (vin >= vm - 1e-12)) * dt))
    # ---- tracking at the paper's frequencies
    track_runs, keys = [], []
    for kind in controllers:
        for f in frequencies:
            for vm in v:
                spec = ControllerSpec.of(kind, thermal, angle, config=base.replace(v_max_V=float(vm)))
                track_runs.append(RunSpec(spec, float(f), seed=seed, rig_params=params))
                keys.append(f"{kind}@{f:g} Hz")
    tr = tracking_batch(track_runs, record="score").rms()
    tracking = {}
    for k, r in zip(keys, tr):
        tracking.setdefault(k, []).append(r)
    tracking = {k: np.array(x) for k, x in tracking.items()}
    speed, sat = np.array(speed), np.array(sat)
    saturated = sat >= saturated_min_s
    fits = {
        "heating_rate": fit_power_law(v, heating_rate),
        "turning_rate": fit_power_law(v, turning_rate),
        "angle_after_heating": fit_power_law(v, after),
        "steady_angle": fit_power_law(v, steady),
    }
    if saturated.sum() >= 2:
        fits["step_speed"] = fit_power_law(v[saturated], speed[saturated])
    lines = {
        "angle_after_heating_vs_V": fit_line(v, after),
        "angle_after_heating_vs_V2": fit_line(v * v, after),
        "steady_angle_vs_V": fit_line(v, steady),
        "steady_angle_vs_V2": fit_line(v * v, steady),
    }
    return VmaxStudy(v_max_V=v, time_s=t, open_angle_deg=ang - ang[:, :1], open_fibre_C=fib,
                     heating_rate_K_per_s=heating_rate, turning_rate_deg_per_s=turning_rate,
                     angle_after_heating_deg=after, steady_angle_deg=steady, heating_s=float(heating_s),
                     rate_window_s=float(rate_window_s), step=step, step_deg=float(step_deg),
                     step_rise_s=np.array(rise), step_speed_deg_per_s=speed, step_saturated_s=sat,
                     tracking_rms_deg=tracking, fits=fits, lines=lines, saturated_min_s=float(saturated_min_s))


# --------------------------------------------------------------------------- section V.B
@dataclass(frozen=True)
class WindupStudy:
    """Section V.B measured: larger integral gains, with and without anti-windup.

    Attributes
    ----------
    ki
        The integral gains ``K_i`` [V^2/(K s)].
    anti_windup
        The anti-windup choices (:data:`tpf.control.ANTI_WINDUP`).
    controllers, frequencies
        Base controllers and trajectory frequencies.
    rms_deg, phase_lag_s, integral_min_V2, integral_max_V2, at_v_min
        ``{(controller, anti_windup): (n_ki, n_freq)}``: RMS error, phase
        lag, the most negative and most positive integral term
        ``u_FB - K_p e`` in the scored window, and the share of that window
        spent at ``V_min``.
    v_in_range_V
        ``(min, max)`` of every command of every run.
    batch
        All runs (:class:`~tpf.BatchResult`); :meth:`run` picks one out.
    """

    ki: np.ndarray
    anti_windup: tuple[str, ...]
    controllers: tuple[str, ...]
    frequencies: tuple[float, ...]
    rms_deg: dict[tuple[str, str], np.ndarray]
    phase_lag_s: dict[tuple[str, str], np.ndarray]
    integral_min_V2: dict[tuple[str, str], np.ndarray]
    integral_max_V2: dict[tuple[str, str], np.ndarray]
    at_v_min: dict[tuple[str, str], np.ndarray]
    v_in_range_V: tuple[float, float]
    batch: BatchResult
    index: dict[tuple[str, str, float, float], int]

    def run(self, controller: str, anti_windup: str, ki: float, frequency_Hz: float) -> RunResult:
        """One run of the study as a :class:`~tpf.RunResult`."""
        return self.batch.run_result(self.index[(controller, anti_windup, float(ki), float(frequency_Hz))])

    def table(self) -> str:
        """Markdown: RMS and phase lag per controller, anti-windup, K_i and frequency."""
        lines = ["| controller | anti-windup | K_i | " + " | ".join(
            f"RMS {f:g} Hz | lag {f:g} Hz | min I-term {f:g} Hz" for f in self.frequencies) + " |",
                 "|---|---|---:|" + "---:|" * (3 * len(self.frequencies))]
        for c in self.controllers:
            for a in self.anti_windup:
                for i, k in enumerate(self.ki):
                    cells = []
                    for j in range(len(self.frequencies)):
                        cells += [f"{self.rms_deg[(c, a)][i, j]:.3f}", f"{self.phase_lag_s[(c, a)][i, j]:.2f}",
                                  f"{self.integral_min_V2[(c, a)][i, j]:.1f}"]
                    lines.append(f"| {c} | {a} | {k:g} | " + " | ".join(cells) + " |")
        return "\n".join(lines)

    def plot(self, axes=None, frequency_Hz: float | None = None, controller: str = "proposed"):
        """RMS against ``K_i`` per anti-windup choice, and the integral term of the 10x runs."""
        import matplotlib.pyplot as plt

        f = self.frequencies[-1] if frequency_Hz is None else frequency_Hz
        j = self.frequencies.index(f)
        if axes is None:
            fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
        else:
            fig = axes[0].figure
        ax = axes[0]
        for ci, c in enumerate(self.controllers):
            for ai, a in enumerate(self.anti_windup):
                ax.plot(self.ki, self.rms_deg[(c, a)][:, j], ["-o", "--s", ":^"][ai % 3], color=f"C{ci}",
                        ms=4, label=f"{c}, {a}")
        ax.set_xscale("log")
        ax.set_xticks(self.ki)
        ax.set_xticklabels([f"{k:g}" for k in self.ki])
        ax.minorticks_off()
        ax.set_xlabel("$K_i$ [V$^2$/(K s)]")
        ax.set_ylabel("RMS error [deg]")
        ax.set_title(f"V.B: windup at {f:g} Hz")
        ax.legend(fontsize=7)
        kmax = float(self.ki.max())
        for ax, name in ((axes[1], "angle"), (axes[2], "integral")):
            for ai, a in enumerate(self.anti_windup):
                r = self.run(controller, a, kmax, f)
                if name == "angle":
                    ax.plot(r.time_s, r.angle_deg, lw=0.9, color=f"C{ai + 2}", label=f"{a}: RMS {r.rms():.2f} deg")
                else:
                    cfg_kp = self.batch.runs[self.index[(controller, a, kmax, f)]].controller.config.kp
                    iterm = r.u_fb - cfg_kp * (r.dT_d_K - r.dT_est_K)
                    ax.plot(r.time_s, iterm, lw=0.9, color=f"C{ai + 2}", label=a)
            if name == "angle":
                ax.plot(r.time_s, r.theta_d_deg, "k", lw=0.8, label="desired")
                ax.set_ylabel("angle [deg]")
                ax.set_title(f"{controller}, $K_i$ = {kmax:g}, {f:g} Hz")
            else:
                ax.set_ylabel(r"integral term $K_i \int e\,dt$ [V$^2$]")
                ax.set_title("the integral term")
            ax.set_xlabel("time [s]")
            ax.legend(fontsize=7)
        fig.tight_layout()
        return fig


def windup_study(thermal: ThermalModel, angle: AngleModel, ki: Sequence[float] = DEFAULT_KI,
                 anti_windup: Sequence[str] = ANTI_WINDUP, controllers: Sequence[str] = ("feedback", "proposed"),
                 frequencies: Sequence[float] = (0.03, 0.06), seed: int = 1,
                 rig_params: RigParams | None = None) -> WindupStudy:
    """Run section V.B's experiment (see the module docstring), all runs batched."""
    ki = np.asarray(list(ki), dtype=float)
    if ki.size == 0 or not (ki >= 0).all():
        raise ParameterError("ki must be non-negative")
    anti_windup = tuple(anti_windup)
    bad = [a for a in anti_windup if a not in ANTI_WINDUP]
    if bad:
        raise ParameterError(f"unknown anti-windup {bad}: choose from {ANTI_WINDUP}")
    controllers, frequencies = tuple(controllers), tuple(float(f) for f in frequencies)
    params = rig_params if rig_params is not None else RigParams()
    base = ControllerConfig()
    runs, index = [], {}
    for c in controllers:
        for a in anti_windup:
            for k in ki:
                for f in frequencies:
                    spec = ControllerSpec.of(c, thermal, angle, config=base.replace(ki=float(k)), anti_windup=a)
                    index[(c, a, float(k), f)] = len(runs)
                    runs.append(RunSpec(spec, f, seed=seed, rig_params=params))
    res = tracking_batch(runs, record=("angle_deg", "v_in_V", "u_fb", "dT_d_K", "dT_est_K", "u_ff", "fibre_C",
                                       "R_ohm", "fault"))
    shape = (ki.size, len(frequencies))
    out = {name: {(c, a): np.full(shape, np.nan) for c in controllers for a in anti_windup}
           for name in ("rms", "lag", "imin", "imax", "vmin")}
    lo, hi = math.inf, -math.inf
    for (c, a, k, f), idx in index.items():
        r = res.run_result(idx)
        i, j = int(np.argmin(np.abs(ki - k))), frequencies.index(f)
        w0, w1 = r.rms_window_s
        m = (r.time_s >= w0 - 1e-9) & (r.time_s <= w1 + 1e-9)   # the scoring window of RunResult.rms
        iterm = r.u_fb - base.kp * (r.dT_d_K - r.dT_est_K)
        out["rms"][(c, a)][i, j] = r.rms()
        out["lag"][(c, a)][i, j] = r.phase_lag_s()
        out["imin"][(c, a)][i, j] = float(iterm[m].min())
        out["imax"][(c, a)][i, j] = float(iterm[m].max())
        out["vmin"][(c, a)][i, j] = float(np.mean(r.v_in_V[m] <= base.v_min_V + 1e-12))
        lo, hi = min(lo, float(r.v_in_V.min())), max(hi, float(r.v_in_V.max()))
    return WindupStudy(ki=ki, anti_windup=anti_windup, controllers=controllers, frequencies=frequencies,
                       rms_deg=out["rms"], phase_lag_s=out["lag"], integral_min_V2=out["imin"],
                       integral_max_V2=out["imax"], at_v_min=out["vmin"], v_in_range_V=(lo, hi), batch=res,
                       index=index)

"""The closed-loop runner :func:`run`, the paper's tracking experiment :func:`tracking_run` (section IV) and
:class:`RunResult`. The controller sees only readings; a rig's true state (``snapshot``) is recorded beside it."""

from __future__ import annotations

import math
import numbers
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import paper
from .arrays import rows_array
from .control.factory import CONTROLLERS, build_controller
from .control.interface import TRACE_FIELDS, Controller
from .control.preview import SinusoidReference
from .errors import FibreDamageError, ParameterError
from .identify import IdentificationResult
from .control.estimate import EstimatorOptions
from .record import save_rrd
from .params import AngleModel, ControllerConfig, RigParams, ThermalModel
from .rig.interface import Rig, command_error
from .rig.virtual import VirtualRig
from .validate import check_run_request, check_seed

__all__ = ["RunResult", "run", "tracking_run", "plot_runs", "TRAJECTORY_START_S", "DEFAULT_PERIODS", "SCORED_PERIODS"]

TRAJECTORY_START_S = paper.TRAJECTORY_START_S
#: A tracking run lasts the 5 s rest plus this many periods ...
DEFAULT_PERIODS = 3
#: ... and is scored over its last this-many periods: the periodic response.
SCORED_PERIODS = 2


@dataclass(frozen=True)
class RunResult:
    """One closed-loop run, row ``k`` at ``time_s[k]``: angles [deg], rises [K] (desired eq. 4, estimated, true),
    ``v_in_V`` (eq. 13), ``u_ff``, ``u_fb`` [V^2], ``R_ohm`` (eq. 14), ``fault`` codes; ``clipped_samples``,
    ``max_clip_V`` (``None``: the rig does not say), ``over_ceiling_s`` (``None``: never above the
    ceiling, or the rig does not say: a batched run does not check it)."""

    controller: str
    frequency_Hz: float | None
    time_s: np.ndarray
    theta_d_deg: np.ndarray
    angle_deg: np.ndarray
    angle_true_deg: np.ndarray
    dT_d_K: np.ndarray
    dT_est_K: np.ndarray
    dT_true_K: np.ndarray
    fibre_true_C: np.ndarray
    wire_true_C: np.ndarray
    v_in_V: np.ndarray
    v_in_opposing_V: np.ndarray
    v_applied_V: np.ndarray
    u_ff: np.ndarray
    u_fb: np.ndarray
    R_ohm: np.ndarray
    fault: np.ndarray
    v_max_V: float
    rms_window_s: tuple[float, float]
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)
    clipped_samples: int | None = None
    max_clip_V: float | None = None
    over_ceiling_s: float | None = None

    def scored_mask(self, window: tuple[float, float] | None = None) -> np.ndarray:
        """Boolean mask of the samples in ``window`` (default: the scoring window, :attr:`rms_window_s`)."""
        t0, t1 = self.rms_window_s if window is None else window
        mask = (self.time_s >= t0 - 1e-9) & (self.time_s <= t1 + 1e-9)
        if not mask.any():
            raise ParameterError(f"RMS window {t0}..{t1} s holds no samples")
        return mask

    def _rms(self, a: np.ndarray, b: np.ndarray, window) -> float:
        m = self.scored_mask(window)
        return float(np.sqrt(np.mean((a[m] - b[m]) ** 2)))

    def rms(self, window: tuple[float, float] | None = None, true_angle: bool = False) -> float:
        """RMS of measured (or, ``true_angle``, true) minus desired angle [deg] over the window (default: the
        last :data:`SCORED_PERIODS` periods, the paper's "periodic response")."""
        return self._rms(self.angle_true_deg if true_angle else self.angle_deg, self.theta_d_deg, window)

    def estimation_rms(self, window: tuple[float, float] | None = None) -> float:
        """RMS of estimated minus true fibre temperature rise [K] over the window."""
        return self._rms(self.dT_est_K, self.dT_true_K, window)

    @property
    def max_fibre_temperature_C(self) -> float:
        return float(np.max(self.fibre_true_C))

    @property
    def saturated_fraction(self) -> float:
        """Share of commands at or above ``V_max`` (after the rest period); ``nan`` if ``V_max`` is unknown."""
        if not np.isfinite(self.v_max_V):
            return float("nan")
        active = self.time_s >= TRAJECTORY_START_S
        return float(np.mean(self.v_in_V[active] >= self.v_max_V - 1e-12)) if active.any() else 0.0

    @property
    def over_ceiling(self) -> bool:
        """Whether a fibre crossed the rig's safe ceiling during the run."""
        return self.over_ceiling_s is not None

    def phase_lag_s(self) -> float:
        """Delay [s] that best aligns the measured angle with the desired one (cross-correlation) in the window."""
        m = self.scored_mask(None)
        dt = float(self.time_s[1] - self.time_s[0])
        d = self.theta_d_deg[m] - self.theta_d_deg[m].mean()
        a = self.angle_deg[m] - self.angle_deg[m].mean()
        max_lag = int(min(len(d) // 2, round(10.0 / dt)))
        lags = np.arange(-max_lag // 4, max_lag + 1)
        corr = [np.dot(d[: len(d) - lag], a[lag:]) if lag >= 0 else np.dot(d[-lag:], a[: len(a) + lag]) for lag in lags]
        return float(lags[int(np.argmax(corr))] * dt)

    def summary(self) -> dict[str, float]:
        """The ``track --json`` figures (``clipped_samples`` is ``None`` for a rig that does not count them)."""
        return {"rms_deg": self.rms(), "max_fibre_temperature_C": self.max_fibre_temperature_C,
                "saturated_fraction": self.saturated_fraction, "clipped_samples": self.clipped_samples,
                "over_ceiling": self.over_ceiling}

    @property
    def label(self) -> str:
        """The run in a legend: controller, frequency and score (``"proposed, 0.06 Hz: RMS 1.71 deg"``)."""
        f = f", {self.frequency_Hz:g} Hz" if self.frequency_Hz else ""
        return f"{self.controller}{f}: RMS {self.rms():.2f} deg"

    def plot(self, axes=None, title: str | None = None, label: str | None = None, color=None):
        """The paper's Figs. 5-8: angle, temperature rise and input panels; returns the figure. With ``label`` or
        ``color`` the run is one of several on the same three ``axes`` (:func:`plot_runs`): one colour per run, the
        references once, one legend. Legends sit outside the panels."""
        if axes is None:
            axes = _three_panels()
        elif len(axes) != 3:
            raise ParameterError(f"axes must be the three panels (angle, temperature, input), got {len(axes)}")
        fig, t = axes[0].figure, self.time_s
        overlay = label is not None or color is not None
        if overlay:
            color = color if color is not None else axes[0]._get_lines.get_next_color()
            first = not any(line.get_gid() == "tpf-desired" for line in axes[0].lines)
        if not overlay or first:
            axes[0].plot(t, self.theta_d_deg, color="k", lw=1.2, label="desired", gid="tpf-desired")
            axes[1].plot(t, self.dT_d_K, color="k", lw=1.0, label="desired", gid="tpf-desired")
            axes[0].axvspan(*self.rms_window_s, color="0.92", zorder=0, label="scored window")
            axes[0].set_ylabel("angle [deg]")
        if overlay:
            axes[0].plot(t, self.angle_deg, color=color, lw=1.0, label=label if label is not None else self.label)
            axes[1].plot(t, self.dT_est_K, color=color, lw=0.8)
            axes[2].plot(t, self.v_in_V**2, color=color, lw=0.8)
            axes[1].set_ylabel("estimated rise [K]")
            self._input_panel(axes[2], in_legend=False)
            for ax in axes[1:]:
                if ax.get_legend() is not None:
                    ax.get_legend().remove()
            _legend_outside(axes[0])
            fig.tight_layout()
            return fig
        axes[0].plot(t, self.angle_deg, color="C0", lw=1.0, label="measured (encoder)")
        axes[0].set_title(title or f"{self.controller}" + (f", f = {self.frequency_Hz:g} Hz" if self.frequency_Hz
                                                          else "") + f": RMS {self.rms():.3f} deg")
        axes[1].plot(t, self.dT_est_K, color="C1", lw=0.8, label="estimated")
        axes[1].plot(t, self.dT_true_K, color="C3", lw=0.8, ls="--", label="true (fibre)")
        axes[1].set_ylabel("temperature rise [K]")
        ax = axes[2]
        ax.plot(t, self.v_in_V**2, color="C2", lw=0.8, label="$u = V_{in}^2$")
        ax.plot(t, self.u_fb, color="C4", lw=0.8, label="$u_{FB}$")
        if np.any(self.u_ff):
            ax.plot(t, self.u_ff, color="C5", lw=0.8, label="$u_{FF}$")
        vmax = self._input_panel(ax)
        ax.set_ylim(-vmax**2, 2.0 * vmax**2)
        for ax in axes:
            _legend_outside(ax)
        fig.tight_layout()
        return fig

    def _input_panel(self, ax, in_legend: bool = True) -> float:
        """Label the input panel and draw its ``V_max^2`` line once (in the legend, or beside the panel);
        returns the ``V_max`` drawn."""
        vmax = self.v_max_V if np.isfinite(self.v_max_V) else float(np.nanmax(np.abs(self.v_in_V), initial=1.0))
        if not any(line.get_gid() == "tpf-vmax" for line in ax.lines):
            text = f"$V_{{max}}^2$ = {vmax**2:g} V$^2$"
            ax.axhline(vmax**2, color="0.5", lw=0.6, ls=":", gid="tpf-vmax", label=text)
            if not in_legend:
                ax.text(1.005, vmax**2, text, transform=ax.get_yaxis_transform(), va="center", ha="left",
                        fontsize=8, color="0.35")
            ax.set_ylabel("commanded input\n$u = V_{in}^2$ [V$^2$]")
            ax.set_xlabel("time [s]")
        return vmax

    def to_rerun(self, path, force: bool = False, recording_id: str | None = None):
        """Write this run as a rerun recording (:func:`tpf.record.save_rrd`); returns its path."""
        return save_rrd(self, path, recording_id=recording_id, force=force)


def _three_panels():
    import matplotlib.pyplot as plt

    return plt.subplots(3, 1, figsize=(10, 7.5), sharex=True, gridspec_kw={"height_ratios": [2, 1.4, 1.2]})[1]


def _legend_outside(ax) -> None:
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8, frameon=False)


def plot_runs(runs: Sequence[RunResult], labels: Sequence[str] | None = None, axes=None, title: str | None = None):
    """Several runs on :meth:`RunResult.plot`'s three panels, one colour and one legend entry (``labels[i]`` or
    :attr:`RunResult.label`) each; returns the figure."""
    runs = list(runs)
    if not runs or not all(isinstance(r, RunResult) for r in runs):
        raise ParameterError("plot_runs needs a sequence of tpf.RunResult, one or more")
    if labels is not None and len(labels) != len(runs):
        raise ParameterError(f"plot_runs: {len(labels)} labels for {len(runs)} runs")
    axes = _three_panels() if axes is None else axes
    for i, r in enumerate(runs):
        r.plot(axes=axes, label=labels[i] if labels is not None else r.label, color=f"C{i % 10}")
    if title is not None:
        axes[0].set_title(title)
    axes[0].figure.tight_layout()
    return axes[0].figure


def _check_run_parts(rig, controller) -> None:
    """Refuse a rig or controller that is not one (swapped, or a model passed instead), naming what was expected."""
    if not all(hasattr(rig, a) for a in ("reset", "step", "sample_period_s")):
        raise ParameterError(f"run: rig must be a tpf.Rig (reset(), step(v_in, v_in_opposing), sample_period_s), "
                             f"got {type(rig).__name__}" + (" (were rig and controller swapped?)"
                                                            if callable(getattr(rig, "command", None)) else ""))
    missing = [a for a in ("reset", "command", "trace") if not callable(getattr(controller, a, None))]
    if missing:
        raise ParameterError(f"run: controller must be a tpf.Controller (reset(first), command(reading, "
                             f"theta_d_deg), trace()); {type(controller).__name__} has no {', '.join(missing)}")


def _trace_of(controller, name: str) -> dict[str, np.ndarray]:
    """``controller.trace()`` as float arrays, or a :class:`ParameterError` saying what a trace is."""
    tr = controller.trace()
    expected = ("a dict of one value per command keyed by name (tpf.control.TRACE_KEYS: "
                + ", ".join(TRACE_FIELDS) + "), {} if it keeps none")
    if not isinstance(tr, Mapping):
        raise ParameterError(f"controller {name!r}: trace() returned {type(tr).__name__}; it must return {expected}")
    out = {}
    for key, values in tr.items():
        try:
            out[key] = np.asarray(values, dtype=float)
        except (TypeError, ValueError, OverflowError):
            raise ParameterError(f"controller {name!r}: trace()[{key!r}] is not numbers; trace() must return "
                                 f"{expected}") from None
    return out


def run(rig: Rig, controller: Controller, trajectory: Callable[[np.ndarray], np.ndarray] | np.ndarray,
        duration_s: float, rms_window_s: tuple[float, float] | None = None, frequency_Hz: float | None = None,
        v_max_V: float | None = None, meta: dict[str, Any] | None = None) -> RunResult:
    """Run ``controller`` against ``rig`` for ``round(duration_s / dt)`` commands. ``trajectory``: desired angle [deg],
    a vectorised function of time or one value per sample; ``rms_window_s`` default the whole run; ``v_max_V`` default
    ``config.v_max_V``. A rig's ``snapshot()`` is the truth (else ``nan``). Raises ParameterError (not a rig/controller,
    bad trajectory, non-finite command) and FibreDamageError (its ``result`` is the run up to the damage)."""
    _check_run_parts(rig, controller)
    dt = rig.sample_period_s
    n = int(round(duration_s / dt))
    if n < 2:
        raise ParameterError(f"duration_s must cover at least two samples, got {duration_s}")
    t = np.arange(n) * dt
    thd = np.asarray(trajectory(t) if callable(trajectory) else trajectory, dtype=float)
    if thd.shape != (n,):
        raise ParameterError(f"trajectory must give {n} values, got shape {thd.shape}")
    if not np.isfinite(thd).all():
        raise ParameterError("trajectory has non-finite values")
    set_reference = getattr(controller, "set_reference", None)
    if set_reference is not None:  # a controller with preview (tpf.control.preview) sees the trajectory ahead
        set_reference(trajectory if callable(trajectory) else thd, dt)
    snap = getattr(rig, "snapshot", None)
    name = getattr(controller, "name", type(controller).__name__)
    reading = rig.reset()
    controller.reset(reading)
    angle, cmd_a, cmd_b = [0.0] * n, [0.0] * n, [0.0] * n
    truth = [None] * (n + 1) if snap is not None else None
    command, step, thd_list = controller.command, rig.step, thd.tolist()
    parts = (rig, controller, name, snap, truth, angle, cmd_a, cmd_b, rms_window_s, frequency_Hz, v_max_V, meta)
    try:
        for k in range(n):
            angle[k] = reading.angle_deg
            if truth is not None:
                truth[k] = snap()
            out = command(reading, thd_list[k])
            try:
                va, vb = out
                va, vb = float(va), float(vb)
            except (TypeError, ValueError, OverflowError):
                va, vb = _command_volts(out, name, k, dt)
            if va - va or vb - vb:  # nan or infinite (x - x is 0.0 for every finite x)
                _command_volts(out, name, k, dt)
            cmd_a[k], cmd_b[k] = va, vb
            reading = step(va, vb)
    except FibreDamageError as err:
        # sample k's command damaged a fibre: the result ends with the state reached (k + 1: truth only)
        for lst in (angle, cmd_a, cmd_b):
            lst[k + 1:] = [math.nan]
        if truth is not None:
            truth[k + 1:] = [snap(), None]
        thd = np.append(thd[: k + 1], thd[min(k + 1, n - 1)])
        err.result = _assemble(*parts, np.arange(k + 2) * dt, thd, k + 2, damaged=True)
        raise
    return _assemble(*parts, t, thd, n)


def _command_volts(out, name: str, k: int, dt: float) -> tuple[float, float]:
    """``out`` as two finite floats (a whole number too large for a float becomes the largest float, which the
    amplifier clips), or the refusal naming sample ``k``."""
    try:
        pair = tuple(out)
    except TypeError:
        pair = ()
    if len(pair) != 2:
        raise ParameterError(f"controller {name!r}: command() must return two drive voltages (v_in, v_in_opposing), "
                             f"got {out!r} for sample {k}")
    volts = []
    for which, v in zip(("v_in", "v_in_opposing"), pair):
        if isinstance(v, numbers.Integral) and not -2**1023 < v < 2**1023:
            x = sys.float_info.max if v > 0 else -sys.float_info.max
        else:
            try:
                x = float(v)
            except (TypeError, ValueError, OverflowError):
                x = math.nan
        if not math.isfinite(x):
            raise command_error(f"controller {name!r}", which, v, k, dt)
        volts.append(x)
    return volts[0], volts[1]


def _assemble(rig, controller, name, snap, truth, angle, cmd_a, cmd_b, rms_window_s, frequency_Hz, v_max_V, meta,
              t, thd, n, damaged: bool = False) -> RunResult:
    """The :class:`RunResult` of the first ``n`` samples of a run."""
    if truth is not None:
        truth[n] = snap()
        tr = rows_array(truth[: n + 1], len(truth[0]))
        wire, fibre, ang_true, v_applied = tr[:n, 0], tr[:n, 1], np.degrees(tr[:n, 4]), tr[1:, 5]
        extra = {"fibre_opposing_C": tr[:n, 3], "wire_opposing_C": tr[:n, 2], "v_applied_opposing_V": tr[1:, 6]}
    else:
        wire = fibre = ang_true = v_applied = np.full(n, np.nan)
        extra = {}
    tr_c = _trace_of(controller, name)
    if damaged:  # no command at the last sample
        tr_c = {key: np.concatenate([v, np.full((1,) + v.shape[1:], np.nan)]) if v.shape[:1] == (n - 1,) else v
                for key, v in tr_c.items()}
    nanv = np.full(n, np.nan)
    cols = {f: tr_c[key] if key in tr_c and tr_c[key].shape == (n,) else nanv for key, f in TRACE_FIELDS.items()}
    extra.update({key: v for key, v in tr_c.items() if key not in TRACE_FIELDS and v.shape[:1] == (n,)})
    cfg = getattr(controller, "config", None)
    vmax = v_max_V if v_max_V is not None else getattr(cfg, "v_max_V", float("nan"))
    prot = getattr(rig, "protection", None)
    t = t[:n]
    window = rms_window_s or (0.0, float(t[-1]))
    return RunResult(
        controller=name, frequency_Hz=frequency_Hz, time_s=t, theta_d_deg=thd[:n],
        angle_deg=np.asarray(angle[:n], dtype=float), angle_true_deg=ang_true, dT_true_K=fibre - fibre[0],
        fibre_true_C=fibre, wire_true_C=wire, v_in_V=np.asarray(cmd_a[:n], dtype=float),
        v_in_opposing_V=np.asarray(cmd_b[:n], dtype=float), v_applied_V=v_applied, **cols, v_max_V=float(vmax),
        rms_window_s=window, extra=extra, meta=dict(meta or {}, **({"stopped_by_damage_at_s": float(t[-1])}
                                                                  if damaged else {})),
        clipped_samples=None if prot is None else int(prot.clipped_samples),
        max_clip_V=None if prot is None else float(prot.max_clip_V),
        over_ceiling_s=None if prot is None else prot.over_ceiling_s)


def tracking_run(kind: str | Controller, frequency_Hz: float,
                 thermal: IdentificationResult | ThermalModel | None = None,
                 angle: AngleModel | None = None, rig: Rig | None = None, rig_params: RigParams | None = None,
                 seed: int = 1, periods: int = DEFAULT_PERIODS, scored_periods: int = SCORED_PERIODS,
                 config: ControllerConfig | None = None, estimator_options: EstimatorOptions | None = None,
                 amplitude_deg: float = paper.TRAJECTORY_AMPLITUDE_DEG, **controller_kwargs) -> RunResult:
    """The paper's tracking experiment (section IV): 5 s rest, then ``periods`` periods of ``8 - 8 cos(2 pi f (t - 5))``
    deg at ``frequency_Hz``, scored over the last ``scored_periods``. ``kind`` is a name of
    :data:`tpf.control.factory.CONTROLLERS` or a controller; ``thermal`` an :class:`~tpf.identify.IdentificationResult`
    alone, or with ``angle`` the eq. (7) and eq. (1) models; ``rig``, or the ``rig_params`` and noise ``seed`` of a
    virtual one (camera off)."""
    dt = rig.sample_period_s if rig is not None else (rig_params or RigParams()).sample_period_s
    check_run_request(frequency_Hz, periods, dt, TRAJECTORY_START_S)  # before anything is allocated
    check_seed(seed)
    if (isinstance(scored_periods, bool) or not isinstance(scored_periods, numbers.Integral)
            or not 1 <= scored_periods <= periods):
        raise ParameterError("need 1 <= scored_periods <= periods")
    if not isinstance(kind, str) and not (callable(getattr(kind, "command", None))
                                          and callable(getattr(kind, "reset", None))):
        raise ParameterError(f"kind must be a controller name ({', '.join(CONTROLLERS)}) or a controller object, "
                             f"got {kind!r}")
    ident = isinstance(thermal, IdentificationResult)
    if isinstance(kind, str):
        if kind not in CONTROLLERS:
            raise ParameterError(f"unknown controller {kind!r}: choose one of {', '.join(CONTROLLERS)}")
        if ident and angle is not None:
            raise ParameterError("pass either an IdentificationResult or (thermal, angle), not both")
        if not ident and (thermal is None or angle is None):
            raise ParameterError("tracking_run needs an IdentificationResult, or the identified thermal and "
                                 "angle models")
    rig = rig if rig is not None else VirtualRig(rig_params, seed=seed, camera=False)
    controller = kind if not isinstance(kind, str) else build_controller(
        kind, *((thermal,) if ident else (thermal, angle)), rig, config=config, estimator_options=estimator_options,
        **controller_kwargs)
    period = 1.0 / frequency_Hz
    duration = TRAJECTORY_START_S + periods * period
    window = (TRAJECTORY_START_S + (periods - scored_periods) * period, duration - rig.sample_period_s)
    trajectory = SinusoidReference(frequency_Hz, amplitude_deg, TRAJECTORY_START_S)
    return run(rig, controller, trajectory, duration, rms_window_s=window, frequency_Hz=frequency_Hz,
               meta={"seed": seed, "periods": periods, "scored_periods": scored_periods})

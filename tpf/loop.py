"""The closed-loop runner and its result object.

:func:`run` drives any :class:`~tpf.control.Controller` against any
:class:`~tpf.rig.Rig`. The controller sees only readings; when the rig can
report its true state (the virtual rig's ``snapshot``), the runner records it
beside the controller's view, for evaluation only.

:func:`tracking_run` sets up the paper's tracking experiment (section IV):
rest, then ``theta_d = -8 cos(2 pi f (t - 5)) + 8`` deg, for a number of
periods, and :meth:`RunResult.rms` scores it over the periodic response.
"""

from __future__ import annotations

import numbers
from collections.abc import Callable
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import paper
from .arrays import rows_array
from .control.factory import CONTROLLERS as FACTORY_CONTROLLERS, PAPER_CONTROLLERS, build_controller
from .control.interface import TRACE_FIELDS, Controller
from .control.pi import EstimatedTemperatureController
from .control.preview import SinusoidReference
from .errors import ParameterError
from .identify import IdentificationResult
from .control.estimate import EstimatorOptions
from .record import save_rrd
from .params import AngleModel, ControllerConfig, RigParams, ThermalModel
from .rig.interface import Rig
from .rig.virtual import VirtualRig
from .validate import check_run_request, check_seed

__all__ = ["RunResult", "run", "tracking_run", "make_controller", "CONTROLLERS", "TRAJECTORY_START_S",
           "DEFAULT_PERIODS", "SCORED_PERIODS"]

CONTROLLERS = PAPER_CONTROLLERS
TRAJECTORY_START_S = paper.TRAJECTORY_START_S
#: A tracking run lasts the 5 s rest plus this many periods ...
DEFAULT_PERIODS = 3
#: ... and is scored over its last this-many periods: the periodic response.
SCORED_PERIODS = 2


@dataclass(frozen=True)
class RunResult:
    """One closed-loop run: the controller's view, the rig's truth, and scores.

    Row ``k`` is the sample at ``time_s[k]``: readings and truth at that
    instant, and the command chosen then (held until the next row).

    Attributes
    ----------
    theta_d_deg, angle_deg, angle_true_deg
        Desired, measured (encoder) and true angle.
    dT_d_K, dT_est_K, dT_true_K
        Desired temperature rise (eq. 4), the controller's estimate, and the
        true rise of the fibre above its value at ``t_0``.
    fibre_true_C, wire_true_C
        True node temperatures of the active fibre.
    v_in_V, u_ff, u_fb
        Command (eq. 13) and its two parts [V^2].
    v_applied_V
        Drive the amplifier really applied over ``[t_k, t_{k+1}]``.
    R_ohm
        Heater resistance from eq. (14), as the controller measured it.
    fault
        Controller fault code per sample (0 none; see :mod:`tpf.control`).
    rms_window_s
        The scoring window ``(start, end)`` [s].
    """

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

    def scored_mask(self, window: tuple[float, float] | None = None) -> np.ndarray:
        """Boolean mask of the samples in ``window`` (default: the scoring window, :attr:`rms_window_s`)."""
        t0, t1 = self.rms_window_s if window is None else window
        mask = (self.time_s >= t0 - 1e-9) & (self.time_s <= t1 + 1e-9)
        if not mask.any():
            raise ParameterError(f"RMS window {t0}..{t1} s holds no samples")
        return mask

    def rms(self, window: tuple[float, float] | None = None, true_angle: bool = False) -> float:
        """RMS tracking error [deg] over the scoring window.

        The paper scores "the periodic response"; here the default window is
        the last :data:`SCORED_PERIODS` periods of the run, after the first
        period's transient. The error is measured angle (encoder) minus the
        desired angle, as on the paper's rig; ``true_angle=True`` uses the
        rig's true angle instead.
        """
        m = self.scored_mask(window)
        ang = self.angle_true_deg if true_angle else self.angle_deg
        return float(np.sqrt(np.mean((ang[m] - self.theta_d_deg[m]) ** 2)))

    def estimation_rms(self, window: tuple[float, float] | None = None) -> float:
        """RMS of estimated minus true fibre temperature rise [K] over the window."""
        m = self.scored_mask(window)
        return float(np.sqrt(np.mean((self.dT_est_K[m] - self.dT_true_K[m]) ** 2)))

    @property
    def max_fibre_temperature_C(self) -> float:
        return float(np.max(self.fibre_true_C))

    @property
    def saturated_fraction(self) -> float:
        """Share of commands at ``V_max`` (after the rest period)."""
        active = self.time_s >= TRAJECTORY_START_S
        return float(np.mean(self.v_in_V[active] >= self.v_max_V - 1e-12)) if active.any() else 0.0

    def phase_lag_s(self) -> float:
        """Delay [s] that best aligns the measured angle with the desired one in the window.

        Found by cross-correlation of the two (means removed). It measures a
        *delay*: an error that is lopsided over the period (late on the
        rise, on time on the fall) can leave it near zero, so read it with
        the error plot, not instead of it.
        """
        m = self.scored_mask(None)
        dt = float(self.time_s[1] - self.time_s[0])
        d = self.theta_d_deg[m] - self.theta_d_deg[m].mean()
        a = self.angle_deg[m] - self.angle_deg[m].mean()
        max_lag = int(min(len(d) // 2, round(10.0 / dt)))
        lags = np.arange(-max_lag // 4, max_lag + 1)
        corr = [np.dot(d[: len(d) - lag], a[lag:]) if lag >= 0 else np.dot(d[-lag:], a[: len(a) + lag])
                for lag in lags]
        return float(lags[int(np.argmax(corr))] * dt)

    def summary(self) -> dict[str, float]:
        """The ``track --json`` figures."""
        return {"rms_deg": self.rms(), "max_fibre_temperature_C": self.max_fibre_temperature_C,
                "saturated_fraction": self.saturated_fraction}

    def plot(self, axes=None, title: str | None = None):
        """The paper's Figs. 5-8 style: angle, temperature and input panels."""
        import matplotlib.pyplot as plt

        if axes is None:
            fig, axes = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True,
                                     gridspec_kw={"height_ratios": [2, 1.4, 1.2]})
        else:
            fig = axes[0].figure
        t = self.time_s
        ax = axes[0]
        ax.plot(t, self.theta_d_deg, color="k", lw=1.2, label="desired")
        ax.plot(t, self.angle_deg, color="C0", lw=1.0, label="measured (encoder)")
        w0, w1 = self.rms_window_s
        ax.axvspan(w0, w1, color="0.92", zorder=0, label="scored window")
        ax.set_ylabel("angle [deg]")
        ax.legend(loc="upper right", fontsize=8)
        ax.set_title(title or f"{self.controller}" + (f", f = {self.frequency_Hz:g} Hz" if self.frequency_Hz else "")
                     + f": RMS {self.rms():.3f} deg")
        ax = axes[1]
        ax.plot(t, self.dT_d_K, color="k", lw=1.0, label="desired")
        ax.plot(t, self.dT_est_K, color="C1", lw=0.8, label="estimated")
        ax.plot(t, self.dT_true_K, color="C3", lw=0.8, ls="--", label="true (fibre)")
        ax.set_ylabel("temperature rise [K]")
        ax.legend(loc="upper right", fontsize=8)
        ax = axes[2]
        ax.plot(t, self.v_in_V**2, color="C2", lw=0.8, label="$V_{in}^2$")
        ax.plot(t, self.u_fb, color="C4", lw=0.8, label="$u_{FB}$")
        if np.any(self.u_ff):
            ax.plot(t, self.u_ff, color="C5", lw=0.8, label="$u_{FF}$")
        ax.axhline(self.v_max_V**2, color="0.5", lw=0.6, ls=":")
        ax.set_ylim(-self.v_max_V**2, 2.0 * self.v_max_V**2)
        ax.set_ylabel("[V$^2$]")
        ax.set_xlabel("time [s]")
        ax.legend(loc="upper right", fontsize=8, ncol=3)
        fig.tight_layout()
        return fig

    def to_rerun(self, path, recording_id: str | None = None) -> None:
        """Write this run as a rerun recording (see :func:`tpf.record.save_rrd`)."""
        save_rrd(self, path, recording_id=recording_id)


def run(rig: Rig, controller: Controller, trajectory: Callable[[np.ndarray], np.ndarray] | np.ndarray,
        duration_s: float, rms_window_s: tuple[float, float] | None = None,
        frequency_Hz: float | None = None, v_max_V: float | None = None,
        meta: dict[str, Any] | None = None) -> RunResult:
    """Run ``controller`` against ``rig`` for ``duration_s`` and return the result.

    Parameters
    ----------
    rig
        Any :class:`~tpf.rig.Rig`. If it has ``snapshot()`` (the virtual rig),
        its true state is recorded too; otherwise those arrays are ``nan``.
    controller
        Any :class:`~tpf.control.Controller`.
    trajectory
        Desired angle [deg]: a function of time (vectorised) or an array with
        one value per sample.
    duration_s
        Length of the run; ``round(duration_s / dt)`` commands are issued.
    rms_window_s
        Scoring window; default the whole run.
    """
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
    reading = rig.reset()
    controller.reset(reading)
    angle = [0.0] * n
    cmd_a = [0.0] * n
    cmd_b = [0.0] * n
    truth = [None] * (n + 1) if snap is not None else None
    command = controller.command
    step = rig.step
    thd_list = thd.tolist()
    for k in range(n):
        angle[k] = reading.angle_deg
        if truth is not None:
            truth[k] = snap()
        va, vb = command(reading, thd_list[k])
        cmd_a[k] = va
        cmd_b[k] = vb
        reading = step(va, vb)
    if truth is not None:
        truth[n] = snap()
        tr = rows_array(truth, len(truth[0]))
        wire, fibre, ang_true = tr[:n, 0], tr[:n, 1], np.degrees(tr[:n, 4])
        v_applied = tr[1:, 5]
        extra = {"fibre_opposing_C": tr[:n, 3], "wire_opposing_C": tr[:n, 2], "v_applied_opposing_V": tr[1:, 6]}
    else:
        wire = fibre = ang_true = v_applied = np.full(n, np.nan)
        extra = {}
    tr_c = controller.trace()
    nanv = np.full(n, np.nan)

    def col(name: str) -> np.ndarray:
        v = tr_c.get(name)
        return v if v is not None and len(v) == n else nanv

    cfg = getattr(controller, "config", None)
    vmax = v_max_V if v_max_V is not None else (cfg.v_max_V if cfg is not None else float(np.max(cmd_a)))
    for key, val in tr_c.items():
        if key not in TRACE_FIELDS and len(val) == n:
            extra[key] = val
    return RunResult(
        controller=getattr(controller, "name", type(controller).__name__), frequency_Hz=frequency_Hz,
        time_s=t, theta_d_deg=thd, angle_deg=np.asarray(angle), angle_true_deg=ang_true,
        dT_true_K=fibre - fibre[0],
        fibre_true_C=fibre, wire_true_C=wire, v_in_V=np.asarray(cmd_a), v_in_opposing_V=np.asarray(cmd_b),
        v_applied_V=v_applied, **{field: col(key) for key, field in TRACE_FIELDS.items()},
        v_max_V=float(vmax), rms_window_s=rms_window_s or (0.0, float(t[-1])), extra=extra, meta=dict(meta or {}),
    )


def make_controller(kind: str, thermal: ThermalModel, angle: AngleModel, rig: Rig,
                    config: ControllerConfig | None = None, estimator_options: EstimatorOptions | None = None,
                    **kwargs) -> EstimatedTemperatureController:
    """Deprecated: use :class:`tpf.ControllerSpec` (or :func:`tpf.control.factory.build_controller`)."""
    warnings.warn("tpf.loop.make_controller is deprecated; use tpf.ControllerSpec.of(kind, ...).build(rig.bridge)",
                  DeprecationWarning, stacklevel=2)
    if kind not in CONTROLLERS:
        raise ParameterError(f"unknown controller {kind!r}: choose one of {', '.join(CONTROLLERS)}")
    return build_controller(kind, thermal, angle, rig, config=config, estimator_options=estimator_options, **kwargs)


def tracking_run(kind: str | Controller, frequency_Hz: float, thermal: IdentificationResult | ThermalModel | None = None,
                 angle: AngleModel | None = None, rig: Rig | None = None, rig_params: RigParams | None = None,
                 seed: int = 1, periods: int = DEFAULT_PERIODS, scored_periods: int = SCORED_PERIODS,
                 config: ControllerConfig | None = None, estimator_options: EstimatorOptions | None = None,
                 amplitude_deg: float = paper.TRAJECTORY_AMPLITUDE_DEG, **controller_kwargs) -> RunResult:
    """The paper's tracking experiment (section IV) on a rig (default: a fresh virtual rig).

    The run is the 5 s rest and ``periods`` periods of the trajectory; it is
    scored over the last ``scored_periods`` periods.

    Parameters
    ----------
    kind
        A name of :data:`tpf.control.factory.CONTROLLERS` (``"feedback"``, ``"proposed"``, ``"preview"``,
        ``"mpc"``, ...), or a controller object.
    frequency_Hz
        Trajectory frequency (0.03 and 0.06 Hz in the paper).
    thermal, angle
        The identification: an :class:`~tpf.identify.IdentificationResult`
        alone (``tracking_run(kind, f, ident, rig=...)``; every model the
        controller uses comes from it, the Kalman design from its records), or
        the identified eq. (7) and eq. (1) (then the Kalman controller needs
        ``design=`` or ``data=``). Required when ``kind`` is a name.
    rig, rig_params, seed
        The rig, or the parameters and noise seed of a virtual one (camera off:
        controllers never use it).
    """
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
    if rig is None:
        rig = VirtualRig(rig_params, seed=seed, camera=False)
    if isinstance(kind, str):
        if kind not in FACTORY_CONTROLLERS:
            raise ParameterError(f"unknown controller {kind!r}: choose one of {', '.join(FACTORY_CONTROLLERS)}")
        if isinstance(thermal, IdentificationResult):
            if angle is not None:
                raise ParameterError("pass either an IdentificationResult or (thermal, angle), not both")
            models: tuple = (thermal,)
        elif thermal is None or angle is None:
            raise ParameterError("tracking_run needs an IdentificationResult, or the identified thermal and "
                                 "angle models")
        else:
            models = (thermal, angle)
        controller = build_controller(kind, *models, rig, config=config,
                                      estimator_options=estimator_options, **controller_kwargs)
    else:
        controller = kind
    period = 1.0 / frequency_Hz
    duration = TRAJECTORY_START_S + periods * period
    window = (TRAJECTORY_START_S + (periods - scored_periods) * period, duration - rig.sample_period_s)

    trajectory = SinusoidReference(frequency_Hz, amplitude_deg, TRAJECTORY_START_S)
    return run(rig, controller, trajectory, duration, rms_window_s=window, frequency_Hz=frequency_Hz,
               meta={"seed": seed, "periods": periods, "scored_periods": scored_periods})

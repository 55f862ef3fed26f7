"""The achievable limit: the lowest RMS tracking error that any bounded input could reach.

For the paper's trajectory ``theta_d(t) = A - A cos(2 pi f t)`` (section IV),
the *bound* at frequency ``f`` is the optimal-control problem

``min over V^2(t) in [V_min^2, V_max^2]:  (1/T) integral_0^T (theta(t) - theta_d(t))^2 dt``

on the virtual rig's true, noise-free physics (:mod:`tpf.rig`: two thermal
nodes per fibre, Joule heating through ``R2`` with the copper law for
``R(T_w)``, mixed convection, radiation, lead and end conduction, and the
joint's angle ODE with temperature-softening stiffness), over the *periodic*
response: the state at the start of the period ``T = 1/f`` equals the state at
its end, so what is optimised is one period of a periodic steady state, the
paper's "periodic response". The DA board's quantisation, the amplifier's
current limit (never reached below 4 V) and all noise are left out. No
controller that keeps its command in ``[V_min, V_max]`` -- the paper's
eq. (13) -- can do better on the rig's periodic response, whatever it
measures, so every controller's RMS is reported as a ratio to this bound.

Two versions are solved:

* ``antagonistic=False``: only the active fibre is driven (the paper's
  experiments); the opposing fibre is undriven (``V = 0``) and stays at
  ambient, a passive torsion spring. This is the limit of every single-fibre
  controller (feedback-only, proposed, Kalman).
* ``antagonistic=True`` (the *antagonistic bound*): both fibres' ``V^2`` are
  free in ``[V_min^2, V_max^2]`` -- the limit of any antagonistic controller.

Transcription
-------------
A naive transcription (one decision per 10 ms sample) is slow: tens of
thousands of variables per frequency. Here

* the decision variable is ``V^2`` (the heating power is linear in it),
  piecewise constant over ``N = ceil(T / control_interval_s)`` equal
  intervals of about 0.2 s (the fastest time constant of the rig, the
  winding-fibre lag, is about 0.12 s in heat but the angle responds more
  slowly; see the grid study in the book);
* the ODE is integrated inside each interval by ``M`` fixed steps of
  classical Runge-Kutta (RK4, at most 0.05 s), with the squared error
  integrated as an extra quadrature state, and the intervals are joined by
  *multiple shooting*: the state at every interval boundary is a decision
  variable and continuity is an equality constraint, with the last one
  wrapping round to the first (periodicity);
* the interval map is one CasADi function mapped over all intervals, so its
  exact first and second derivatives are generated once; IPOPT solves the
  sparse nonlinear programme;
* a sweep is solved in order of frequency, each problem warm-started by the
  previous solution interpolated in phase.

The bound with a piecewise-constant input is the minimum over a subset of the
inputs a 10 ms controller could apply, so it can only be *above* the true
infimum; the grid study in the book shows it has converged to well within
the gaps to the controllers. The optimal inputs are validated on the
:class:`~tpf.rig.VirtualRig` itself (:func:`validate_on_rig`): played back
open loop on a noise-free rig, they give the bound's RMS.

The physics is the rig's, in its CasADi form (:mod:`tpf.rig.casadi`);
``tests/test_bound.py`` checks it against the rig's step to 1e-9 relative.

The stored bounds of the book's sweep are in ``book/data/bounds/bounds.json``,
made by ``python -m tpfbook bounds --force`` (which calls :func:`compute_bounds`).
The CasADi form of the physics is :mod:`tpf.rig.casadi`.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from tpf import ParameterError, Reading, RigParams, VirtualRig, paper, run
from tpf.errors import DataError, MissingFileError
from tpf.loop import TRAJECTORY_START_S
from tpf.rig.casadi import import_casadi, rig_rates_function, state_size
from tpf.rig.physics import FibreConstants, joint_rate
from tpf.progress import ProgressLike, open_bar
from tpf.safeio import atomic_write_bytes

from ._paths import book_data_path

# rig_rates_function and state_size are tpf.rig.casadi's (imported above).
__all__ = [
    "noise_free_params",
    "params_digest",
    "rest_state",
    "BoundSettings",
    "BoundResult",
    "BoundTable",
    "BoundSolver",
    "RigValidation",
    "InputSequence",
    "solve_bound",
    "compute_bounds",
    "validate_on_rig",
    "default_bounds_path",
    "load_bounds",
    "bound_rms",
    "SWEEP_FREQUENCIES",
    "EXTRA_FREQUENCIES",
]


def noise_free_params(params: RigParams | None = None) -> RigParams:
    """The rig with ideal instruments: no noise or offset, no encoder quantisation, a 48-bit DA board."""
    params = params if params is not None else RigParams()
    ins = replace(params.instruments, bridge_noise_V=0.0, bridge_offset_V=0.0, camera_noise_K=0.0,
                  camera_resolution_K=0.0, encoder_resolution_deg=0.0, dac_bits=48)
    return replace(params, instruments=ins)


def params_digest(params: RigParams | None = None) -> str:
    """SHA-256 (16 hex digits) of the rig's parameters, to tie stored results to a rig; without the damage
    temperature, and without the structure when it is the calibrated one."""
    params = params if params is not None else RigParams()
    values = asdict(params)
    values.pop("damage_C")
    if params.structure.is_default:
        del values["structure"]
    return hashlib.sha256(json.dumps(values, sort_keys=True, default=float).encode()).hexdigest()[:16]


def rest_state(params: RigParams | None = None) -> tuple[np.ndarray, float]:
    """The rig's state after ``reset()`` (:func:`rig_rates_function`'s ``x``; the angle where the joint's rate
    vanishes, ``phi = theta``) and that rest angle [deg], the encoder's zero."""
    params = params if params is not None else RigParams()
    rig = VirtualRig(params, camera=False)
    rig.reset()
    s = rig.state
    a, b = FibreConstants(params.active), FibreConstants(params.opposing)
    t0 = params.ambient_C
    th = (joint_rate(a, b, t0, s.fibre_C, s.fibre_opposing_C, 0.0, params.structure) * (a.b + b.b)
          / (a.stiffness(s.fibre_C, t0) + b.stiffness(s.fibre_opposing_C, t0)))
    x = [s.wire_C, s.fibre_C, s.wire_opposing_C, s.fibre_opposing_C, th] + [th] * params.structure.has_creep
    return np.array(x, dtype=float), float(np.degrees(th))

_DEG = 180.0 / math.pi
#: The book's sweep: 15 frequencies from 0.01 to 0.15 Hz.
SWEEP_FREQUENCIES: tuple[float, ...] = tuple(round(0.01 * k, 2) for k in range(1, 16))
#: Beyond the sweep, where the antagonistic bound passes 2 deg.
EXTRA_FREQUENCIES: tuple[float, ...] = (0.175, 0.2, 0.25)
#: The command that recomputes the stored ``book/data/bounds/bounds.json``.
RECOMPUTE_COMMAND = "python -m tpfbook bounds --force"
_SCHEMA = "tpf.bound/1"  # the stored format's name (kept when the module moved)


def default_bounds_path() -> Path:
    """The stored bounds of the book (``book/data/bounds/bounds.json``)."""
    return book_data_path("bounds", "bounds.json")


# --------------------------------------------------------------------------- settings
@dataclass(frozen=True)
class BoundSettings:
    """Grid, limits and solver settings of the optimal-control problem.

    Attributes
    ----------
    control_interval_s
        Target length of the intervals over which ``V^2`` is constant; the
        period is split into ``N = ceil(T / control_interval_s)`` equal ones.
    integration_step_s
        Largest RK4 step inside an interval; ``M = ceil(control_interval_s /
        integration_step_s)`` steps per interval.
    v_min_V, v_max_V
        The input limits of eq. (13) (paper: 0.1 and 4.0 V).
    amplitude_deg
        Trajectory amplitude ``A`` (paper: 8 deg, so 0 to 16 deg).
    smooth_K
        The natural-convection term has ``|T_w - T_a|^(1/6)``, whose
        derivative is infinite at ambient. The optimiser uses
        ``sqrt((T_w - T_a)^2 + smooth_K^2)`` instead: identical to the rig to
        1e-12 relative once the winding is a millikelvin above ambient.
    tol
        IPOPT's convergence tolerance.
    max_iter
        IPOPT's iteration limit.
    """

    control_interval_s: float = 0.2
    integration_step_s: float = 0.05
    v_min_V: float = 0.1
    v_max_V: float = 4.0
    amplitude_deg: float = paper.TRAJECTORY_AMPLITUDE_DEG
    smooth_K: float = 1e-6
    tol: float = 1e-9
    max_iter: int = 3000

    def __post_init__(self) -> None:
        for name in ("control_interval_s", "integration_step_s", "v_max_V", "amplitude_deg", "tol"):
            if not getattr(self, name) > 0:
                raise ParameterError(f"BoundSettings.{name} must be > 0, got {getattr(self, name)!r}")
        if not 0.0 <= self.v_min_V < self.v_max_V:
            raise ParameterError("BoundSettings: need 0 <= v_min_V < v_max_V")
        if not self.smooth_K >= 0 or not self.max_iter >= 1:
            raise ParameterError("BoundSettings: smooth_K must be >= 0 and max_iter >= 1")

    @property
    def steps_per_interval(self) -> int:
        return max(1, math.ceil(self.control_interval_s / self.integration_step_s - 1e-9))


# --------------------------------------------------------------------------- results
@dataclass(frozen=True)
class BoundResult:
    """One solved optimal-control problem: the bound at one frequency and its optimal input.

    Attributes
    ----------
    frequency_Hz
        Trajectory frequency.
    antagonistic
        Whether both fibres were driven.
    rms_deg
        The bound: RMS of ``theta - theta_d`` over the period [deg].
    time_s
        Interval boundaries ``t_0 = 0 .. t_N = T`` (phase of the trajectory: 0 at its trough).
    v2, v2_opposing
        Optimal ``V^2`` of the active and the opposing fibre on each interval
        [V^2] (``v2_opposing`` is 0 without antagonism).
    states
        State at every boundary, shape ``(N + 1, 5)``: ``T_w,A, T_f,A, T_w,B,
        T_f,B`` [degC] and the angle [deg] from the rig's rest (the encoder's zero).
    settings
        Grid and solver settings.
    status, iterations, solve_time_s
        IPOPT's return status, iterations and wall time (build included).
    """

    frequency_Hz: float
    antagonistic: bool
    rms_deg: float
    time_s: np.ndarray
    v2: np.ndarray
    v2_opposing: np.ndarray
    states: np.ndarray
    settings: BoundSettings
    status: str
    iterations: int
    solve_time_s: float

    @property
    def period_s(self) -> float:
        return 1.0 / self.frequency_Hz

    @property
    def success(self) -> bool:
        return self.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")

    @property
    def angle_deg(self) -> np.ndarray:
        return self.states[:, 4]

    def theta_d_deg(self, t_s: np.ndarray | None = None) -> np.ndarray:
        """Desired angle at phase times ``t_s`` (default: the boundaries)."""
        t = self.time_s if t_s is None else np.asarray(t_s, dtype=float)
        a = self.settings.amplitude_deg
        return a - a * np.cos(2.0 * np.pi * self.frequency_Hz * t)

    def sample_commands(self, t_s: np.ndarray, dt_s: float, phase_origin_s: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Drive voltages to hold over ``[t, t + dt]`` for each ``t`` of ``t_s`` (periodic in ``T``).

        Each sample gets the *mean* of the optimal ``V^2`` over its window
        (the heat it delivers is the same), then the square root. Times
        before ``phase_origin_s`` (the rest before the trajectory starts) are
        mapped by periodicity too.
        """
        t = np.asarray(t_s, dtype=float) - phase_origin_s
        lo, hi = self.settings.v_min_V**2, self.settings.v_max_V**2
        out = []
        for v2, driven in ((self.v2, True), (self.v2_opposing, self.antagonistic)):
            cum = np.concatenate([[0.0], np.cumsum(v2 * np.diff(self.time_s))])
            period, total = self.period_s, cum[-1]

            def integral(x):
                n = np.floor(x / period)
                return n * total + np.interp(x - n * period, self.time_s, cum)

            mean = (integral(t + dt_s) - integral(t)) / dt_s
            # (the stored solution is rounded to 8 digits: keep it inside the limits)
            out.append(np.sqrt(np.clip(mean, lo, hi)) if driven else np.zeros_like(mean))
        return out[0], out[1]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (arrays as lists, 8 significant digits)."""
        def arr(x):
            return [float(f"{v:.8g}") for v in np.asarray(x).ravel()]

        return {"frequency_Hz": self.frequency_Hz, "antagonistic": self.antagonistic, "rms_deg": self.rms_deg,
                "status": self.status, "iterations": self.iterations, "solve_time_s": round(self.solve_time_s, 3),
                "time_s": arr(self.time_s), "v2_V2": arr(self.v2), "v2_opposing_V2": arr(self.v2_opposing),
                "states": [arr(row) for row in self.states]}

    @classmethod
    def from_dict(cls, d: dict[str, Any], settings: BoundSettings) -> BoundResult:
        return cls(frequency_Hz=float(d["frequency_Hz"]), antagonistic=bool(d["antagonistic"]),
                   rms_deg=float(d["rms_deg"]), time_s=np.asarray(d["time_s"], dtype=float),
                   v2=np.asarray(d["v2_V2"], dtype=float), v2_opposing=np.asarray(d["v2_opposing_V2"], dtype=float),
                   states=np.asarray(d["states"], dtype=float), settings=settings, status=str(d["status"]),
                   iterations=int(d["iterations"]), solve_time_s=float(d["solve_time_s"]))

    def plot(self, axes=None, title: str | None = None):
        """Angle against the desired one, fibre temperatures, and the optimal ``V^2`` over one period."""
        import matplotlib.pyplot as plt

        if axes is None:
            fig, axes = plt.subplots(3, 1, figsize=(8, 6.5), sharex=True, gridspec_kw={"height_ratios": [2, 1.2, 1.2]})
        else:
            fig = axes[0].figure
        t = self.time_s
        tf = np.linspace(0.0, self.period_s, 400)
        ax = axes[0]
        ax.plot(tf, self.theta_d_deg(tf), color="k", lw=1.2, label="desired")
        ax.plot(t, self.angle_deg, color="C0", lw=1.2, label="optimal (rig physics)")
        ax.set_ylabel("angle [deg]")
        ax.legend(loc="upper right", fontsize=8)
        kind = "antagonistic bound" if self.antagonistic else "bound (one fibre)"
        ax.set_title(title or f"{kind}, f = {self.frequency_Hz:g} Hz: RMS {self.rms_deg:.3f} deg")
        ax = axes[1]
        ax.plot(t, self.states[:, 1], color="C3", lw=1.0, label="fibre A")
        if self.antagonistic:
            ax.plot(t, self.states[:, 3], color="C2", lw=1.0, label="fibre B (opposing)")
        ax.set_ylabel("fibre [degC]")
        ax.legend(loc="upper right", fontsize=8)
        ax = axes[2]
        ax.step(t, np.append(self.v2, self.v2[-1]), where="post", color="C3", lw=1.0, label="$V_A^2$")
        if self.antagonistic:
            ax.step(t, np.append(self.v2_opposing, self.v2_opposing[-1]), where="post", color="C2", lw=1.0,
                    label="$V_B^2$")
        ax.axhline(self.settings.v_max_V**2, color="0.5", lw=0.6, ls=":")
        ax.set_ylabel("[V$^2$]")
        ax.set_xlabel("phase time [s] (0 = trough of the trajectory)")
        ax.legend(loc="upper right", fontsize=8)
        fig.tight_layout()
        return fig


# --------------------------------------------------------------------------- the solver
class BoundSolver:
    """Builds the transcription once for a rig and settings, then solves it at any frequency.

    Parameters
    ----------
    params
        The rig (default: the calibrated one).
    settings
        See :class:`BoundSettings`.

    Notes
    -----
    State inside the optimiser is scaled: temperature rises above ambient
    [K] and the angle from the rig's rest [deg].
    """

    def __init__(self, params: RigParams | None = None, settings: BoundSettings | None = None) -> None:
        ca = self._ca = import_casadi()
        self.params = params if params is not None else RigParams()
        self.settings = settings if settings is not None else BoundSettings()
        s = self.settings
        self.ambient_C = float(self.params.ambient_C)
        self.rest_state, self.rest_angle_deg = rest_state(self.params)
        rates = rig_rates_function(self.params, s.smooth_K)
        ta = self.ambient_C
        self.nx = nx = state_size(self.params)
        # scaled dynamics and squared error, z = [rises (K), angle from rest (deg)] (and phi from rest, deg)
        z = ca.SX.sym("z", nx)
        u = ca.SX.sym("u", 2)
        t = ca.SX.sym("t")
        omega = ca.SX.sym("omega")
        angles = [(z[j] + self.rest_angle_deg) / _DEG for j in range(4, nx)]
        x = ca.vertcat(z[0] + ta, z[1] + ta, z[2] + ta, z[3] + ta, *angles)
        dx = rates(x, u, ta)
        dz = ca.vertcat(dx[0], dx[1], dx[2], dx[3], *[dx[j] * _DEG for j in range(4, nx)])
        amp = s.amplitude_deg
        err = z[4] - (amp - amp * ca.cos(omega * t))
        dyn = ca.Function("dyn", [z, u, t, omega], [dz, err * err])
        # one interval: M RK4 steps of the state and the quadrature
        m = s.steps_per_interval
        z0 = ca.SX.sym("z0", nx)
        t0 = ca.SX.sym("t0")
        length = ca.SX.sym("length")
        h = length / m
        zk, q = z0, 0.0
        for i in range(m):
            tk = t0 + i * h
            k1, l1 = dyn(zk, u, tk, omega)
            k2, l2 = dyn(zk + 0.5 * h * k1, u, tk + 0.5 * h, omega)
            k3, l3 = dyn(zk + 0.5 * h * k2, u, tk + 0.5 * h, omega)
            k4, l4 = dyn(zk + h * k3, u, tk + h, omega)
            zk = zk + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            q = q + h / 6.0 * (l1 + 2 * l2 + 2 * l3 + l4)
        self._interval = ca.Function("interval", [z0, u, t0, length, omega], [zk, q])

    # ------------------------------------------------------------------ helpers
    def grid(self, frequency_Hz: float) -> np.ndarray:
        """Interval boundaries over one period."""
        period = 1.0 / frequency_Hz
        n = max(4, math.ceil(period / self.settings.control_interval_s - 1e-9))
        return np.linspace(0.0, period, n + 1)

    def simulate(self, z0: np.ndarray, v2: np.ndarray, v2_opposing: np.ndarray, time_s: np.ndarray,
                 frequency_Hz: float) -> tuple[np.ndarray, float]:
        """Integrate the scaled state over the grid; return boundary states ``(N+1, 5)`` and the mean square error."""
        n = len(time_s) - 1
        acc = self._interval.mapaccum(n)  # single shooting: each interval starts where the last ended
        zs, q = acc(np.asarray(z0, dtype=float), np.vstack([v2, v2_opposing]), time_s[None, :-1],
                    np.diff(time_s)[None, :], np.full((1, n), 2.0 * np.pi * frequency_Hz))
        zs = zs.full().T
        return np.vstack([np.asarray(z0, dtype=float)[None, :], zs]), float(np.sum(q.full())) / (time_s[-1] - time_s[0])

    def _initial_guess(self, frequency_Hz: float, time_s: np.ndarray, antagonistic: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A cold start: ``V^2`` proportional to the desired angle a quarter-second ahead, periodic states by simulation."""
        s = self.settings
        lo, hi = s.v_min_V**2, s.v_max_V**2
        mid = 0.5 * (time_s[:-1] + time_s[1:])
        a = s.amplitude_deg
        thd = a - a * np.cos(2 * np.pi * frequency_Hz * (mid + 1.0))
        v2 = np.clip(hi * thd / (2.0 * a) * 1.1, lo, hi)
        v2b = np.full_like(v2, lo if antagonistic else 0.0)
        z = self._periodic_states(v2, v2b, time_s, frequency_Hz)
        return z, v2, v2b

    def _periodic_states(self, v2, v2b, time_s, frequency_Hz, periods: int | None = None) -> np.ndarray:
        """Boundary states after running the periodic input from rest until it repeats."""
        z0 = self.rest_state.copy()
        z0[:4] -= self.ambient_C
        z0[4:] = 0.0
        period = time_s[-1]
        periods = periods if periods is not None else max(3, math.ceil(40.0 / period))
        for _ in range(periods):
            zs, _ = self.simulate(z0, v2, v2b, time_s, frequency_Hz)
            z0 = zs[-1]
        return zs

    @staticmethod
    def _resample(prev: BoundResult, time_s: np.ndarray, ambient_C: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Warm start: a neighbouring solution interpolated in phase onto a new grid."""
        ph_new = time_s / time_s[-1]
        ph_old = prev.time_s / prev.time_s[-1]
        mid_new = 0.5 * (ph_new[:-1] + ph_new[1:])
        idx = np.clip(np.searchsorted(ph_old, mid_new, side="right") - 1, 0, len(prev.v2) - 1)
        v2, v2b = prev.v2[idx], prev.v2_opposing[idx]
        nx = prev.states.shape[1]
        z = np.empty((len(time_s), nx))
        for j in range(nx):
            z[:, j] = np.interp(ph_new, ph_old, prev.states[:, j])
        z[:, :4] -= ambient_C
        return z, v2, v2b

    # ------------------------------------------------------------------ solve
    def solve(self, frequency_Hz: float, antagonistic: bool = False, warm: BoundResult | None = None,
              verbose: bool = False) -> BoundResult:
        """Solve the periodic optimal-control problem at one frequency.

        Parameters
        ----------
        frequency_Hz
            Trajectory frequency [Hz].
        antagonistic
            Drive both fibres (the antagonistic bound) or the active one only.
        warm
            A solution at a neighbouring frequency (or the single-fibre one
            at this frequency) to start from; default a cold start.
        verbose
            Print IPOPT's iterations.
        """
        if not frequency_Hz > 0:
            raise ParameterError(f"frequency must be > 0 Hz, got {frequency_Hz}")
        ca = self._ca
        s = self.settings
        start = time.perf_counter()
        tgrid = self.grid(frequency_Hz)
        n = len(tgrid) - 1
        period = float(tgrid[-1])
        omega = 2.0 * np.pi * frequency_Hz
        if warm is not None:
            z_init, v2_init, v2b_init = self._resample(warm, tgrid, self.ambient_C)
            if antagonistic and not warm.antagonistic:
                v2b_init = np.full(n, s.v_min_V**2)
                # the opposing fibre at V_min: a few mK above ambient
                z_init[:, 2:4] = 0.0
        else:
            z_init, v2_init, v2b_init = self._initial_guess(frequency_Hz, tgrid, antagonistic)
        # decision variables: the states at the interval starts and V^2 on each interval; without
        # antagonism the opposing fibre is undriven and stays exactly at ambient (no variables)
        nx = self.nx
        zrows = ([0, 1, 2, 3, 4] if antagonistic else [0, 1, 4]) + ([5] if nx == 6 else [])
        urows = [0, 1] if antagonistic else [0]
        nz, nu = len(zrows), len(urows)
        Zf = ca.MX.sym("Z", nz, n)
        Uf = ca.MX.sym("U", nu, n)
        zero = ca.MX.zeros(1, n)
        Z = Zf if antagonistic else ca.vertcat(Zf[0, :], Zf[1, :], zero, zero, *[Zf[j, :] for j in range(2, nz)])
        U = Uf if antagonistic else ca.vertcat(Uf, zero)
        zend, q = self._interval.map(n)(Z, U, ca.DM(tgrid[:-1]).T, ca.DM(np.diff(tgrid)).T, omega)
        zend = ca.vertcat(*[zend[r, :] for r in zrows])
        gaps = zend - ca.horzcat(Zf[:, 1:], Zf[:, :1])  # continuity, and periodicity for the last interval
        objective = ca.sum2(q) / period
        w = ca.veccat(Zf, Uf)
        lo, hi = s.v_min_V**2, s.v_max_V**2
        ceiling = self.params.safe_ceiling_C - self.ambient_C
        lbz = np.array([-1.0, -1.0, -1.0, -1.0, -90.0, -90.0])[zrows]
        ubz = np.array([ceiling, ceiling, ceiling, ceiling, 90.0, 90.0])[zrows]
        lbw = np.concatenate([np.tile(lbz, n), np.full(nu * n, lo)])
        ubw = np.concatenate([np.tile(ubz, n), np.full(nu * n, hi)])
        w0 = np.concatenate([z_init[:n][:, zrows].ravel(), np.vstack([v2_init, v2b_init])[urows].T.ravel()])
        w0 = np.clip(w0, lbw, ubw)
        opts = {"ipopt.tol": s.tol, "ipopt.max_iter": s.max_iter, "ipopt.print_level": 5 if verbose else 0,
                "print_time": verbose, "ipopt.sb": "yes", "ipopt.mu_strategy": "adaptive"}
        if warm is not None:
            opts.update({"ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-8,
                         "ipopt.warm_start_mult_bound_push": 1e-8, "ipopt.mu_init": 1e-5})
        solver = ca.nlpsol("bound", "ipopt", {"x": w, "f": objective, "g": ca.vec(gaps)}, opts)
        sol = solver(x0=w0, lbx=lbw, ubx=ubw, lbg=0.0, ubg=0.0)
        stats = solver.stats()
        wopt = sol["x"].full().ravel()
        zopt = np.zeros((n, nx))
        zopt[:, zrows] = wopt[: nz * n].reshape((n, nz))
        uopt = np.zeros((n, 2))
        uopt[:, urows] = np.clip(wopt[nz * n:].reshape((n, nu)), lo, hi)
        states = np.vstack([zopt, zopt[:1]])
        states[:, :4] += self.ambient_C
        mse = float(sol["f"])
        return BoundResult(frequency_Hz=float(frequency_Hz), antagonistic=bool(antagonistic),
                           rms_deg=math.sqrt(max(mse, 0.0)), time_s=tgrid, v2=uopt[:, 0].copy(),
                           v2_opposing=uopt[:, 1].copy(), states=states, settings=s,
                           status=str(stats.get("return_status", "")), iterations=int(stats.get("iter_count", -1)),
                           solve_time_s=time.perf_counter() - start)


def solve_bound(frequency_Hz: float, antagonistic: bool = False, params: RigParams | None = None,
                settings: BoundSettings | None = None, warm: BoundResult | None = None) -> BoundResult:
    """Solve one bound (see :class:`BoundSolver`): the convenience one-shot call."""
    return BoundSolver(params, settings).solve(frequency_Hz, antagonistic=antagonistic, warm=warm)


# --------------------------------------------------------------------------- a sweep of bounds
@dataclass(frozen=True)
class BoundTable:
    """Bounds over a sweep of frequencies, with the metadata that ties them to a rig and a grid.

    Attributes
    ----------
    frequency_Hz
        The frequencies, ascending.
    single, antagonistic
        One :class:`BoundResult` per frequency for each problem
        (``antagonistic`` may be empty).
    meta
        Rig digest and summary, settings, solver versions, the command that
        recomputes the table, and timings.
    """

    frequency_Hz: np.ndarray
    single: tuple[BoundResult, ...]
    antagonistic: tuple[BoundResult, ...]
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def settings(self) -> BoundSettings:
        return BoundSettings(**self.meta["settings"])

    @property
    def rms_deg(self) -> np.ndarray:
        """The single-fibre bound at each frequency [deg]."""
        return np.array([r.rms_deg for r in self.single])

    @property
    def antagonistic_rms_deg(self) -> np.ndarray:
        """The antagonistic bound at each frequency [deg] (``nan`` where not computed)."""
        if not self.antagonistic:
            return np.full(len(self.frequency_Hz), np.nan)
        return np.array([r.rms_deg for r in self.antagonistic])

    def result(self, frequency_Hz: float, antagonistic: bool = False) -> BoundResult:
        """The stored solution nearest to ``frequency_Hz`` (must be within 1e-9 Hz)."""
        seq = self.antagonistic if antagonistic else self.single
        for r in seq:
            if abs(r.frequency_Hz - frequency_Hz) < 1e-9:
                return r
        raise KeyError(f"no stored {'antagonistic ' if antagonistic else ''}bound at {frequency_Hz} Hz")

    def to_json(self) -> dict[str, Any]:
        return {"schema": _SCHEMA, "meta": self.meta, "frequency_Hz": [float(f) for f in self.frequency_Hz],
                "rms_deg": {"bound": [r.rms_deg for r in self.single],
                            "antagonistic_bound": [r.rms_deg for r in self.antagonistic]},
                "solutions": {"bound": [r.to_dict() for r in self.single],
                              "antagonistic_bound": [r.to_dict() for r in self.antagonistic]}}

    def save(self, path: str | Path, force: bool = False) -> Path:
        """Write the table as JSON with :func:`tpf.safeio.atomic_write_bytes` (atomic; an existing file is
        replaced only with ``force``, and only if it is a regular file)."""
        data = (json.dumps(self.to_json(), separators=(",", ":")) + "\n").encode("utf-8")
        return atomic_write_bytes(path, data, force=force, make_parents=True)

    @classmethod
    def from_json(cls, obj: dict[str, Any]) -> BoundTable:
        if obj.get("schema") != _SCHEMA:
            raise ParameterError(f"not a tpf bound table (schema {obj.get('schema')!r})")
        settings = BoundSettings(**obj["meta"]["settings"])
        sols = obj["solutions"]
        return cls(frequency_Hz=np.asarray(obj["frequency_Hz"], dtype=float),
                   single=tuple(BoundResult.from_dict(d, settings) for d in sols["bound"]),
                   antagonistic=tuple(BoundResult.from_dict(d, settings) for d in sols["antagonistic_bound"]),
                   meta=obj["meta"])

    def plot(self, ax=None, controllers: dict[str, Sequence[float]] | None = None):
        """The bounds against frequency, with controllers' RMS if given (``{name: rms per frequency}``)."""
        import matplotlib.pyplot as plt

        if ax is None:
            fig, ax = plt.subplots(figsize=(7.5, 4.2))
        else:
            fig = ax.figure
        f = self.frequency_Hz
        ax.plot(f, self.rms_deg, "k-o", ms=3, lw=1.5, label="bound, one fibre")
        if self.antagonistic:
            ax.plot(f, self.antagonistic_rms_deg, "k--s", ms=3, lw=1.2, label="bound, antagonistic")
        for i, (name, rms) in enumerate((controllers or {}).items()):
            ax.plot(f[: len(rms)], rms, "-o", ms=3, lw=1.0, color=f"C{i}", label=name)
        ax.axhline(2.0, color="0.6", ls=":", lw=0.8)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel("RMS error [deg]")
        ax.legend(fontsize=8)
        fig.tight_layout()
        return fig


def _meta(params: RigParams, settings: BoundSettings) -> dict[str, Any]:
    import casadi

    return {
        "description": "Lowest RMS tracking error any input in [V_min, V_max] reaches on the virtual rig's "
                       "noise-free physics, over the periodic response (tpfbook.bounds). Simulated rig.",
        "command": RECOMPUTE_COMMAND,
        "function": "tpfbook.bounds.compute_bounds",
        "rig_params_sha256_16": params_digest(params),
        "rig_summary": {"ambient_C": params.ambient_C, "chamber_air_speed_m_per_s": params.chamber_air_speed_m_per_s,
                        "R2_ohm": params.bridge.R2_ohm, "safe_ceiling_C": params.safe_ceiling_C,
                        "heater_resistance_ohm": params.active.heater_resistance_ohm,
                        "torque_coefficient_Nm_per_K": params.active.torque_coefficient_Nm_per_K},
        "settings": asdict(settings),
        "steps_per_interval": settings.steps_per_interval,
        "casadi_version": casadi.__version__,
        "trajectory": "theta_d = A - A cos(2 pi f t), one period of the periodic steady state",
    }


def compute_bounds(frequencies: Sequence[float] = SWEEP_FREQUENCIES + EXTRA_FREQUENCIES, params: RigParams | None = None,
                   settings: BoundSettings | None = None, antagonistic: bool = True,
                   progress: Callable[[str], None] | None = None, bar: ProgressLike = None) -> BoundTable:
    """Solve the bound (and the antagonistic bound) at every frequency, warm-starting along the sweep.

    Parameters
    ----------
    frequencies
        Frequencies [Hz]; solved in ascending order.
    params, settings
        The rig and the transcription (defaults: calibrated rig, :class:`BoundSettings`).
    antagonistic
        Also solve the antagonistic bound at each frequency (warm-started from
        the previous antagonistic solution, the first from the single-fibre one).
    progress
        Called with a line of text after each solve (e.g. ``print``).
    bar
        A progress bar over the solves: ``None`` (silent), ``True`` (tqdm) or a
        factory (:mod:`tpf.progress`).
    """
    params = params if params is not None else RigParams()
    solver = BoundSolver(params, settings)
    freqs = np.sort(np.asarray(list(frequencies), dtype=float))
    single: list[BoundResult] = []
    both: list[BoundResult] = []
    start = time.perf_counter()
    meter = open_bar(bar, len(freqs) * (2 if antagonistic else 1), "bound", unit="solve")
    for f in freqs:
        r = solver.solve(float(f), antagonistic=False, warm=single[-1] if single else None)
        if not r.success:  # retry cold
            r = solver.solve(float(f), antagonistic=False)
        single.append(r)
        meter.set_postfix_str(f"{f:.3f} Hz: {r.rms_deg:.3f} deg")
        meter.update(1)
        if progress:
            progress(f"bound {f:.3f} Hz: {r.rms_deg:.4f} deg ({r.status}, {r.iterations} it, {r.solve_time_s:.1f} s)")
        if antagonistic:
            r2 = solver.solve(float(f), antagonistic=True, warm=both[-1] if both else r)
            if not r2.success:
                r2 = solver.solve(float(f), antagonistic=True, warm=r)
            both.append(r2)
            meter.set_postfix_str(f"{f:.3f} Hz antagonistic: {r2.rms_deg:.3f} deg")
            meter.update(1)
            if progress:
                progress(f"antagonistic bound {f:.3f} Hz: {r2.rms_deg:.4f} deg "
                         f"({r2.status}, {r2.iterations} it, {r2.solve_time_s:.1f} s)")
    meter.close()
    meta = _meta(params, solver.settings)
    meta["total_time_s"] = round(time.perf_counter() - start, 1)
    return BoundTable(frequency_Hz=freqs, single=tuple(single), antagonistic=tuple(both), meta=meta)


def load_bounds(path: str | Path | None = None, params: RigParams | None = None, check: bool = True) -> BoundTable:
    """Read a stored :class:`BoundTable` (default: the stored ``book/data/bounds/bounds.json``).

    With ``check`` (default), refuse a table made for a different rig
    (its parameter digest differs from ``params``'s).
    """
    path = Path(path) if path is not None else default_bounds_path()
    try:
        text = Path(path).read_text()
    except FileNotFoundError:
        raise MissingFileError(f"{path}: no stored bounds; compute them with `{RECOMPUTE_COMMAND}`") from None
    try:
        table = BoundTable.from_json(json.loads(text))
    except (ValueError, KeyError, TypeError) as exc:
        raise DataError(f"{path}: not a table of bounds ({exc})") from None
    if check:
        want = params_digest(params)
        if table.meta.get("rig_params_sha256_16") != want:
            raise ParameterError(f"{path}: stored bounds are for another rig "
                                 f"(digest {table.meta.get('rig_params_sha256_16')}, this rig {want}); "
                                 f"recompute with `{RECOMPUTE_COMMAND}`")
    return table


def bound_rms(frequencies: Sequence[float], antagonistic: bool = False, table: BoundTable | None = None,
              params: RigParams | None = None, settings: BoundSettings | None = None) -> np.ndarray:
    """The bound [deg] at each frequency: the stored value where ``table`` has it, solved otherwise.

    Parameters
    ----------
    frequencies
        Frequencies [Hz].
    antagonistic
        The antagonistic bound instead of the single-fibre one.
    table
        Stored bounds (default: :func:`load_bounds` for ``params``, if the
        file exists and matches the rig).
    params, settings
        The rig and transcription for the frequencies not in the table.
        (With a ``table`` the settings are the table's.)
    """
    if table is None:
        try:
            table = load_bounds(params=params)
        except (OSError, ParameterError):
            table = None
    out = []
    solver: BoundSolver | None = None
    for f in frequencies:
        try:
            if table is None:
                raise KeyError(f)
            out.append(table.result(float(f), antagonistic).rms_deg)
        except KeyError:
            if solver is None:
                solver = BoundSolver(params, table.settings if table is not None else settings)
            warm = None
            if table is not None:
                seq = table.antagonistic if antagonistic else table.single
                if seq:
                    warm = min(seq, key=lambda r: abs(r.frequency_Hz - f))
            r = solver.solve(float(f), antagonistic=antagonistic, warm=warm)
            if not r.success:
                r = solver.solve(float(f), antagonistic=antagonistic)
            out.append(r.rms_deg)
    return np.asarray(out, dtype=float)


# --------------------------------------------------------------------------- validation on the rig
class InputSequence:
    """A controller that plays back precomputed drives, open loop (implements :class:`~tpf.control.Controller`).

    Parameters
    ----------
    v_in, v_in_opposing
        One drive per command [V].
    name
        Name for the run's result.
    """

    def __init__(self, v_in: np.ndarray, v_in_opposing: np.ndarray, name: str = "optimal input") -> None:
        self._va = np.asarray(v_in, dtype=float).tolist()
        self._vb = np.asarray(v_in_opposing, dtype=float).tolist()
        if len(self._va) != len(self._vb):
            raise ParameterError("v_in and v_in_opposing must have the same length")
        self.name = name
        self._k = 0

    def reset(self, first: Reading) -> None:
        self._k = 0

    def command(self, reading: Reading, theta_d_deg: float) -> tuple[float, float]:
        k = self._k
        if k >= len(self._va):
            raise ParameterError("InputSequence ran out of commands")
        self._k = k + 1
        return self._va[k], self._vb[k]

    def trace(self) -> dict[str, np.ndarray]:
        return {}


@dataclass(frozen=True)
class RigValidation:
    """The optimal input played back on the noise-free virtual rig.

    Attributes
    ----------
    bound_rms_deg
        The optimiser's RMS.
    rig_rms_deg
        RMS of the rig's true angle against the desired one over the last period.
    run
        The rig run (:class:`~tpf.loop.RunResult`; its ``.plot()`` works).
    """

    bound_rms_deg: float
    rig_rms_deg: float
    run: Any

    @property
    def relative_difference(self) -> float:
        return abs(self.rig_rms_deg - self.bound_rms_deg) / self.bound_rms_deg

    def plot(self, axes=None):
        return self.run.plot(axes=axes, title=f"optimal input on the rig: RMS {self.rig_rms_deg:.3f} deg "
                                              f"(bound {self.bound_rms_deg:.3f})")


def validate_on_rig(result: BoundResult, params: RigParams | None = None, settle_s: float = 60.0) -> RigValidation:
    """Play the optimal input back, open loop, on a noise-free :class:`~tpf.rig.VirtualRig`.

    The input starts at ``t = 0`` from the rig's rest, already in phase with
    the trajectory (whose trough is at 5 s, as in :func:`tpf.loop.tracking_run`),
    and repeats for enough periods (at least ``settle_s`` and three periods)
    for the rig to settle into its periodic response; the RMS is taken over
    the last period, on the true angle.
    """
    params = noise_free_params(params)
    rig = VirtualRig(params, seed=0, camera=False)
    dt = rig.sample_period_s
    period = result.period_s
    periods = max(3, math.ceil(settle_s / period) + 1)
    duration = TRAJECTORY_START_S + periods * period
    n = int(round(duration / dt))
    t = np.arange(n) * dt
    va, vb = result.sample_commands(t, dt, phase_origin_s=TRAJECTORY_START_S)
    ctrl = InputSequence(va, vb if result.antagonistic else np.zeros(n))
    window = (TRAJECTORY_START_S + (periods - 1) * period, duration - dt)
    amp = result.settings.amplitude_deg

    def trajectory(tt):
        # periodic from t = 0 (the rest is not scored)
        return amp - amp * np.cos(2.0 * np.pi * result.frequency_Hz * (tt - TRAJECTORY_START_S))

    res = run(rig, ctrl, trajectory, duration, rms_window_s=window, frequency_Hz=result.frequency_Hz,
              v_max_V=result.settings.v_max_V, meta={"bound": result.rms_deg})
    return RigValidation(bound_rms_deg=result.rms_deg, rig_rms_deg=res.rms(true_angle=True), run=res)

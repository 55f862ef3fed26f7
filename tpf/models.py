"""The paper's equations, section II and eq. (14), each written once. ``theta`` in radians, ``dT`` the rise [K] above
the start, ``dR = R - R_o``, ``V`` in eqs. (6)-(8) the voltage across R2 and ``dV2 = V^2 - V_o^2``. The ``_jit`` twins
are the same source compiled for the kernels."""

from __future__ import annotations

import math

import numpy as np

from ._jit import njit_cached
from .errors import ParameterError
from .params import AngleModel, Bridge, ThermalModel, expect

__all__ = ["angle_transfer_function", "angle_inverse_coefficients", "AngleInverse", "MAX_DESIRED_ANGLE_RAD",
           "simulate_angle", "AngleDynamics", "first_order_recursion", "power_partials", "thermal_model_from_physics",
           "thermal_step", "simulate_thermal", "thermal_inverse", "feedforward_input", "saturate", "r2_voltage",
           "heater_power", "bridge_output", "bridge_resistance", "angle_inverse_step", "thermal_rise", "inverse_terms",
           "resistance_from_bridge", "saturate_scalar", "angle_inverse_step_jit", "thermal_rise_jit",
           "inverse_terms_jit", "resistance_from_bridge_jit", "drive_scale", "drive_scale_jit"]


def angle_inverse_step(a1, a2, a3, dT_prev, theta, theta_prev):
    """Eq. (4): ``dT_k = a1 dT_{k-1} + a2 theta_k - a3 theta_{k-1}``."""
    return a1 * dT_prev + a2 * theta - a3 * theta_prev


def thermal_rise(b1, b2, b3, b4, b5, dT_prev, dR, dV2):
    """Eq. (7): ``dT_k = b1 dT_{k-1} + b2 dR + b3 dV2 + b4 dR^2 + b5 dR dV2``."""
    return b1 * dT_prev + b2 * dR + b3 * dV2 + b4 * dR * dR + b5 * dR * dV2


def inverse_terms(b1, b2, b3, b4, b5, dT, dT_prev, dR):
    """Eq. (8) as ``(numerator, denominator)``: ``dV2 = (dT - b1 dT_prev - dR (b2 + b4 dR)) / (b3 + b5 dR)``."""
    return dT - b1 * dT_prev - dR * (b2 + b4 * dR), b3 + b5 * dR


def resistance_from_bridge(v_out, v_e, R2, R3, R4):
    """Eq. (14): ``R_TPF = (R4 V_e - 2 R3 V_out) / (2 R3 V_out + R4 V_e) R2`` (no check of the denominator)."""
    return (R4 * v_e - 2.0 * R3 * v_out) / (2.0 * R3 * v_out + R4 * v_e) * R2


def drive_scale(R, R2):
    """Eq. (11)'s factor ``((R + R2)/R2)^2``: a squared R2 voltage as a squared drive."""
    scale = (R + R2) / R2
    return scale * scale


angle_inverse_step_jit = njit_cached(angle_inverse_step)
drive_scale_jit = njit_cached(drive_scale)
thermal_rise_jit = njit_cached(thermal_rise)
inverse_terms_jit = njit_cached(inverse_terms)
resistance_from_bridge_jit = njit_cached(resistance_from_bridge)


@njit_cached
def saturate_scalar(vd2, v_min, v_max):
    """Eq. (13) for one float, unchecked (see :func:`saturate`)."""
    if vd2 > v_max * v_max:
        return v_max
    if vd2 > v_min * v_min:
        v = math.sqrt(vd2)
        return v if v > v_min else v_min  # a V_min so small that V_min^2 underflows
    return v_min


def angle_transfer_function(model: AngleModel):
    """Eq. (2): ``G(s) = (c/b) / (s + k_s/b)``, rise [K] to angle [rad] (the linear eq. 1 only)."""
    if not model.is_linear:
        raise ParameterError("eq. (2) is the transfer function of the paper's linear eq. (1); "
                             "an AngleModel with softening_per_K > 0 has none")
    from scipy import signal

    return signal.TransferFunction([model.c / model.b], [1.0, model.k_s / model.b])


def angle_inverse_coefficients(model: AngleModel, tau_s: float, dt_s: float) -> tuple[float, float, float]:
    """``a1, a2, a3`` of eq. (4), eq. (3) discretised by backward difference, for the linear eq. (1)."""
    expect(model, AngleModel, "the angle model (eq. 1)")
    if not tau_s > 0 or not dt_s > 0:
        raise ParameterError(f"tau_s and dt_s must be > 0, got tau_s={tau_s}, dt_s={dt_s}")
    if not model.is_linear:
        raise ParameterError("eq. (4) inverts the paper's linear eq. (1); an AngleModel with softening_per_K > 0 "
                             "is for simulate_angle and the predictive controllers (preview, mpc)")
    denom = tau_s + dt_s
    return tau_s / denom, (model.b + model.k_s * dt_s) / (model.c * denom), model.b / (model.c * denom)


#: Largest desired angle :class:`AngleInverse` accepts [rad]: half a turn (more is degrees passed as radians).
MAX_DESIRED_ANGLE_RAD = math.pi
_DEG = math.pi / 180.0


class AngleInverse:
    """Eq. (4) as a running filter: desired angle [rad] (:meth:`step`, :meth:`run`; degrees: :meth:`step_deg`,
    :meth:`run_deg`) in, desired rise [K] out."""

    __slots__ = ("a1", "a2", "a3", "_dT", "_theta")

    def __init__(self, model: AngleModel, tau_s: float, dt_s: float) -> None:
        self.a1, self.a2, self.a3 = angle_inverse_coefficients(model, tau_s, dt_s)
        self.reset()

    def reset(self, theta0_rad: float = 0.0, dT0_K: float = 0.0) -> None:
        """Start from ``theta_{-1} = theta0`` and ``dT_{-1} = dT0``."""
        self._theta, self._dT = theta0_rad, dT0_K

    def step(self, theta_rad: float) -> float:
        """Advance one sample with the desired angle ``theta_k`` [rad]; return ``dT_k`` [K]."""
        if not -MAX_DESIRED_ANGLE_RAD <= theta_rad <= MAX_DESIRED_ANGLE_RAD:
            _refuse_angle(theta_rad, "step")
        self._dT = dT = angle_inverse_step(self.a1, self.a2, self.a3, self._dT, theta_rad, self._theta)
        self._theta = theta_rad
        return dT

    step_rad = step  #: :meth:`step` by a name that says its unit

    def step_deg(self, theta_deg: float) -> float:
        """:meth:`step` with the desired angle in degrees (as trajectories and results give it)."""
        return self.step(theta_deg * _DEG)

    def run(self, theta_rad: np.ndarray) -> np.ndarray:
        """Filter a whole sequence [rad] from rest (eq. 4 applied recursively); returns ``dT`` [K]."""
        theta = np.asarray(theta_rad, dtype=float)
        if theta.size and not np.max(np.abs(theta)) <= MAX_DESIRED_ANGLE_RAD:
            _refuse_angle(float(theta.flat[np.argmax(~(np.abs(theta) <= MAX_DESIRED_ANGLE_RAD))]), "run")
        from scipy import signal

        return signal.lfilter([self.a2, -self.a3], [1.0, -self.a1], theta)

    run_rad = run  #: :meth:`run` by a name that says its unit

    def run_deg(self, theta_deg: np.ndarray) -> np.ndarray:
        """:meth:`run` with the desired angles in degrees."""
        return self.run(np.radians(np.asarray(theta_deg, dtype=float)))


def _refuse_angle(theta_rad: float, method: str) -> None:
    raise ParameterError(f"AngleInverse.{method} takes the desired angle in radians: {theta_rad!r} rad "
                         f"({math.degrees(theta_rad):.0f} deg) is beyond half a turn, not a desired angle of this "
                         f"actuator; degrees go to AngleInverse.{method}_deg")


def simulate_angle(model: AngleModel, dT_K: np.ndarray, dt_s: float, theta0_rad: float = 0.0) -> np.ndarray:
    """Angle [rad] of eq. (1) (or a nonlinear :class:`~tpf.params.AngleModel`) under a rise sequence, by backward
    difference from ``theta_{-1} = theta0``."""
    dT = np.asarray(dT_K, dtype=float)
    if not model.is_linear:
        den = model.b + model.k_s * dt_s * model.stiffness_factor(dT)
        torque = dT + model.quadratic_per_K * dT * dT if model.quadratic_per_K != 0.0 else dT
        out = first_order_recursion(model.b / den, (model.c * dt_s / den) * torque, float(theta0_rad))
        if model.has_slow_mode:  # the slow mode's angle, added
            tau = model.slow_time_s
            out = out + first_order_recursion(np.full(len(dT), tau / (tau + dt_s)),
                                              (model.slow_gain_rad_per_K * dt_s / (tau + dt_s)) * dT)
        return out
    den = model.b + model.k_s * dt_s
    pole = model.b / den
    from scipy import signal

    return signal.lfilter([model.c * dt_s / den], [1.0, -pole], dT, zi=np.array([pole * theta0_rad]))[0]


class AngleDynamics:
    """An :class:`~tpf.params.AngleModel` in discrete time [deg] for the predictive controllers (preview, MPC). The
    state is ``(theta_1, theta_2)``, eq. (1)'s angle and the slow mode's; the angle is their sum."""

    def __init__(self, model: AngleModel, dt_s: float) -> None:
        if not dt_s > 0:
            raise ParameterError(f"dt_s must be > 0, got {dt_s}")
        self.model = m = model
        self.dt_s = float(dt_s)
        # eq. (1) by backward difference in degrees: theta_k = (b theta_{k-1} + c' dt f(dT_k)) / (b + k_s dt s_k)
        self._ang = (m.b, math.degrees(m.c) * dt_s, m.k_s * dt_s, m.softening_per_K, m.quadratic_per_K)
        tau = m.slow_time_s
        self._slow = (tau / (tau + dt_s), math.degrees(m.slow_gain_rad_per_K) * dt_s / (tau + dt_s))

    def initial_state(self) -> tuple[float, float]:
        """The state at rest: no rise, no angle."""
        return (0.0, 0.0)

    def step(self, state: tuple[float, float], dT: float) -> tuple[float, float]:
        """The state one sample later under the rise ``dT`` [K]; the angle is ``sum(state)`` [deg]."""
        b, cdt, kdt, beta, q = self._ang
        th1 = (b * state[0] + cdt * (dT + q * dT * dT if q else dT)) / (b + kdt * (1.0 - beta * dT))
        if not self.model.has_slow_mode:
            return (th1, 0.0)
        pole, gain = self._slow
        return (th1, pole * state[1] + gain * dT)

    def predict(self, state: tuple[float, float], dT_bar: np.ndarray, S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The angle [deg] along the planned rise ``dT_bar`` and ``G = d theta / d u`` for ``S``, the rise per unit input."""
        b, cdt, kdt, beta, q = self._ang
        den = b + kdt * (1.0 - beta * dT_bar)
        pole = b / den
        torque, slope = (dT_bar + q * dT_bar * dT_bar, 1.0 + 2.0 * q * dT_bar) if q else (dT_bar, 1.0)
        theta_bar = first_order_recursion(pole, cdt * torque / den, state[0])
        G = first_order_recursion(pole, ((cdt * slope + kdt * beta * theta_bar) / den)[:, None] * S)
        if self.model.has_slow_mode:
            p2, g2 = self._slow
            poles = np.full(len(dT_bar), p2)
            theta_bar = theta_bar + first_order_recursion(poles, g2 * dT_bar, state[1])
            G = G + first_order_recursion(poles, g2 * S)
        return theta_bar, G

    def inverse_rise(self, theta_d_rad, rate_rad_s, slow_rad=0.0):
        """The rise [K] that holds ``theta_d`` [rad] at ``rate`` [rad/s]: eq. (1) solved for ``dT``."""
        m = self.model
        th, dth = theta_d_rad, rate_rad_s
        if m.quadratic_per_K == 0.0 and not m.has_slow_mode:
            return (m.b * dth + m.k_s * th) / (m.c + m.k_s * m.softening_per_K * th)
        th1 = th - slow_rad
        A = m.c * m.quadratic_per_K
        B = m.c + m.b * m.slow_gain_rad_per_K / m.slow_time_s + m.k_s * m.softening_per_K * th1
        C = -(m.b * dth + m.b * slow_rad / m.slow_time_s + m.k_s * th1)
        if A == 0.0:
            return -C / B
        disc = np.maximum(B * B - 4.0 * A * C, 0.0)
        return 2.0 * (-C) / (B + np.sqrt(disc))  # the root near -C/B, written without cancellation

    def slow_next(self, slow_rad: float, dT: float) -> float:
        """The slow mode's angle [rad] one sample later under the rise ``dT`` [K] (backward difference)."""
        pole, _ = self._slow
        return pole * slow_rad + (1.0 - pole) * self.model.slow_gain_rad_per_K * dT


def first_order_recursion(pole: np.ndarray, drive: np.ndarray, y0=0.0) -> np.ndarray:
    """``y_k = pole_k y_{k-1} + drive_k`` from ``y_{-1} = y0`` (compiled); ``drive`` (n,) or (n, m)."""
    a = np.ascontiguousarray(pole, dtype=float)
    x = np.asarray(drive, dtype=float)
    if a.ndim != 1 or x.shape[:1] != a.shape or x.ndim not in (1, 2):
        raise ParameterError(f"pole must be (n,) and drive (n,) or (n, m); got {a.shape} and {x.shape}")
    x2 = np.ascontiguousarray(x.reshape(len(a), -1))
    return _recursion(a, x2, np.broadcast_to(np.asarray(y0, dtype=float), x2.shape[1:]).copy()).reshape(x.shape)


@njit_cached
def _recursion(a, x, y):  # pragma: no cover - compiled
    out = np.empty_like(x)
    for k in range(x.shape[0]):
        for j in range(x.shape[1]):
            y[j] = a[k] * y[j] + x[k, j]
            out[k, j] = y[j]
    return out


def power_partials(R_o: float, V_o: float, R2: float) -> tuple[float, float, float, float]:
    """Partials ``(df/dR, df/dV2, d2f/dR2, d2f/dRdV2)`` of ``f = V^2 R / R2^2`` at ``(V_o^2, R_o)`` (eq. 6)."""
    for name, value in (("R_o", R_o), ("V_o", V_o), ("R2", R2)):
        if not math.isfinite(value):
            raise ParameterError(f"power_partials: {name} must be finite, got {value!r}")
    if not R_o > 0 or not R2 > 0:
        raise ParameterError(f"power_partials: R_o and R2 must be > 0 ohm, got R_o={R_o!r}, R2={R2!r}")
    inv = 1.0 / (R2 * R2)
    return V_o * V_o * inv, R_o * inv, 0.0, inv


def thermal_model_from_physics(heat_capacity_J_per_K: float, loss_conductance_W_per_K: float,
                               partials: tuple[float, float, float, float], dt_s: float) -> ThermalModel:
    """``b1..b5`` of eq. (7) from eqs. (5)-(6): ``b1 = C_v / (C_v + alpha S_c dt)``, the others
    ``dt / (C_v + alpha S_c dt)`` times ``partials``. Raises ``ParameterError`` for non-positive inputs."""
    checked = []
    for name, value in (("heat capacity", heat_capacity_J_per_K), ("loss conductance", loss_conductance_W_per_K),
                        ("dt_s", dt_s)):
        try:
            number = None if isinstance(value, (bool, str)) else float(value)
        except (TypeError, ValueError):
            number = None
        if number is None or not math.isfinite(number) or not number > 0:
            raise ParameterError(f"{name} must be a finite number > 0 (no heat loss makes eq. (7) an integrator), "
                                 f"got {value!r}")
        checked.append(number)
    heat_capacity_J_per_K, loss_conductance_W_per_K, dt_s = checked
    try:
        d_r, d_v2, d_rr, d_rv2 = (float(x) for x in partials)
    except (TypeError, ValueError):
        raise ParameterError(f"partials must be four numbers (df/dR, df/dV2, d2f/dR2, d2f/dRdV2), "
                             f"got {partials!r}") from None
    if not all(math.isfinite(x) for x in (d_r, d_v2, d_rr, d_rv2)) or not d_v2 > 0:
        raise ParameterError(f"partials must be finite with df/dV2 > 0 (more drive, more heat), got {partials!r}")
    den = heat_capacity_J_per_K + loss_conductance_W_per_K * dt_s
    g = dt_s / den
    return ThermalModel(b1=heat_capacity_J_per_K / den, b2=g * d_r, b3=g * d_v2, b4=g * d_rr, b5=g * d_rv2, dt_s=dt_s)


def thermal_step(model: ThermalModel, dT_prev: float, dR: float, dV2: float) -> float:
    """One step of eq. (7): ``dT_k`` from ``dT_{k-1}``, ``dR_k`` and ``dV2_k``."""
    return thermal_rise(model.b1, model.b2, model.b3, model.b4, model.b5, dT_prev, dR, dV2)


def simulate_thermal(model: ThermalModel, dR: np.ndarray, dV2: np.ndarray, dT0: float = 0.0) -> np.ndarray:
    """Eq. (7) run recursively over a record from ``dT_{-1} = dT0`` (the output-error simulation)."""
    from scipy import signal

    drive = thermal_rise(0.0, model.b2, model.b3, model.b4, model.b5, 0.0, np.asarray(dR, dtype=float),
                         np.asarray(dV2, dtype=float))
    return signal.lfilter([1.0], [1.0, -model.b1], drive, zi=np.array([model.b1 * dT0]))[0]


def thermal_inverse(model: ThermalModel, dT_K, dT_prev_K, dR_ohm):
    """Eq. (8): the ``dV2_k`` taking eq. (7) from ``dT_prev`` to ``dT_k``; none if ``b3 + b5 dR <= 0`` (raises; arrays: ``nan``)."""
    expect(model, ThermalModel, "the thermal model (eq. 7)")
    num, den = inverse_terms(model.b1, model.b2, model.b3, model.b4, model.b5, dT_K, dT_prev_K, dR_ohm)
    if np.ndim(den) == 0:
        if not den > 0:
            raise ParameterError(f"eq. (8) has no solution: input sensitivity b3 + b5 dR = {den:.3g} <= 0")
        return num / den
    den = np.asarray(den, dtype=float)
    return np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)


def feedforward_input(model: ThermalModel, dT_K, dT_prev_K, dR_ohm, R_ohm, R2_ohm: float):
    """Eqs. (8) and (11): ``u_FF = ((R + R2)/R2)^2 dV2_k`` [V^2 of the drive] (``V_o^2`` not added back, as in the paper)."""
    return drive_scale(R_ohm, R2_ohm) * thermal_inverse(model, dT_K, dT_prev_K, dR_ohm)


def saturate(vd2, v_min: float, v_max: float):
    """Eq. (13): ``V_max`` above ``V_max^2``, ``sqrt(V_d^2)`` above ``V_min^2``, else ``V_min`` (also ``nan``)."""
    if not 0.0 <= v_min < v_max < math.inf:
        raise ParameterError(f"saturate needs 0 <= v_min < v_max (finite), got v_min={v_min!r}, v_max={v_max!r}")
    if np.ndim(vd2) == 0:
        return saturate_scalar(float(vd2), float(v_min), float(v_max))
    arr = np.nan_to_num(np.asarray(vd2, dtype=float), nan=-1.0)  # nan: V_min, as for scalars
    root = np.maximum(np.sqrt(np.clip(arr, 0.0, v_max * v_max)), v_min)
    return np.where(arr > v_max * v_max, v_max, np.where(arr > v_min * v_min, np.minimum(root, v_max), v_min))


def r2_voltage(v_in, R, R2: float):
    """Voltage across R2 when ``v_in`` drives the heater arm ``R + R2``."""
    return v_in * R2 / (R + R2)


def heater_power(v_in, R, R2: float):
    """Joule power in the heater [W]: ``P = v_in^2 R / (R + R2)^2``."""
    s = R + R2
    return v_in * v_in * R / (s * s)


def bridge_output(R_tpf, v_e, bridge: Bridge):
    """Forward model of the sensing module [V]: ``V_out = (R4/R3) V_e (R2/(R_TPF + R2) - 1/2)``."""
    return bridge.gain * v_e * (bridge.R2_ohm / (R_tpf + bridge.R2_ohm) - 0.5)


def bridge_resistance(v_out, v_e, bridge: Bridge):
    """Eq. (14) for a :class:`~tpf.params.Bridge`; an undriven bridge: ``nan`` (arrays) or ``ParameterError``."""
    den = 2.0 * bridge.R3_ohm * v_out + bridge.R4_ohm * v_e
    if np.ndim(den) == 0:
        if den == 0:
            raise ParameterError("eq. (14) is undefined: the bridge is not driven (V_e = 0)")
        return resistance_from_bridge(v_out, v_e, bridge.R2_ohm, bridge.R3_ohm, bridge.R4_ohm)
    with np.errstate(divide="ignore", invalid="ignore"):
        R = resistance_from_bridge(np.asarray(v_out, dtype=float), v_e, bridge.R2_ohm, bridge.R3_ohm, bridge.R4_ohm)
    return np.where(np.asarray(den) == 0, np.nan, R)

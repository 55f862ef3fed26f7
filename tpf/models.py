"""The paper's equations, section II and eq. (14), as small pure functions.

Conventions (fixed here, used everywhere in :mod:`tpf`):

* ``theta`` is in radians inside the models; files and results use degrees.
* ``dT`` is the temperature rise [K] above the start of a record or run, when
  the drive sits at V_min and the fibre at ambient.
* ``R`` is the heater resistance ``R_TPF`` [ohm]; ``dR_k = R_k - R_o`` with
  ``R_o`` the resistance at that start.
* ``V`` in eqs. (6)-(8) is the voltage across ``R2``, ``V = V_in R2 / (R + R2)``.
  Then the heater current is ``V / R2`` and the Joule power is
  ``P = V^2 R / R2^2`` exactly; the factor ``((R + R2)/R2)^2`` of eq. (11)
  turns a squared ``R2`` voltage back into a squared drive voltage.
  ``dV2_k = V_k^2 - V_o^2`` with ``V_o`` the value at the start.
* Time step ``k`` is the sample taken at ``t_k = k dt``. The resistance
  ``R_k`` is measured at ``t_k`` while the drive chosen at ``t_{k-1}`` is still
  applied, so ``V_k`` in eq. (7) is the R2 voltage during ``[t_{k-1}, t_k]``:
  the input that produced ``dT_k``.

All functions accept floats or NumPy arrays unless noted.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import njit_cached
from .errors import ParameterError
from .params import AngleModel, Bridge, ThermalModel, expect

__all__ = [
    "angle_transfer_function",
    "angle_inverse_coefficients",
    "AngleInverse",
    "MAX_DESIRED_ANGLE_RAD",
    "simulate_angle",
    "AngleDynamics",
    "first_order_recursion",
    "power_partials",
    "thermal_model_from_physics",
    "thermal_step",
    "simulate_thermal",
    "thermal_inverse",
    "feedforward_input",
    "saturate",
    "r2_voltage",
    "heater_power",
    "bridge_output",
    "bridge_resistance",
    "angle_inverse_step",
    "thermal_rise",
    "inverse_terms",
    "resistance_from_bridge",
    "saturate_scalar",
    "angle_inverse_step_jit",
    "thermal_rise_jit",
    "inverse_terms_jit",
    "resistance_from_bridge_jit",
]


# --------------------------------------------------------------------------- the equations, once
# Pure arithmetic: each works on floats and NumPy arrays; its ``_jit`` twin is the same source compiled by
# Numba, which the compiled controllers (tpf.control.pi) and the rig call.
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


angle_inverse_step_jit = njit_cached(angle_inverse_step)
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


# --------------------------------------------------------------------------- eqs. (1)-(4)
def angle_transfer_function(model: AngleModel):
    """Eq. (2): ``G_Ttheta(s) = (c/b) / (s + k_s/b)``, temperature rise [K] to angle [rad].

    Only the paper's linear eq. (1) has a transfer function; a softening spring is refused.
    """
    if not model.is_linear:
        raise ParameterError("eq. (2) is the transfer function of the paper's linear eq. (1); "
                             "an AngleModel with softening_per_K > 0 has none")
    from scipy import signal

    return signal.TransferFunction([model.c / model.b], [1.0, model.k_s / model.b])


def angle_inverse_coefficients(model: AngleModel, tau_s: float, dt_s: float) -> tuple[float, float, float]:
    """Coefficients ``a1, a2, a3`` of eq. (4).

    Eq. (3), ``dT = G^-1(s) theta / (1 + tau s)``, discretised by the backward
    difference ``s -> (1 - z^-1)/dt`` gives

    ``dT_k = a1 dT_{k-1} + a2 theta_k - a3 theta_{k-1}``,

    ``a1 = tau/(tau + dt)``, ``a2 = (b + k_s dt)/(c (tau + dt))``,
    ``a3 = b/(c (tau + dt))``.

    Parameters
    ----------
    model
        ``c, b, k_s`` of eq. (1).
    tau_s
        Low-pass time constant of eq. (3) [s], > 0.
    dt_s
        Sampling period [s], > 0.
    """
    expect(model, AngleModel, "the angle model (eq. 1)")
    if not tau_s > 0 or not dt_s > 0:
        raise ParameterError(f"tau_s and dt_s must be > 0, got tau_s={tau_s}, dt_s={dt_s}")
    if not model.is_linear:
        raise ParameterError("eq. (4) inverts the paper's linear eq. (1); an AngleModel with softening_per_K > 0 "
                             "is for simulate_angle and the predictive controllers (preview, mpc)")
    denom = tau_s + dt_s
    a1 = tau_s / denom
    a2 = (model.b + model.k_s * dt_s) / (model.c * denom)
    a3 = model.b / (model.c * denom)
    return a1, a2, a3


#: Largest desired angle :class:`AngleInverse` accepts [rad], half a turn: the paper's joint turns by 16 deg, no
#: twisted-fibre joint of its kind by half a turn, and a larger value is what degrees passed as radians look like.
MAX_DESIRED_ANGLE_RAD = math.pi
_DEG = math.pi / 180.0


class AngleInverse:
    """Eq. (4) as a running filter (the inverse of eq. 1 behind the low-pass of eq. 3): desired angle in,
    desired temperature rise [K] out.

    The angle comes in radians (:meth:`step` or :meth:`step_rad`, :meth:`run`
    or :meth:`run_rad`) or degrees (:meth:`step_deg`, :meth:`run_deg`). A desired
    angle beyond :data:`MAX_DESIRED_ANGLE_RAD` (half a turn) is refused:
    that is degrees given where radians belong.

    Parameters
    ----------
    model, tau_s, dt_s
        As for :func:`angle_inverse_coefficients`.

    Examples
    --------
    >>> from tpf.params import AngleModel
    >>> inv = AngleInverse(AngleModel(c=1.0, b=0.5, k_s=2.0), tau_s=0.7, dt_s=0.01)
    >>> for _ in range(5000):
    ...     dT = inv.step(0.1)          # hold 0.1 rad
    >>> round(dT, 6)                    # static inverse: k_s/c * theta
    0.2
    >>> round(inv.step_deg(5.729577951308232), 6)   # the same 0.1 rad, in degrees
    0.2
    """

    __slots__ = ("a1", "a2", "a3", "_dT", "_theta")

    def __init__(self, model: AngleModel, tau_s: float, dt_s: float) -> None:
        self.a1, self.a2, self.a3 = angle_inverse_coefficients(model, tau_s, dt_s)
        self.reset()

    def reset(self, theta0_rad: float = 0.0, dT0_K: float = 0.0) -> None:
        """Start from ``theta_{-1} = theta0`` and ``dT_{-1} = dT0``."""
        self._theta = theta0_rad
        self._dT = dT0_K

    def step(self, theta_rad: float) -> float:
        """Advance one sample with the desired angle ``theta_k`` [rad]; return ``dT_k`` [K]."""
        if not -MAX_DESIRED_ANGLE_RAD <= theta_rad <= MAX_DESIRED_ANGLE_RAD:
            _refuse_angle(theta_rad, "step")
        dT = angle_inverse_step(self.a1, self.a2, self.a3, self._dT, theta_rad, self._theta)
        self._dT = dT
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
    """Angle response of eq. (1) to a temperature-rise sequence, by backward difference.

    ``b (theta_k - theta_{k-1})/dt + k_s s_k theta_k = c dT_k``, so
    ``theta_k = (b theta_{k-1} + c dt dT_k) / (b + k_s dt s_k)``; ``theta_{-1} = theta0``.
    ``s_k = 1`` for the paper's eq. (1); ``s_k = 1 - softening dT_k`` for the
    softening spring (:class:`~tpf.params.AngleModel`), which makes the
    recursion's pole vary with the rise (:func:`first_order_recursion`).

    Returns the angle in radians, one value per sample of ``dT_K``.
    """
    dT = np.asarray(dT_K, dtype=float)
    if model.quadratic_per_K != 0.0 or model.has_slow_mode:
        # the added terms (AngleModel): torque c (dT + q dT^2); slow mode theta_2 added to the angle
        den = model.b + model.k_s * dt_s * model.stiffness_factor(dT)
        torque = dT + model.quadratic_per_K * dT * dT
        out = first_order_recursion(model.b / den, (model.c * dt_s / den) * torque, float(theta0_rad))
        if model.has_slow_mode:
            tau = model.slow_time_s
            out = out + first_order_recursion(np.full(len(dT), tau / (tau + dt_s)),
                                              (model.slow_gain_rad_per_K * dt_s / (tau + dt_s)) * dT)
        return out
    if not model.is_linear:
        den = model.b + model.k_s * dt_s * model.stiffness_factor(dT)
        return first_order_recursion(model.b / den, (model.c * dt_s / den) * dT, float(theta0_rad))
    den = model.b + model.k_s * dt_s
    num_gain = model.c * dt_s / den
    pole = model.b / den
    from scipy import signal

    zi = np.array([pole * theta0_rad])
    out, _ = signal.lfilter([num_gain], [1.0, -pole], dT, zi=zi)
    return out


class AngleDynamics:
    """An :class:`~tpf.params.AngleModel` in discrete time, in degrees: what the predictive controllers use of it.

    The one small interface through which :mod:`tpf.control.preview` and
    :mod:`tpf.control.mpc` use any candidate structure of the angle model
    (eq. 1, its softening spring, a quadratic torque, a slow second mode):

    * :meth:`step`: one sample of the model (backward difference, as
      :func:`simulate_angle`), state in, state out;
    * :meth:`predict`: the angle along a planned rise and its derivative with
      respect to the plan's inputs (the MPC's linearisation);
    * :meth:`inverse_rise`: the rise that holds the angle on a known
      trajectory (the preview's exact inverse, continuous time).

    The state is ``(theta_1, theta_2)`` [deg], eq. (1)'s angle and the slow
    mode's (0 without one); the angle is their sum.
    """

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
        """The angle along the planned rise ``dT_bar`` (n,) from ``state``, and its linearisation there.

        ``S`` (n, M) is the rise per unit of each of the plan's M inputs; the
        result is ``theta_bar`` (n,) [deg] and ``G = d theta / d u`` (n, M):
        one Gauss-Newton step of the nonlinear model about the plan.
        """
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
        """The rise [K] at which the model's angle follows ``theta_d`` [rad] at the rate ``rate`` [rad/s].

        Eq. (1) solved for ``dT``, ``(b dtheta_d/dt + k_s theta_d) / (c + k_s beta theta_d)`` with the
        softening spring; with the slow mode at ``slow_rad`` (its angle now) eq. (1) must carry
        ``theta_d - theta_2`` at the rate ``dtheta_d/dt - (g_2 dT - theta_2)/tau_2``; with the quadratic
        torque the result is the positive root of ``A dT^2 + B dT + C = 0``.
        """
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
    """``y_k = pole_k y_{k-1} + drive_k`` from ``y_{-1} = y0``: a first-order filter whose pole varies.

    ``pole`` has one value per sample (length ``n``); ``drive`` is ``(n,)`` or
    ``(n, m)`` (``m`` sequences filtered at once, with ``y0`` a scalar or
    ``(m,)``). The softened eq. (1) (:func:`simulate_angle`) and its
    linearisation in :mod:`tpf.control.mpc` are such filters; compiled with Numba.
    """
    a = np.ascontiguousarray(pole, dtype=float)
    x = np.asarray(drive, dtype=float)
    if a.ndim != 1 or x.shape[:1] != a.shape or x.ndim not in (1, 2):
        raise ParameterError(f"pole must be (n,) and drive (n,) or (n, m); got {a.shape} and {x.shape}")
    x2 = np.ascontiguousarray(x.reshape(len(a), -1))
    start = np.broadcast_to(np.asarray(y0, dtype=float), x2.shape[1:]).copy()
    out = _recursion(a, x2, start)
    return out.reshape(x.shape)


@njit_cached
def _recursion(a, x, y):  # pragma: no cover - compiled
    out = np.empty_like(x)
    for k in range(x.shape[0]):
        for j in range(x.shape[1]):
            y[j] = a[k] * y[j] + x[k, j]
            out[k, j] = y[j]
    return out


# --------------------------------------------------------------------------- eqs. (5)-(8)
def power_partials(R_o: float, V_o: float, R2: float) -> tuple[float, float, float, float]:
    """Partial derivatives of ``f(V^2, R) = V^2 R / R2^2`` at ``(V_o^2, R_o)``, for eq. (6).

    With V the voltage across R2, the Joule power of the heater is exactly
    ``V^2 R / R2^2``. Its Taylor terms in eq. (6) are

    ``df/dR = V_o^2/R2^2``, ``df/dV^2 = R_o/R2^2``, ``d2f/dR2 = 0``,
    ``d2f/dR dV^2 = 1/R2^2``,

    and, since f is bilinear in ``V^2`` and ``R``, eq. (6) (with those terms)
    is exact apart from the constant ``f(V_o^2, R_o)``.

    Returns
    -------
    tuple
        ``(df/dR, df/dV2, d2f/dR2, d2f/dRdV2)``.
    """
    for name, value in (("R_o", R_o), ("V_o", V_o), ("R2", R2)):
        if not math.isfinite(value):
            raise ParameterError(f"power_partials: {name} must be finite, got {value!r}")
    if not R_o > 0 or not R2 > 0:
        raise ParameterError(f"power_partials: R_o and R2 must be > 0 ohm, got R_o={R_o!r}, R2={R2!r}")
    inv = 1.0 / (R2 * R2)
    return V_o * V_o * inv, R_o * inv, 0.0, inv


def thermal_model_from_physics(heat_capacity_J_per_K: float, loss_conductance_W_per_K: float,
                               partials: tuple[float, float, float, float], dt_s: float) -> ThermalModel:
    """Coefficients ``b1..b5`` of eq. (7) from the physical quantities of eqs. (5)-(6).

    Eq. (5), ``C_v dT' = P - alpha S_c dT``, discretised by backward
    difference with the Taylor expansion (6) of P gives eq. (7) with

    ``b1 = C_v / (C_v + alpha S_c dt)`` and
    ``b_{2..5} = dt / (C_v + alpha S_c dt) * (df/dR, df/dV^2, d2f/dR^2, d2f/dR dV^2)``.

    Parameters
    ----------
    heat_capacity_J_per_K
        ``C_v`` [J/K], finite and > 0.
    loss_conductance_W_per_K
        ``alpha S_c`` [W/K], finite and > 0 (with no heat loss eq. (7) would
        be a pure integrator, ``b1 = 1``, which :class:`ThermalModel` refuses).
    partials
        The four derivatives of eq. (6), e.g. from :func:`power_partials`;
        ``df/dV^2`` must be > 0 (more drive, more heat).
    dt_s
        Sampling period [s], finite and > 0.

    Raises
    ------
    ParameterError
        For any input outside those ranges, naming it.
    """
    checked = []
    for name, value in (("heat capacity", heat_capacity_J_per_K), ("loss conductance", loss_conductance_W_per_K),
                        ("dt_s", dt_s)):
        try:
            number = float(value)
        except (TypeError, ValueError):
            number = None
        if number is None or isinstance(value, (bool, str)):
            raise ParameterError(f"{name} must be a number, got {value!r}")
        if not math.isfinite(number):
            raise ParameterError(f"{name} must be finite, got {value!r}")
        checked.append(number)
    heat_capacity_J_per_K, loss_conductance_W_per_K, dt_s = checked
    if not heat_capacity_J_per_K > 0:
        raise ParameterError(f"heat capacity must be > 0, got {heat_capacity_J_per_K}")
    if not loss_conductance_W_per_K > 0:
        raise ParameterError(f"loss conductance must be > 0 (no heat loss makes eq. (7) an integrator), "
                             f"got {loss_conductance_W_per_K}")
    if not dt_s > 0:
        raise ParameterError(f"dt_s must be > 0, got {dt_s}")
    try:
        d_r, d_v2, d_rr, d_rv2 = (float(x) for x in partials)
    except (TypeError, ValueError):
        raise ParameterError(f"partials must be four numbers (df/dR, df/dV2, d2f/dR2, d2f/dRdV2), "
                             f"got {partials!r}") from None
    if not all(math.isfinite(x) for x in (d_r, d_v2, d_rr, d_rv2)):
        raise ParameterError(f"partials must be finite, got {partials!r}")
    if not d_v2 > 0:
        raise ParameterError(f"df/dV2 (partials[1]) must be > 0: more drive must give more heat, got {d_v2}")
    den = heat_capacity_J_per_K + loss_conductance_W_per_K * dt_s
    g = dt_s / den
    return ThermalModel(b1=heat_capacity_J_per_K / den, b2=g * d_r, b3=g * d_v2,
                        b4=g * d_rr, b5=g * d_rv2, dt_s=dt_s)


def thermal_step(model: ThermalModel, dT_prev: float, dR: float, dV2: float) -> float:
    """One step of eq. (7): ``dT_k`` from ``dT_{k-1}``, ``dR_k`` and ``dV2_k``."""
    return thermal_rise(model.b1, model.b2, model.b3, model.b4, model.b5, dT_prev, dR, dV2)


def simulate_thermal(model: ThermalModel, dR: np.ndarray, dV2: np.ndarray, dT0: float = 0.0) -> np.ndarray:
    """Eq. (7) run recursively over a record (the output-error simulation).

    ``dT_{-1} = dT0``; returns ``dT_k`` for every sample.
    """
    dR = np.asarray(dR, dtype=float)
    dV2 = np.asarray(dV2, dtype=float)
    from scipy import signal

    drive = thermal_rise(0.0, model.b2, model.b3, model.b4, model.b5, 0.0, dR, dV2)
    out, _ = signal.lfilter([1.0], [1.0, -model.b1], drive, zi=np.array([model.b1 * dT0]))
    return out


def thermal_inverse(model: ThermalModel, dT_K, dT_prev_K, dR_ohm):
    """Eq. (8): the ``dV2_k`` [V^2 across R2] that makes eq. (7) reach ``dT_k`` from ``dT_prev``.

    ``dV2_k = (dT_k - b1 dT_{k-1} - dR_k (b2 + b4 dR_k)) / (b3 + b5 dR_k)``,
    with the rises ``dT_K``, ``dT_prev_K`` [K] and ``dR_ohm = R_k - R_o`` [ohm].

    The denominator is the model's sensitivity to the input; it is positive
    for any physical model and plausible ``dR``. Where it is not, there is no
    input that reaches ``dT_k`` and this raises :class:`ParameterError` for
    scalars (arrays give ``nan`` there); :class:`tpf.control.ProposedController`
    guards against it before calling.
    """
    expect(model, ThermalModel, "the thermal model (eq. 7)")
    num, den = inverse_terms(model.b1, model.b2, model.b3, model.b4, model.b5, dT_K, dT_prev_K, dR_ohm)
    if np.ndim(den) == 0:
        if not den > 0:
            raise ParameterError(f"eq. (8) has no solution: input sensitivity b3 + b5 dR = {den:.3g} <= 0")
        return num / den
    den = np.asarray(den, dtype=float)
    return np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)


def feedforward_input(model: ThermalModel, dT_K, dT_prev_K, dR_ohm, R_ohm, R2_ohm: float):
    """Eqs. (8) and (11): the feed-forward term ``u_FF`` [V^2 of the drive].

    ``u_FF = ((R_TPF + R2)/R2)^2 * dV2_k`` with ``dV2_k`` from eq. (8):
    the input that takes the fibre from the rise ``dT_prev_K`` to ``dT_K``
    [K] in one sample, given the measured resistance ``R_ohm`` (eq. 14),
    its change ``dR_ohm = R - R_o`` and the bridge's series resistor
    ``R2_ohm``. As in the paper, ``V_o^2`` is not added back: at V_min it is
    0.0079 V^2. The paper's proposed controller passes the previous
    *desired* rise as ``dT_prev_K`` and bounds the result
    (:class:`tpf.EstimatedTemperatureController`).
    """
    scale = (R_ohm + R2_ohm) / R2_ohm
    return scale * scale * thermal_inverse(model, dT_K, dT_prev_K, dR_ohm)


def saturate(vd2, v_min: float, v_max: float):
    """Eq. (13): the drive voltage [V] from the demanded ``V_d^2`` [V^2] and the limits ``v_min``, ``v_max`` [V].

    ``V_in = V_max`` if ``V_d^2 > V_max^2``; ``sqrt(V_d^2)`` if
    ``V_min^2 < V_d^2 <= V_max^2``; ``V_min`` otherwise. The paper states the
    last case for ``0 <= V_d^2 <= V_min^2``; a PI term can demand a negative
    ``V_d^2`` (cooling faster than nature allows), which also gives ``V_min``.
    A ``nan`` demand (a lost computation) gives ``V_min`` too, the safe side.
    The limits must satisfy ``0 <= v_min < v_max`` (finite).
    """
    if not 0.0 <= v_min < v_max < math.inf:
        raise ParameterError(f"saturate needs 0 <= v_min < v_max (finite), got v_min={v_min!r}, v_max={v_max!r}")
    if np.ndim(vd2) == 0:
        return saturate_scalar(float(vd2), float(v_min), float(v_max))
    arr = np.nan_to_num(np.asarray(vd2, dtype=float), nan=-1.0)  # nan: V_min, as for scalars
    root = np.maximum(np.sqrt(np.clip(arr, 0.0, v_max * v_max)), v_min)
    return np.where(arr > v_max * v_max, v_max, np.where(arr > v_min * v_min, np.minimum(root, v_max), v_min))


# --------------------------------------------------------------------------- bridge, eq. (14)
def r2_voltage(v_in, R, R2: float):
    """Voltage across R2 when ``v_in`` drives the heater arm ``R + R2``."""
    return v_in * R2 / (R + R2)


def heater_power(v_in, R, R2: float):
    """Joule power in the heater [W]: ``P = v_in^2 R / (R + R2)^2``."""
    s = R + R2
    return v_in * v_in * R / (s * s)


def bridge_output(R_tpf, v_e, bridge: Bridge):
    """Forward model of the sensing module: amplifier output [V] (noise-free).

    ``V_out = (R4/R3) V_e (R2/(R_TPF + R2) - 1/2)``.
    """
    return bridge.gain * v_e * (bridge.R2_ohm / (R_tpf + bridge.R2_ohm) - 0.5)


def bridge_resistance(v_out, v_e, bridge: Bridge):
    """Eq. (14): heater resistance from the amplifier output and the drive.

    ``R_TPF = (R4 V_e - 2 R3 V_out) / (2 R3 V_out + R4 V_e) * R2``.

    The result is ``nan`` (for arrays) where the denominator vanishes, which
    happens when the bridge is not driven (``V_e = 0``); scalars raise
    :class:`ParameterError` there.
    """
    den = 2.0 * bridge.R3_ohm * v_out + bridge.R4_ohm * v_e
    if np.ndim(den) == 0:
        if den == 0:
            raise ParameterError("eq. (14) is undefined: the bridge is not driven (V_e = 0)")
        return resistance_from_bridge(v_out, v_e, bridge.R2_ohm, bridge.R3_ohm, bridge.R4_ohm)
    with np.errstate(divide="ignore", invalid="ignore"):
        R = resistance_from_bridge(np.asarray(v_out, dtype=float), v_e, bridge.R2_ohm, bridge.R3_ohm, bridge.R4_ohm)
    return np.where(np.asarray(den) == 0, np.nan, R)

"""The rig's continuous-time physics (:mod:`tpf.rig.physics`) as CasADi expressions (``|T_w - T_a|`` smoothed, the
stiffness floor as ``fmax``, convection at the present winding temperature); CasADi is imported when first needed."""

from __future__ import annotations

from ..params import RigParams, RigStructure
from .physics import KELVIN, FibreConstants, convection_h, creep_rate, creep_stiffness, node_rates

__all__ = ["import_casadi", "rig_rates_function", "state_size"]


def import_casadi():
    """The ``casadi`` module, imported on first use (:class:`ImportError` with the install line if absent)."""
    try:
        import casadi
    except ImportError as exc:  # pragma: no cover - exercised only without casadi
        raise ImportError("tpf.rig.casadi needs CasADi with IPOPT: pip install casadi==3.8.2") from exc
    return casadi


def _h_conv(ca, tw, ta, f: FibreConstants, air_speed: float, smooth: float, structure: RigStructure | None = None):
    """:func:`~tpf.rig.physics.convection_h` [W/(m^2 K)] with ``|T_w - T_a|`` as ``sqrt((T_w - T_a)^2 + smooth^2)``."""
    mean = 0.5 * (tw + ta)
    half = 0.5 * ca.sqrt((tw - ta) * (tw - ta) + smooth * smooth)
    return convection_h(mean + half, mean - half, f.d_out, air_speed, structure)


def _fibre_rates(ca, f: FibreConstants, r2: float, air_speed: float, tw, tf, v2, ta, smooth: float,
                 structure: RigStructure | None = None):
    """Rates [K/s] of one fibre's two nodes (:func:`~tpf.rig.physics.node_rates`; ``v2 = V_in^2``)."""
    hc = _h_conv(ca, tw, ta, f, air_speed, smooth, structure)
    r20a = f.r20 * f.alpha
    tak = (ta + KELVIN) * (ta + KELVIN)
    return node_rates(tw, tf, v2, hc * f.aw + f.g_lead, hc * f.af + f.g_end, ta, tak * tak, f.r20 - 20.0 * r20a,
                      r20a, r2, f.gwf, f.eps_sigma_w, f.eps_sigma_f, 1.0 / f.cw, 1.0 / f.cf)


def _joint_rate(ca, a: FibreConstants, b: FibreConstants, t0: float, tf_a, tf_b, th,
                structure: RigStructure | None = None, phi=None):
    """Joint angle rate [rad/s]: :func:`~tpf.rig.physics.joint_rate` with its stiffness floor as ``fmax``."""
    kk = a.k0 * ca.fmax(1.0 - a.beta_k * (tf_a - t0), 0.2) + b.k0 * ca.fmax(1.0 - b.beta_k * (tf_b - t0), 0.2)
    g = 0.0 if structure is None else structure.torque_growth_per_K
    torque = a.c * (tf_a - t0) * (1.0 + g * (tf_a - t0)) - b.c * (tf_b - t0) * (1.0 + g * (tf_b - t0)) - kk * th
    if phi is not None:
        torque = torque - creep_stiffness(a, b, structure) * (th - phi)
    return torque * (1.0 / (a.b + b.b))


def rig_rates_function(params: RigParams | None = None, smooth_K: float = 1e-6):
    """The virtual rig's physics as ``casadi.Function`` ``rates(x, u, ta) -> dx`` [K/s, rad/s].
    ``x = [T_w,A, T_f,A, T_w,B, T_f,B, theta]`` [degC, rad] (a creep arm's ``phi`` [rad] sixth), ``u = [V_A^2, V_B^2]``
    [V^2], ``ta`` the ambient [degC]; ``smooth_K`` smooths ``|T_w - T_a|`` [K] (0: the rig exactly)."""
    ca = import_casadi()
    params = params if params is not None else RigParams()
    a, b = FibreConstants(params.active), FibreConstants(params.opposing)
    r2, air, t0, st = params.bridge.R2_ohm, params.chamber_air_speed_m_per_s, params.ambient_C, params.structure
    x = ca.SX.sym("x", state_size(params))
    u = ca.SX.sym("u", 2)
    ta = ca.SX.sym("ta")
    dwa, dfa = _fibre_rates(ca, a, r2, air, x[0], x[1], u[0], ta, smooth_K, st)
    dwb, dfb = _fibre_rates(ca, b, r2, air, x[2], x[3], u[1], ta, smooth_K, st)
    if st.has_creep:
        rates = ca.vertcat(dwa, dfa, dwb, dfb, _joint_rate(ca, a, b, t0, x[1], x[3], x[4], st, x[5]),
                           creep_rate(st, x[4], x[5]))
    else:
        rates = ca.vertcat(dwa, dfa, dwb, dfb, _joint_rate(ca, a, b, t0, x[1], x[3], x[4], st))
    return ca.Function("rig_rates", [x, u, ta], [rates], ["x", "u", "ta"], ["dx"])


def state_size(params: RigParams | None = None) -> int:
    """Number of states of the rig's physics: 5, or 6 with a creep arm (``phi``)."""
    params = params if params is not None else RigParams()
    return 6 if params.structure.has_creep else 5

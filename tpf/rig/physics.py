"""The virtual rig's physics, defined once (heat transfer, node rates, joint, instruments; eqs. (5)-(7) approximate it);
the plain-arithmetic functions run unchanged in :mod:`tpf.rig.core` and the CasADi form. Temperatures in degC."""

from __future__ import annotations

import math

from ..params import FibreParams, RigStructure

__all__ = ["STEFAN_BOLTZMANN", "GRAVITY", "KELVIN", "AIR_PRANDTL", "CC_NUM", "CB_FACTOR", "NU0", "RA_CONST", "convection_law", "power_law",
           "mixed_convection_h", "power_law_h", "convection_h",
           "radiative_flux", "copper_resistance", "FibreConstants", "node_rates", "fibre_rates", "joint_rate",
           "creep_rate", "creep_stiffness", "heun_step", "applied_voltage", "bridge_reading"]

STEFAN_BOLTZMANN = 5.670374419e-8  # W / (m^2 K^4)
GRAVITY = 9.80665  # m / s^2
KELVIN = 273.15
AIR_PRANDTL = 0.71  # dry air, 0..150 degC, nearly constant

# Churchill-Chu denominator: [1 + (0.559/Pr)^(9/16)]^(8/27), constant for fixed Pr.
_CC_DENOM = (1.0 + (0.559 / AIR_PRANDTL) ** (9.0 / 16.0)) ** (8.0 / 27.0)
CC_NUM = 0.387 / _CC_DENOM
NU0 = 1.33e-5  # kinematic viscosity of air at 0 degC [m^2/s]
RA_CONST = GRAVITY * AIR_PRANDTL / (NU0 * NU0)
#: Churchill-Bernstein: 0.62 Pr^(1/3) / [1 + (0.4/Pr)^(2/3)]^(1/4).
CB_FACTOR = 0.62 * AIR_PRANDTL ** (1.0 / 3.0) / (1.0 + (0.4 / AIR_PRANDTL) ** (2.0 / 3.0)) ** 0.25


def convection_law(d, film_k, ra_k, kd, re_k, forced):
    """Mixed convection coefficient [W/(m^2 K)], ``Nu = (Nu_N^3 + forced Nu_F^3)^(1/3)`` (Churchill-Chu,
    Churchill-Bernstein), in plain arithmetic; ``d = |T_s - T_a|``, ``film_k`` [K], ``ra_k``, ``kd``, ``re_k`` per fibre.
    """
    x = film_k / KELVIN
    root = 0.60 + CC_NUM * (ra_k * d / (film_k * x**3.5)) ** (1.0 / 6.0)
    nu_n = root * root
    nu_f = 0.3 + CB_FACTOR * (re_k / x**1.75) ** 0.5
    return (nu_n * nu_n * nu_n + forced * (nu_f * nu_f * nu_f)) ** (1.0 / 3.0) * kd * x**0.81


def power_law(d, h_ref, inv_dT_ref, exponent):
    """The power law ``h = h_ref (d / dT_ref)^n`` [W/(m^2 K)] in plain arithmetic (``d = |T_s - T_a|``)."""
    return h_ref * (d * inv_dT_ref) ** exponent


def mixed_convection_h(surface_C: float, ambient_C: float, diameter_m: float, air_speed_m_per_s: float) -> float:
    """Natural and forced convection, ``Nu^3 = Nu_N^3 + Nu_F^3`` [W/(m^2 K)] (:func:`convection_law`)."""
    forced = 1.0 if air_speed_m_per_s > 0.0 else 0.0
    return convection_law(abs(surface_C - ambient_C), 0.5 * (surface_C + ambient_C) + KELVIN,
                          RA_CONST * diameter_m**3, 0.0241 / diameter_m, air_speed_m_per_s * diameter_m / NU0, forced)


def power_law_h(surface_C: float, ambient_C: float, structure: RigStructure) -> float:
    """The ``"power"`` structure's law, ``h = h_ref (|T_s - T_a| / dT_ref)^n`` (laminar, ``Nu ~ Ra^(1/4)``)."""
    return power_law(abs(surface_C - ambient_C), structure.power_h_ref_W_per_m2K, 1.0 / structure.power_dT_ref_K,
                     structure.power_exponent)


def convection_h(surface_C: float, ambient_C: float, diameter_m: float, air_speed_m_per_s: float,
                 structure: RigStructure | None = None) -> float:
    """The rig's convection coefficient [W/(m^2 K)]: :func:`mixed_convection_h`, or the structure's law."""
    if structure is not None and structure.convection == "power":
        return power_law_h(surface_C, ambient_C, structure)
    return mixed_convection_h(surface_C, ambient_C, diameter_m, air_speed_m_per_s)


def radiative_flux(surface_C: float, ambient_C: float, emissivity: float) -> float:
    """Net grey-body radiation per unit area [W/m^2] to surroundings at ambient."""
    ts = surface_C + KELVIN
    ta = ambient_C + KELVIN
    ts2 = ts * ts
    ta2 = ta * ta
    return emissivity * STEFAN_BOLTZMANN * (ts2 * ts2 - ta2 * ta2)


def copper_resistance(r_ref_ohm: float, ref_C: float, temperature_C: float, tcr_per_K: float,
                      tcr_ref_C: float = 20.0) -> float:
    """Copper's ``R(T) = R20 (1 + alpha (T - 20))`` [ohm], scaled so that ``R(ref_C) = r_ref_ohm``."""
    r20 = r_ref_ohm / (1.0 + tcr_per_K * (ref_C - tcr_ref_C))
    return r20 * (1.0 + tcr_per_K * (temperature_C - tcr_ref_C))


class FibreConstants:
    """One fibre's constants (SI units) as the rig's equations use them, from its :class:`~tpf.params.FibreParams`."""

    __slots__ = ("cw", "cf", "gwf", "aw", "af", "g_lead", "g_end", "eps_sigma_w", "eps_sigma_f",
                 "d_out", "r20", "alpha", "k0", "beta_k", "c", "b")

    def __init__(self, p: FibreParams) -> None:
        self.cw = p.wire_heat_capacity_J_per_K
        self.cf = p.fibre_heat_capacity_J_per_K
        self.gwf = p.wire_fibre_conductance_W_per_K
        area = p.envelope_area_m2 * p.surface_factor
        self.aw = area * p.wire_coverage
        self.af = area * (1.0 - p.wire_coverage)
        self.g_lead = p.lead_conductance_W_per_K
        self.g_end = p.end_conductance_W_per_K
        self.eps_sigma_w = p.emissivity * STEFAN_BOLTZMANN * self.aw
        self.eps_sigma_f = p.emissivity * STEFAN_BOLTZMANN * self.af
        self.d_out = p.outer_diameter_m
        self.r20 = p.heater_resistance_ohm / (1.0 + p.copper_tcr_per_K * (p.heater_reference_C - 20.0))
        self.alpha = p.copper_tcr_per_K
        self.k0 = p.torsion_stiffness_Nm_per_rad
        self.beta_k = p.shear_modulus_tc_per_K
        self.c = p.torque_coefficient_Nm_per_K
        self.b = p.viscosity_Nms_per_rad

    def resistance(self, tw: float) -> float:
        """Winding resistance [ohm] at ``tw`` [degC] (copper, linear about 20 degC)."""
        return self.r20 * (1.0 + self.alpha * (tw - 20.0))

    def stiffness(self, tf: float, t0: float) -> float:
        """Torsional stiffness [N m/rad]: ``k0 (1 - beta_k (T_f - T_0))``, floored at ``0.2 k0``."""
        return self.k0 * max(0.2, 1.0 - self.beta_k * (tf - t0))


def node_rates(tw, tf, v2, gw, gf, ta, tak4, r0, r20a, r2, gwf, esw, esf, inv_cw, inv_cf):
    """Rates [K/s] of one fibre's winding and fibre nodes, in plain arithmetic (floats, Numba, arrays, CasADi).
    ``C_w dT_w/dt = P - G_wf (T_w - T_f) - G_w (T_w - T_a) - q_rad,w``,
    ``C_f dT_f/dt = G_wf (T_w - T_f) - G_f (T_f - T_a) - q_rad,f``, ``P = V^2 R / (R + R2)^2``, ``R = r0 + r20a T_w``.
    """
    R = r0 + r20a * tw
    s = R + r2
    twk = tw + KELVIN
    tfk = tf + KELVIN
    twk *= twk
    tfk *= tfk
    q_wf = gwf * (tw - tf)
    dw = (v2 * R / (s * s) - q_wf - gw * (tw - ta) - esw * (twk * twk - tak4)) * inv_cw
    df = (q_wf - gf * (tf - ta) - esf * (tfk * tfk - tak4)) * inv_cf
    return dw, df


def fibre_rates(f: FibreConstants, r2_ohm: float, air_speed_m_per_s: float, tw: float, tf: float, v: float,
                ta: float, h: float | None = None, structure: RigStructure | None = None) -> tuple[float, float]:
    """One fibre's node rates [K/s] under drive ``v`` [V]: :func:`node_rates` (``h`` default :func:`convection_h`)."""
    if h is None:
        h = convection_h(tw, ta, f.d_out, air_speed_m_per_s, structure)
    r20a = f.r20 * f.alpha
    tak = (ta + KELVIN) ** 2
    return node_rates(tw, tf, v * v, h * f.aw + f.g_lead, h * f.af + f.g_end, ta, tak * tak, f.r20 - 20.0 * r20a,
                      r20a, r2_ohm, f.gwf, f.eps_sigma_w, f.eps_sigma_f, 1.0 / f.cw, 1.0 / f.cf)


def creep_stiffness(a: FibreConstants, b: FibreConstants, structure: RigStructure | None) -> float:
    """Stiffness [N m/rad] of the joint's relaxing arm: ``creep_fraction (k0_A + k0_B)`` (0 without creep)."""
    return 0.0 if structure is None else structure.creep_fraction * (a.k0 + b.k0)


def joint_rate(a: FibreConstants, b: FibreConstants, t0: float, tf_a: float, tf_b: float, theta: float,
               structure: RigStructure | None = None, creep_angle: float = 0.0) -> float:
    """Angle rate [rad/s] of the overdamped joint: ``(b_A + b_B) dtheta/dt = c_A (T_f,A - T_0) (1 + gamma dT_A)
    - c_B (...) - (k_A + k_B) theta - k_c (theta - phi)``.
    """
    g = 0.0 if structure is None else structure.torque_growth_per_K
    da, db = tf_a - t0, tf_b - t0
    torque = a.c * da * (1.0 + g * da) - b.c * db * (1.0 + g * db)
    torque -= (a.stiffness(tf_a, t0) + b.stiffness(tf_b, t0)) * theta
    torque -= creep_stiffness(a, b, structure) * (theta - creep_angle)
    return torque / (a.b + b.b)


def creep_rate(structure: RigStructure | None, theta: float, creep_angle: float) -> float:
    """Rate [rad/s] of the relaxing arm's dashpot: ``dphi/dt = (theta - phi) / creep_time_s`` (0 without creep)."""
    if structure is None or not structure.has_creep:
        return 0.0
    return (theta - creep_angle) / structure.creep_time_s


def heun_step(a: FibreConstants, b: FibreConstants, r2_ohm: float, air_speed_m_per_s: float, t0: float,
              x: tuple[float, ...], va: float, vb: float, ta: float,
              dt: float, structure: RigStructure | None = None) -> tuple[float, ...]:
    """One Heun step over ``dt``, drives held, of ``x = (T_w,A, T_f,A, T_w,B, T_f,B, theta[, phi])``."""
    ha = convection_h(x[0], ta, a.d_out, air_speed_m_per_s, structure)
    hb = convection_h(x[2], ta, b.d_out, air_speed_m_per_s, structure)
    creep = structure is not None and structure.has_creep

    def rates(s):
        dwa, dfa = fibre_rates(a, r2_ohm, air_speed_m_per_s, s[0], s[1], va, ta, ha)
        dwb, dfb = fibre_rates(b, r2_ohm, air_speed_m_per_s, s[2], s[3], vb, ta, hb)
        phi = s[5] if creep else 0.0
        out = (dwa, dfa, dwb, dfb, joint_rate(a, b, t0, s[1], s[3], s[4], structure, phi))
        return out + (creep_rate(structure, s[4], phi),) if creep else out

    k1 = rates(x)
    k2 = rates(tuple(xi + dt * ki for xi, ki in zip(x, k1)))
    return tuple(xi + 0.5 * dt * (p + q) for xi, p, q in zip(x, k1, k2))


def applied_voltage(v_cmd: float, f: FibreConstants, tw: float, r2_ohm: float, r1_ohm: float, dac_lsb_V: float,
                    amplifier_max_V: float, amplifier_max_A: float) -> float:
    """The drive [V] the DA board and amplifier apply for ``v_cmd`` (0 for ``v_cmd <= 0`` or ``nan``)."""
    if not v_cmd > 0.0:
        return 0.0
    if v_cmd > amplifier_max_V + dac_lsb_V:  # beyond the supply (rounding would overflow for a huge command)
        return min(amplifier_max_V, amplifier_max_A / (1.0 / (f.resistance(tw) + r2_ohm) + 1.0 / (2.0 * r1_ohm)))
    v = math.floor(v_cmd / dac_lsb_V + 0.5) * dac_lsb_V
    v = min(v, amplifier_max_V)
    conductance = 1.0 / (f.resistance(tw) + r2_ohm) + 1.0 / (2.0 * r1_ohm)
    return min(v, amplifier_max_A / conductance)


def bridge_reading(v_e: float, f: FibreConstants, tw: float, r2_ohm: float, gain: float, offset_V: float,
                   noise_V: float, adc_range_V: float, adc_lsb_V: float) -> float:
    """The AD board's reading [V]: eq. (14)'s forward model, offset and noise, clipped and rounded."""
    v = noise_V
    if v_e > 0.0:
        v += gain * v_e * (r2_ohm / (f.resistance(tw) + r2_ohm) - 0.5) + offset_V
    v = min(max(v, -adc_range_V), adc_range_V - adc_lsb_V)
    return math.floor(v / adc_lsb_V + 0.5) * adc_lsb_V

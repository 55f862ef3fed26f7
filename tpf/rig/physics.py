"""The definition of the virtual rig's physics: heat-transfer laws, node rates, joint, instruments.

These are textbook relations, not the paper's model: the rig is built from them
so that the paper's one-node linearised model (eqs. 5-7) is a genuine
approximation of it, with a genuine mismatch.

This module is the one definition. Its forms elsewhere:

* :func:`node_rates` is plain arithmetic and is used as it stands: compiled by
  Numba in :mod:`tpf.rig.core` (the single-run rig), called on NumPy arrays in
  :mod:`tpf.batch`, and on CasADi symbols in :mod:`tpf.analysis.bound`.
* The convection law, the joint and the instruments need branches (``abs``,
  a floor, quantisation) that each backend writes its own way (Numba scalars,
  ``np.where``, smooth CasADi expressions). Those kernels are held to the
  readable definitions here, :func:`mixed_convection_h`, :func:`fibre_rates`,
  :func:`joint_rate`, :func:`applied_voltage` and :func:`bridge_reading`, by one
  conformance test (``tests/test_physics_conformance.py``) over random states.

All temperatures are in degrees Celsius unless the name says kelvin.
"""

from __future__ import annotations

import math

from ..params import FibreParams, RigStructure

__all__ = [
    "STEFAN_BOLTZMANN",
    "GRAVITY",
    "KELVIN",
    "air_conductivity",
    "air_kinematic_viscosity",
    "AIR_PRANDTL",
    "churchill_chu_h",
    "churchill_bernstein_nu",
    "mixed_convection_h",
    "power_law_h",
    "convection_h",
    "radiative_flux",
    "copper_resistance",
    "FibreConstants",
    "node_rates",
    "fibre_rates",
    "joint_rate",
    "creep_rate",
    "creep_stiffness",
    "heun_step",
    "applied_voltage",
    "bridge_reading",
]

STEFAN_BOLTZMANN = 5.670374419e-8  # W / (m^2 K^4)
GRAVITY = 9.80665  # m / s^2
KELVIN = 273.15
AIR_PRANDTL = 0.71  # dry air, 0..150 degC, nearly constant

# Churchill-Chu denominator: [1 + (0.559/Pr)^(9/16)]^(8/27), constant for fixed Pr.
_CC_DENOM = (1.0 + (0.559 / AIR_PRANDTL) ** (9.0 / 16.0)) ** (8.0 / 27.0)
_CC_NUM = 0.387 / _CC_DENOM
_NU0 = 1.33e-5  # kinematic viscosity of air at 0 degC [m^2/s]
_RA_CONST = GRAVITY * AIR_PRANDTL / (_NU0 * _NU0)


def air_conductivity(film_C: float) -> float:
    """Thermal conductivity of air [W/(m K)] at the film temperature.

    Power-law fit to tabulated values: 0.0241 at 0 degC, 0.0314 at 100 degC.
    """
    return 0.0241 * ((film_C + KELVIN) / KELVIN) ** 0.81


def air_kinematic_viscosity(film_C: float) -> float:
    """Kinematic viscosity of air [m^2/s] at the film temperature.

    Power-law fit to tabulated values: 1.33e-5 at 0 degC, 2.30e-5 at 100 degC.
    """
    return 1.33e-5 * ((film_C + KELVIN) / KELVIN) ** 1.75


def churchill_chu_h(surface_C: float, ambient_C: float, diameter_m: float) -> float:
    """Natural-convection coefficient of a long horizontal cylinder [W/(m^2 K)].

    Churchill and Chu (1975):
    ``Nu = {0.60 + 0.387 Ra^(1/6) / [1 + (0.559/Pr)^(9/16)]^(8/27)}^2``,
    valid for ``Ra <= 1e12`` and used here at the very small Rayleigh numbers
    (0.01 to 2) of a 0.6 mm fibre. Air properties are taken at the film
    temperature (:func:`air_conductivity`, :func:`air_kinematic_viscosity`);
    the expansion coefficient is that of an ideal gas, ``1/T_film``.

    Parameters
    ----------
    surface_C, ambient_C
        Surface and far-field air temperature [degC].
    diameter_m
        Outer diameter of the cylinder [m].

    Returns
    -------
    float
        Heat-transfer coefficient; for a vanishing temperature difference it
        tends to the conduction limit ``0.36 k / D``.
    """
    film_k = 0.5 * (surface_C + ambient_C) + KELVIN
    # Ra = g beta dT D^3 Pr / nu^2 with nu = nu0 (T/T0)^1.75 and beta = 1/T: the
    # temperature powers combine to T^-4.5, so Ra^(1/6) needs a single power.
    x = film_k / KELVIN
    ra = _RA_CONST * abs(surface_C - ambient_C) * diameter_m**3 / (film_k * x**3.5)
    root = 0.60 + _CC_NUM * ra ** (1.0 / 6.0)
    return root * root * 0.0241 * x**0.81 / diameter_m


_CB_FACTOR = 0.62 * AIR_PRANDTL ** (1.0 / 3.0) / (1.0 + (0.4 / AIR_PRANDTL) ** (2.0 / 3.0)) ** 0.25


def churchill_bernstein_nu(reynolds: float) -> float:
    """Forced-convection Nusselt number of a cylinder in cross flow (Churchill and Bernstein, 1977).

    ``Nu = 0.3 + 0.62 Re^(1/2) Pr^(1/3) / [1 + (0.4/Pr)^(2/3)]^(1/4) [1 + (Re/282000)^(5/8)]^(4/5)``;
    the last factor is 1 to within 1e-4 at the Reynolds numbers of a fibre
    (Re < 50) and is dropped.
    """
    return 0.3 + _CB_FACTOR * reynolds**0.5


def mixed_convection_h(surface_C: float, ambient_C: float, diameter_m: float, air_speed_m_per_s: float) -> float:
    """Heat-transfer coefficient [W/(m^2 K)] of natural and forced convection combined.

    The thermostatic chamber's fan keeps the air moving slowly past the
    fibre, so neither limit holds alone. Churchill's rule combines the two
    Nusselt numbers, ``Nu^3 = Nu_N^3 + Nu_F^3`` (natural: Churchill-Chu,
    :func:`churchill_chu_h`; forced: :func:`churchill_bernstein_nu`).
    With no air speed this is :func:`churchill_chu_h`.
    """
    h_nat = churchill_chu_h(surface_C, ambient_C, diameter_m)
    if air_speed_m_per_s <= 0.0:
        return h_nat
    film = 0.5 * (surface_C + ambient_C)
    k_over_d = air_conductivity(film) / diameter_m
    nu_n = h_nat / k_over_d
    nu_f = churchill_bernstein_nu(air_speed_m_per_s * diameter_m / air_kinematic_viscosity(film))
    return (nu_n**3 + nu_f**3) ** (1.0 / 3.0) * k_over_d


def power_law_h(surface_C: float, ambient_C: float, structure: RigStructure) -> float:
    """Convection coefficient [W/(m^2 K)] of the power law ``h = h_ref (|T_s - T_a| / dT_ref)^n``.

    The form of laminar natural convection from a body whose boundary layer
    is thin beside its size (``Nu ~ Ra^(1/4)``, so ``h ~ dT^(1/4)``): the
    alternative law of the ``"power"`` structure (:class:`~tpf.params.RigStructure`,
    :mod:`tpf.rig.structures`). It vanishes at ambient, where the calibrated
    rig's mixed law keeps its forced part.
    """
    return structure.power_h_ref_W_per_m2K * (abs(surface_C - ambient_C) / structure.power_dT_ref_K) ** structure.power_exponent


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
    """Resistance of a copper wire at ``temperature_C`` [ohm].

    The linear law ``R(T) = R20 (1 + alpha (T - 20))`` with alpha taken at
    20 degC (0.00393 1/K for annealed copper), scaled so that
    ``R(ref_C) = r_ref_ohm``.
    """
    r20 = r_ref_ohm / (1.0 + tcr_per_K * (ref_C - tcr_ref_C))
    return r20 * (1.0 + tcr_per_K * (temperature_C - tcr_ref_C))


# --------------------------------------------------------------------------- the rig, defined
class FibreConstants:
    """One fibre's constants as the rig's equations use them, from its :class:`~tpf.params.FibreParams`.

    Heat capacities ``cw``, ``cf`` [J/K]; winding-fibre conductance ``gwf``
    [W/K]; convecting areas ``aw``, ``af`` of winding and fibre [m^2]; lead and
    end conductances [W/K]; ``eps_sigma_*`` = emissivity x Stefan-Boltzmann x
    area [W/K^4]; outer diameter ``d_out`` [m]; copper's ``r20`` [ohm] and
    ``alpha`` [1/K] (:func:`copper_resistance` with the reference at 20 degC);
    torsion stiffness ``k0`` [N m/rad] and its temperature coefficient
    ``beta_k`` [1/K]; torque coefficient ``c`` [N m/K] and damping ``b``
    [N m s/rad].
    """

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
    """Rates of change [K/s] of one fibre's winding and fibre nodes.

    ``C_w dT_w/dt = P - G_wf (T_w - T_f) - G_w (T_w - T_a) - q_rad,w`` and
    ``C_f dT_f/dt = G_wf (T_w - T_f) - G_f (T_f - T_a) - q_rad,f``, with the
    Joule power ``P = V^2 R / (R + R2)^2`` of the squared drive ``v2`` and
    ``R = r0 + r20a T_w`` (the copper law); ``gw``, ``gf`` are the loss
    conductances (convection and conduction), ``tak4`` is
    ``(T_a + 273.15)^4``. Plain arithmetic, the same source for floats
    (compiled by Numba), NumPy arrays and CasADi symbols.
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
    """The readable definition of one fibre's node rates [K/s] under drive ``v`` [V] at ambient ``ta``.

    Joule heating through the bridge arm ``R2``, the copper law, mixed
    convection (:func:`mixed_convection_h`, at the winding's temperature, for
    both nodes, unless the coefficient ``h`` [W/(m^2 K)] is given),
    conduction to the leads and ends, grey-body radiation
    (:func:`radiative_flux`). ``structure`` may replace the convection law
    (:func:`convection_h`).
    """
    R = f.resistance(tw)
    power = v * v * R / (R + r2_ohm) ** 2
    if h is None:
        h = convection_h(tw, ta, f.d_out, air_speed_m_per_s, structure)
    q_wf = f.gwf * (tw - tf)
    rad_w = radiative_flux(tw, ta, 1.0) / STEFAN_BOLTZMANN * f.eps_sigma_w
    rad_f = radiative_flux(tf, ta, 1.0) / STEFAN_BOLTZMANN * f.eps_sigma_f
    dw = (power - q_wf - (h * f.aw + f.g_lead) * (tw - ta) - rad_w) / f.cw
    df = (q_wf - (h * f.af + f.g_end) * (tf - ta) - rad_f) / f.cf
    return dw, df


def creep_stiffness(a: FibreConstants, b: FibreConstants, structure: RigStructure | None) -> float:
    """Stiffness [N m/rad] of the joint's relaxing arm: ``creep_fraction (k0_A + k0_B)`` (0 without creep)."""
    return 0.0 if structure is None else structure.creep_fraction * (a.k0 + b.k0)


def joint_rate(a: FibreConstants, b: FibreConstants, t0: float, tf_a: float, tf_b: float, theta: float,
               structure: RigStructure | None = None, creep_angle: float = 0.0) -> float:
    """Angle rate [rad/s] of the light, overdamped centre joint both fibres act on.

    ``(b_A + b_B) dtheta/dt = c_A (T_f,A - T_0) - c_B (T_f,B - T_0) - (k_A(T_f,A) + k_B(T_f,B)) theta``.

    A :class:`~tpf.params.RigStructure` adds two terms: each fibre's torque
    grows with its temperature, ``c (T_f - T_0) (1 + gamma (T_f - T_0))``;
    and a relaxing (Maxwell) arm of stiffness ``k_c`` (:func:`creep_stiffness`)
    pulls with ``-k_c (theta - phi)``, where ``phi`` (``creep_angle``) is its
    dashpot's position (:func:`creep_rate`).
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
    """One step of the rig's integrator: Heun's method over ``dt`` with the drives held (zero-order hold).

    ``x = (T_w,A, T_f,A, T_w,B, T_f,B, theta)``, and the creep arm's ``phi``
    sixth when ``structure`` has creep. Each fibre's convection
    coefficient is taken at the start of the step (it varies weakly with
    temperature and barely changes in 10 ms); everything else is evaluated at
    both stages. ``t0`` is the torque-free temperature.
    """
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
    """The voltage the DA board and power amplifier apply for a command ``v_cmd`` [V].

    Unipolar (a command that is not positive, or not a number, gives 0 V);
    rounded to the DA board's step; limited to the amplifier's voltage, and to
    its current into the bridge (heater arm ``R(T_w) + R2`` in parallel with
    the reference arm ``2 R1``).
    """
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
    """What the AD board reads from the bridge amplifier [V] (eq. 14's forward model with the instruments).

    ``V_out = (R4/R3) V_e (R2/(R + R2) - 1/2) + offset + noise`` (no signal
    while the drive is off), clipped to the AD range and rounded to its step.
    """
    v = noise_V
    if v_e > 0.0:
        v += gain * v_e * (r2_ohm / (f.resistance(tw) + r2_ohm) - 0.5) + offset_V
    v = min(max(v, -adc_range_V), adc_range_V - adc_lsb_V)
    return math.floor(v / adc_lsb_V + 0.5) * adc_lsb_V

"""Heat-transfer correlations and material laws used by the virtual rig.

These are textbook relations, not the paper's model: the rig is built from them
so that the paper's one-node linearised model (eqs. 5-7) is a genuine
approximation of it, with a genuine mismatch.

All temperatures are in degrees Celsius unless the name says kelvin.
"""

from __future__ import annotations

import math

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
    "radiative_flux",
    "copper_resistance",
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

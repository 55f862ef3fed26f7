"""Frozen parameter sets, validated when they are made.

Three kinds of parameters live here:

* the *controller's* parameters, the ones the paper names (gains, limits,
  the filter constant tau and the sampling period): :class:`ControllerConfig`;
* the *identified model* of section II: :class:`AngleModel` (c, b, k_s of
  eq. 1) and :class:`ThermalModel` (b1..b5 of eq. 7);
* the *virtual rig's physics and instruments*: :class:`Bridge`,
  :class:`FibreParams`, :class:`Instruments` and :class:`RigParams`. These are
  what the simulation is built from; a controller never sees them, except the
  bridge resistors, which a real experimenter also knows.

Every value that is not from the paper carries its reason in a comment. Values
marked *calibrated* were chosen by :func:`tpfbook.calibrate.calibrate_rig` within
the plausible range given beside them.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field, fields, replace
from typing import Any

from . import paper
from .errors import ParameterError

__all__ = [
    "Bridge",
    "FibreParams",
    "Instruments",
    "RigParams",
    "RigStructure",
    "CONVECTION_LAWS",
    "ControllerConfig",
    "AngleModel",
    "ThermalModel",
    "COPPER_TCR_PER_K",
    "MAX_SOFTENING_PER_K",
    "expect",
    "QUADRATIC_RANGE_PER_K",
]

#: Temperature coefficient of resistance of annealed copper at 20 degC [1/K] (handbook value; the
#: paper's heater is enamelled copper wire). The rig's fibres default to it, and it is what a
#: controller designer would assume (Kalman sensor model, predicted feed-forward resistance, interlock).
COPPER_TCR_PER_K = 0.00393

#: Largest stiffness softening an :class:`AngleModel` accepts [1/K]: at it, half the spring's
#: stiffness is left at a rise of 125 K, beyond the controllers' 115 K interlock, so the softened
#: eq. (1) stays a stable first-order lag over every rise a run can reach.
MAX_SOFTENING_PER_K = 0.004

#: Range of the quadratic torque term of an :class:`AngleModel` [1/K]: from the most negative value that
#: keeps the torque rising with the temperature up to a 125 K rise (``1 + 2 q dT > 0``) to a growth of
#: 5 % per kelvin (a torque six times the linear one at 100 K, beyond any fibre we know of).
QUADRATIC_RANGE_PER_K = (-0.004, 0.05)


def expect(value: Any, cls: type, name: str) -> Any:
    """``value`` if it is a ``cls``; else a :class:`ParameterError` naming ``name`` and what was expected.

    For the identified models it says when the two were swapped (an
    :class:`AngleModel` where a :class:`ThermalModel` belongs, or the other way).
    """
    if isinstance(value, cls):
        return value
    hint = ""
    swapped = {"ThermalModel": "AngleModel", "AngleModel": "ThermalModel"}.get(cls.__name__)
    if swapped is not None and type(value).__name__ == swapped:
        hint = " (were the thermal and angle models swapped? thermal is eq. (7), angle eq. (1))"
    elif type(value).__name__ == "IdentificationResult":
        hint = f" (the identification result holds it: use .{'thermal' if cls.__name__ == 'ThermalModel' else 'angle'})"
    raise ParameterError(f"{name} must be a tpf.{cls.__name__}, got {type(value).__name__}{hint}")


def _check_finite(obj: Any) -> None:
    for f in fields(obj):
        value = getattr(obj, f.name)
        if f.type in ("float", "int") and (isinstance(value, bool) or not isinstance(value, numbers.Real)):
            raise ParameterError(f"{type(obj).__name__}.{f.name} must be a number, got {value!r}")
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            continue
        if not math.isfinite(value):
            raise ParameterError(f"{type(obj).__name__}.{f.name} must be finite, got {value!r}")


def _check_positive(obj: Any, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not value > 0:
            raise ParameterError(f"{type(obj).__name__}.{name} must be > 0, got {value!r}")


def _check_nonnegative(obj: Any, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not value >= 0:
            raise ParameterError(f"{type(obj).__name__}.{name} must be >= 0, got {value!r}")


class _Validated:
    """Mixin: numeric fields must be finite; subclasses add their own checks."""

    def __post_init__(self) -> None:
        _check_finite(self)
        self._validate()

    def _validate(self) -> None:  # pragma: no cover - overridden
        pass

    def replace(self, **changes: Any):
        """Return a copy with ``changes`` applied (and validated again)."""
        return replace(self, **changes)


# --------------------------------------------------------------------------- bridge
#: Resistors a bench circuit can hold [ohm]: outside this, eq. (14) is ill-conditioned (a 1e-300 ohm R2 gives
#: b2 = -49,563) or overflows (1e300 ohm).
RESISTOR_RANGE_OHM = (0.01, 1e8)
#: Converter resolutions the instruments may have [bits] (up to 64: a noise-free study uses 48 bits to
#: switch quantisation off; beyond 64 the count 2^bits is no longer a sensible resolution).
CONVERTER_BITS = (1, 64)
#: Smallest b3 of eq. (7) [K/V^2 per sample]: below it, a 4 V step would need about twenty years at 100 Hz to
#: heat the fibre by 1 K. (Eq. 8 divides by b3 + b5 dR; the controller bounds what that gives.)
MIN_B3 = 1e-12
#: Largest magnitude of b2..b5 of eq. (7): beyond it a milliohm or a millivolt squared would move the
#: estimate by more than a thousand kelvin in one sample.
MAX_THERMAL_COEFFICIENT = 1e6


@dataclass(frozen=True)
class Bridge(_Validated):
    """The sensing module: one-gauge Wheatstone bridge and difference amplifier.

    Our reading of the circuit behind eq. (14): the heater ``R_TPF`` and ``R2``
    form one arm across the drive ``V_e``; two equal resistors ``R1`` form the
    reference arm (mid-point at ``V_e/2``); a difference amplifier with input
    resistors ``R3`` and feedback resistors ``R4`` (gain ``R4/R3``) gives

    ``V_out = (R4/R3) V_e (R2/(R_TPF + R2) - 1/2)``,

    whose inverse is exactly eq. (14). Because ``R2`` is in series with the
    heater, it also limits the heating current (see :mod:`tpf.models`).

    Attributes
    ----------
    R1_ohm
        Each of the two equal reference-arm resistors. 1 kohm: draws only
        4 mA at 4 V, so the reference arm neither loads the amplifier nor heats.
    R2_ohm
        Series resistor of the heater arm, *calibrated* among E24 values
        from 5.6 to 6.8 ohm: 6.2 ohm limits the heating power at 4 V to
        0.26 W with the heater at 25 degC, 0.29 W once it has settled at
        66 degC (a series resistor of a few to ten ohms against the 0.8 ohm heater
        keeps the drive near 0.1 to 0.5 W over the 0.1-4 V range); it dissipates
        2 W itself, a 5 W wire-wound part.
    R3_ohm, R4_ohm
        Amplifier input and feedback resistors, gain ``R4/R3 = 5``: at
        ``V_max = 4 V`` the output is about 7.7 V, inside the AD board's
        +/-10 V range.
    """

    R1_ohm: float = 1000.0
    R2_ohm: float = 6.2
    R3_ohm: float = 2000.0
    R4_ohm: float = 10000.0

    def _validate(self) -> None:
        _check_positive(self, "R1_ohm", "R2_ohm", "R3_ohm", "R4_ohm")
        lo, hi = RESISTOR_RANGE_OHM
        for name in ("R1_ohm", "R2_ohm", "R3_ohm", "R4_ohm"):
            value = getattr(self, name)
            if not lo <= value <= hi:
                raise ParameterError(f"Bridge.{name} must be a resistor of {lo:g} to {hi:g} ohm, got {value!r}")

    @property
    def gain(self) -> float:
        """Amplifier gain ``R4/R3``."""
        return self.R4_ohm / self.R3_ohm

    def as_dict(self) -> dict[str, float]:
        return {"R1_ohm": self.R1_ohm, "R2_ohm": self.R2_ohm,
                "R3_ohm": self.R3_ohm, "R4_ohm": self.R4_ohm}


# --------------------------------------------------------------------------- fibre
@dataclass(frozen=True)
class FibreParams(_Validated):
    """Physics of one twisted fibre with its wound heater (two thermal nodes).

    Node *w* is the copper heater, node *f* the nylon fibre. The heater is what
    the bridge measures (its resistance) and what the camera mostly sees; the
    fibre is what twists. The paper's model lumps them into one node.

    Attributes
    ----------
    fibre_diameter_m, fibre_length_m, wire_diameter_m
        From the paper: 0.403 mm nylon, 25 mm long, 0.1 mm enamelled copper.
    heater_resistance_ohm, heater_reference_C
        From the paper: 0.8 ohm in all, taken at the chamber's 25 degC.
    copper_tcr_per_K
        Temperature coefficient of annealed copper at 20 degC, the handbook
        value :data:`COPPER_TCR_PER_K` (the paper's heater is copper wire).
    copper_resistivity_ohm_m
        Annealed copper at 20 degC, 1.68e-8 ohm m: with the wire's diameter
        and resistance it fixes the wire's length (about 0.37 m).
    copper_heat_capacity_J_per_m3K, nylon_density_kg_per_m3, nylon_specific_heat_J_per_kgK
        Handbook material data of copper and nylon 6,6; nylon's specific heat is the middle of
        1300 to 1700 J/(kg K). The wire length follows from its resistance.
    wire_fibre_conductance_W_per_K
        Contact conductance between winding and fibre. Chosen: the enamel
        (about 8 um, k ~ 0.2 W/(m K)) over a line contact along 0.37 m of
        wire gives ~0.2 W/K; air gaps at the contact cut that several-fold.
        0.03 W/K puts the wire-fibre lag at about 0.12 s.
    wire_coverage
        Fraction of the outer surface that is winding rather than bare
        fibre: 234 turns of 0.1 mm wire cover 23.4 of the 25 mm.
    surface_factor
        Chosen: the wound surface is corrugated, so its convecting and
        radiating area exceeds the envelope cylinder's (up to pi/2 for a
        surface of half-cylinders, less since the grooves see little air
        flow): 1.2.
    emissivity
        Enamel (an organic coating), about 0.9, the handbook emissivity of
        varnishes and polymers in the infrared.
    lead_conductance_W_per_K
        Conduction from the heater into its copper leads and terminals:
        two 0.1 mm copper leads of 10 mm give 6e-4 W/K.
    end_conductance_W_per_K
        Conduction from the fibre into its two clamps, through 12.5 mm of
        nylon on each side: about 1e-5 W/K.
    shear_modulus_Pa
        Nylon 6 below its glass transition: 0.5 GPa (range 0.2 to 0.8).
    shear_modulus_tc_per_K
        Chosen: relative softening of the fibre per kelvin (0.4 %/K): nylon
        softens through its glass transition near 50 degC, so the passive
        stiffness of a heated fibre falls, a nonlinearity eq. (1) ignores.
    torque_coefficient_Nm_per_K
        Chosen: Yip's temperature coefficient c, the untwisting torque per
        kelvin of the fibre. With the pair's stiffness it sets the stroke,
        about 0.4 deg/K at the joint: 16 deg needs a rise of about 38 K, a few
        tens of kelvin as for the nylon actuators of Haines et al. (2014) and
        Yip and Niemeyer (2015).
    viscosity_Nms_per_rad
        Chosen: internal damping b of the twisted fibre, giving a
        mechanical time constant ``b_total / k_total`` of about 0.3 s.
    """

    fibre_diameter_m: float = 0.403e-3
    fibre_length_m: float = 25e-3
    wire_diameter_m: float = 0.1e-3
    heater_resistance_ohm: float = 0.8
    heater_reference_C: float = 25.0
    copper_tcr_per_K: float = COPPER_TCR_PER_K
    copper_resistivity_ohm_m: float = 1.68e-8
    copper_heat_capacity_J_per_m3K: float = 3.45e6
    nylon_density_kg_per_m3: float = 1140.0
    nylon_specific_heat_J_per_kgK: float = 1500.0
    wire_fibre_conductance_W_per_K: float = 0.03
    wire_coverage: float = 0.94
    surface_factor: float = 1.2
    emissivity: float = 0.9
    lead_conductance_W_per_K: float = 6e-4
    end_conductance_W_per_K: float = 1e-5
    shear_modulus_Pa: float = 0.5e9
    shear_modulus_tc_per_K: float = 0.004
    torque_coefficient_Nm_per_K: float = 7.0e-7
    viscosity_Nms_per_rad: float = 1.5e-5

    def _validate(self) -> None:
        _check_positive(
            self, "fibre_diameter_m", "fibre_length_m", "wire_diameter_m",
            "heater_resistance_ohm", "copper_tcr_per_K", "copper_resistivity_ohm_m",
            "copper_heat_capacity_J_per_m3K", "nylon_density_kg_per_m3",
            "nylon_specific_heat_J_per_kgK", "wire_fibre_conductance_W_per_K",
            "surface_factor", "shear_modulus_Pa", "torque_coefficient_Nm_per_K",
            "viscosity_Nms_per_rad",
        )
        _check_nonnegative(self, "lead_conductance_W_per_K", "end_conductance_W_per_K",
                           "shear_modulus_tc_per_K")
        if not 0.0 < self.wire_coverage <= 1.0:
            raise ParameterError(f"FibreParams.wire_coverage must be in (0, 1], got {self.wire_coverage}")
        if not 0.0 <= self.emissivity <= 1.0:
            raise ParameterError(f"FibreParams.emissivity must be in [0, 1], got {self.emissivity}")

    # derived quantities ---------------------------------------------------
    @property
    def wire_length_m(self) -> float:
        """Length of heater wire implied by its resistance (about 0.37 m)."""
        area = math.pi * self.wire_diameter_m**2 / 4.0
        r20 = self.heater_resistance_ohm / (1.0 + self.copper_tcr_per_K * (self.heater_reference_C - 20.0))
        return r20 * area / self.copper_resistivity_ohm_m

    @property
    def wire_heat_capacity_J_per_K(self) -> float:
        """Heat capacity of the copper winding (about 0.010 J/K)."""
        volume = math.pi * self.wire_diameter_m**2 / 4.0 * self.wire_length_m
        return volume * self.copper_heat_capacity_J_per_m3K

    @property
    def fibre_heat_capacity_J_per_K(self) -> float:
        """Heat capacity of the nylon fibre (about 0.0055 J/K)."""
        volume = math.pi * self.fibre_diameter_m**2 / 4.0 * self.fibre_length_m
        return volume * self.nylon_density_kg_per_m3 * self.nylon_specific_heat_J_per_kgK

    @property
    def outer_diameter_m(self) -> float:
        """Diameter of the wound fibre: fibre plus two wire diameters."""
        return self.fibre_diameter_m + 2.0 * self.wire_diameter_m

    @property
    def envelope_area_m2(self) -> float:
        """Area of the envelope cylinder of the wound fibre."""
        return math.pi * self.outer_diameter_m * self.fibre_length_m

    @property
    def torsion_stiffness_Nm_per_rad(self) -> float:
        """Passive torsional stiffness ``G J / L`` with ``J = pi d^4 / 32``.

        About 5.2e-5 N m/rad for 0.5 GPa; shear moduli of 0.2 to 0.8 GPa, the
        range of drawn nylon, give 2.1e-5 to 8.3e-5 N m/rad.
        """
        polar = math.pi * self.fibre_diameter_m**4 / 32.0
        return self.shear_modulus_Pa * polar / self.fibre_length_m


# --------------------------------------------------------------------------- instruments
@dataclass(frozen=True)
class Instruments(_Validated):
    """Noise, resolution and range of the rig's instruments.

    Attributes
    ----------
    adc_range_V, adc_bits
        AD board (PEX 321216): 16 bit over +/-10 V, one count is 0.305 mV.
    bridge_noise_V
        Chosen: noise at the AD input, amplifier and pick-up together,
        0.4 mV rms (about 1.3 counts). At 4 V drive this is 0.05 K of
        heater temperature; at V_min = 0.1 V it is about 2 K.
    bridge_offset_V
        Chosen: residual offset of the amplifier after trimming, 0.1 mV.
    dac_range_V, dac_bits
        DA board (PEX 340416): 16 bit over +/-10 V.
    amplifier_gain, amplifier_max_V, amplifier_max_A
        Power supply (PMX35-3A) under external analogue control:
        0..10 V in for 0..35 V out, at most 3 A. This is the range of the
        drive: the virtual rig clips a command outside 0..35 V (or one that
        would draw more than 3 A) and counts it
        (:attr:`tpf.rig.VirtualRig.protection`,
        :attr:`tpf.loop.RunResult.clipped_samples`).
    encoder_resolution_deg
        Chosen: 16,000 counts per turn (4 x 4,000 lines), 0.0225 deg.
    camera_noise_K, camera_resolution_K, camera_gain, camera_offset_K
        Thermographic camera (PI 230 class): 0.1 K noise and display
        resolution; the 0.6 mm target does not fill the pixel, so the
        reading is pulled 2 % toward the background (gain 0.98); an
        absolute offset of +0.5 K (within its +/-2 K accuracy).
    camera_wire_weight
        Share of the heater in the camera's reading: the winding covers
        94 % of the surface it sees, so 0.9.
    """

    adc_range_V: float = 10.0
    adc_bits: int = 16
    bridge_noise_V: float = 0.4e-3
    bridge_offset_V: float = 0.1e-3
    dac_range_V: float = 10.0
    dac_bits: int = 16
    amplifier_gain: float = 3.5
    amplifier_max_V: float = 35.0
    amplifier_max_A: float = 3.0
    encoder_resolution_deg: float = 0.0225
    camera_noise_K: float = 0.1
    camera_resolution_K: float = 0.1
    camera_gain: float = 0.98
    camera_offset_K: float = 0.5
    camera_wire_weight: float = 0.9

    def _validate(self) -> None:
        _check_positive(self, "adc_range_V", "adc_bits", "dac_range_V", "dac_bits",
                        "amplifier_gain", "amplifier_max_V", "amplifier_max_A", "camera_gain")
        _check_nonnegative(self, "bridge_noise_V", "encoder_resolution_deg", "camera_noise_K",
                           "camera_resolution_K")
        if not 0.0 <= self.camera_wire_weight <= 1.0:
            raise ParameterError("Instruments.camera_wire_weight must be in [0, 1]")
        lo, hi = CONVERTER_BITS
        for name in ("adc_bits", "dac_bits"):
            value = getattr(self, name)
            if not isinstance(value, numbers.Integral) or not lo <= value <= hi:
                raise ParameterError(f"Instruments.{name} must be a whole number of bits from {lo} to {hi}, "
                                     f"got {value!r}")

    @property
    def adc_lsb_V(self) -> float:
        """One AD count [V]: the full +/- range over 2^bits (0.305 mV)."""
        return 2.0 * self.adc_range_V / 2**self.adc_bits

    @property
    def dac_lsb_V(self) -> float:
        """One DA count, referred to the power amplifier's output."""
        return 2.0 * self.dac_range_V / 2**self.dac_bits * self.amplifier_gain


# --------------------------------------------------------------------------- rig
#: The convection laws the virtual rig knows (:class:`RigStructure`).
CONVECTION_LAWS = ("mixed", "power")


@dataclass(frozen=True)
class RigStructure(_Validated):
    """Structural options of the virtual rig's physics: terms the calibrated rig does not have.

    The default is the calibrated rig, whose structure is described in
    :mod:`tpf.rig.virtual`. Each field switches on one term of the same
    physics (:mod:`tpf.rig.physics`); the named variants, with the reasons
    for their numbers, are in :mod:`tpf.rig.structures`.

    Attributes
    ----------
    torque_growth_per_K
        Relative growth of each fibre's torque coefficient per kelvin above
        the torque-free temperature, ``c (1 + gamma (T_f - T_0))`` [1/K];
        0: the torque is linear in the temperature.
    convection
        ``"mixed"`` (the calibrated rig: :func:`tpf.rig.physics.mixed_convection_h`)
        or ``"power"``: ``h = h_ref (|T_w - T_a| / dT_ref)^n``
        (:func:`tpf.rig.physics.power_law_h`).
    power_h_ref_W_per_m2K, power_dT_ref_K, power_exponent
        The power law's coefficient at the reference rise, the rise, and the exponent.
    creep_fraction
        Stiffness of a relaxing (Maxwell) arm in parallel with the joint's
        springs, as a fraction of the pair's passive stiffness; 0: no creep.
    creep_time_s
        Relaxation time of that arm (its damping over its stiffness) [s].
    """

    torque_growth_per_K: float = 0.0
    convection: str = "mixed"
    power_h_ref_W_per_m2K: float = 106.7
    power_dT_ref_K: float = 50.0
    power_exponent: float = 0.25
    creep_fraction: float = 0.0
    creep_time_s: float = 20.0

    def _validate(self) -> None:
        if self.convection not in CONVECTION_LAWS:
            raise ParameterError(f"RigStructure.convection must be one of {CONVECTION_LAWS}, got {self.convection!r}")
        _check_positive(self, "power_h_ref_W_per_m2K", "power_dT_ref_K", "creep_time_s")
        if not 0.0 <= self.power_exponent <= 1.0:
            raise ParameterError(f"RigStructure.power_exponent must be in [0, 1], got {self.power_exponent!r}")
        if not 0.0 <= self.torque_growth_per_K <= 0.05:
            raise ParameterError(f"RigStructure.torque_growth_per_K must be in [0, 0.05] 1/K, "
                                 f"got {self.torque_growth_per_K!r}")
        if not 0.0 <= self.creep_fraction <= 10.0:
            raise ParameterError(f"RigStructure.creep_fraction must be in [0, 10], got {self.creep_fraction!r}")

    @property
    def is_default(self) -> bool:
        """Whether this is the calibrated rig's structure (no extra term)."""
        return self == RigStructure()

    @property
    def has_creep(self) -> bool:
        return self.creep_fraction > 0.0


@dataclass(frozen=True)
class RigParams(_Validated):
    """Everything the virtual rig is built from.

    Attributes
    ----------
    active, opposing
        The two fibres of the antagonistic pair. The active one is heated in
        the paper's experiments; the opposing one is a passive torsion spring
        unless an antagonistic controller drives it.
    bridge
        Each fibre has its own sensing module with these resistors.
    instruments
        Noise and resolution of the sensors and drive.
    ambient_C
        Thermostatic chamber: 25 degC (paper).
    chamber_air_speed_m_per_s
        *Calibrated* (range 0.05 to 0.5 m/s): a thermostatic chamber keeps
        its air uniform with a fan, so the air drifts past the fibre and
        convection is mixed, natural and forced. "Natural cooling" in the
        paper means no active cooling; at these speeds the forced part
        roughly doubles the heat-transfer coefficient of still air.
    sample_period_s
        10 ms (paper).
    rest_voltage_V
        Drive applied before a run starts (the rig settles at it): V_min.
    safe_ceiling_C
        Fibre temperature that must never be exceeded: well below the 180 degC
        at which twisted nylon actuators are heat-set (annealed into their
        coiled shape; Haines et al. 2014), so that the fibre never relaxes.
        The virtual rig warns (:class:`~tpf.errors.OverheatWarning`) when a
        fibre crosses it, and a :class:`~tpf.loop.RunResult` flags the run
        (``over_ceiling``).
    damage_C
        Fibre temperature at which the fibre is damaged, 180 degC: the
        heat-set temperature above (Haines et al. 2014). Nylon 6,6 softens
        through its glass transition near 50 degC, which a fibre survives
        (the softening spring of :class:`FibreParams`), and melts at about
        265 degC (Kohan 1995); a heat-set fibre taken past the temperature it
        was set at relaxes its inserted twist, for good, long before it
        melts. The virtual rig stops with a :class:`~tpf.errors.FibreDamageError`
        when a fibre reaches it.
    structure
        Terms of the physics the calibrated rig does not have (default none):
        :class:`RigStructure`, the variants of :mod:`tpf.rig.structures`.
    """

    active: FibreParams = field(default_factory=FibreParams)
    opposing: FibreParams = field(default_factory=FibreParams)
    bridge: Bridge = field(default_factory=Bridge)
    instruments: Instruments = field(default_factory=Instruments)
    ambient_C: float = 25.0
    chamber_air_speed_m_per_s: float = 0.5
    sample_period_s: float = 0.01
    rest_voltage_V: float = 0.1
    safe_ceiling_C: float = 150.0
    damage_C: float = 180.0
    structure: RigStructure = field(default_factory=RigStructure)

    def _validate(self) -> None:
        _check_positive(self, "sample_period_s")
        _check_nonnegative(self, "rest_voltage_V", "chamber_air_speed_m_per_s")
        if not -20.0 <= self.ambient_C <= 80.0:
            raise ParameterError(f"RigParams.ambient_C must be in [-20, 80] degC, got {self.ambient_C}")
        if not self.ambient_C < self.safe_ceiling_C:
            raise ParameterError("RigParams.safe_ceiling_C must be above the ambient temperature")
        if not self.safe_ceiling_C < self.damage_C:
            raise ParameterError(f"RigParams.damage_C ({self.damage_C!r} degC) must be above the safe ceiling "
                                 f"({self.safe_ceiling_C!r} degC)")


# --------------------------------------------------------------------------- controller
@dataclass(frozen=True)
class ControllerConfig(_Validated):
    """The controller parameters the paper gives (section IV).

    Attributes
    ----------
    kp, ki
        PI gains of eq. (9): 1.4 V^2/K and 0.14 V^2/(K s).
    tau_s
        Time constant of the low-pass filter in eq. (3): 0.7 s.
    dt_s
        Sampling period: 10 ms.
    v_min_V, v_max_V
        Saturation limits of eq. (13): 0.1 V and 4.0 V.
    """

    kp: float = paper.KP
    ki: float = paper.KI
    tau_s: float = paper.TAU_S
    dt_s: float = paper.DT_S
    v_min_V: float = paper.V_MIN_V
    v_max_V: float = paper.V_MAX_V

    def _validate(self) -> None:
        _check_positive(self, "tau_s", "dt_s", "v_max_V")
        _check_nonnegative(self, "kp", "ki", "v_min_V")
        if not self.v_min_V < self.v_max_V:
            raise ParameterError(
                f"ControllerConfig: v_min_V ({self.v_min_V}) must be below v_max_V ({self.v_max_V})")


# --------------------------------------------------------------------------- models
@dataclass(frozen=True)
class AngleModel(_Validated):
    """Parameters of the temperature-to-angle model, eq. (1): ``c dT = b dtheta/dt + k_s theta``.

    With ``softening_per_K`` > 0 the spring softens as the fibre warms,
    ``c dT = b dtheta/dt + k_s (1 - softening_per_K dT) theta``: a nylon
    fibre's shear modulus falls with temperature, so its torsional stiffness
    does too. The paper's eq. (1) is the case ``softening_per_K = 0`` (the
    default); :func:`tpf.identify.identify` fits both
    (``IdentificationResult.angle`` and ``.angle_softening``).

    Angles are in radians inside the model (``theta`` in eq. 1); data files
    and results use degrees.

    Only the ratios ``c/b`` and ``k_s/b`` shape the response of eq. (2), so
    angle and temperature records fix them and nothing more: multiplying all
    three by one factor changes no prediction. :func:`tpf.identify.identify`
    fixes the scale by setting ``k_s`` to the passive stiffness of the pair
    computed from the fibre's geometry and a nominal shear modulus.

    Attributes
    ----------
    c
        Temperature coefficient [N m / K].
    b
        Viscosity coefficient [N m s / rad].
    k_s
        Spring constant [N m / rad] at the start of the record (``dT = 0``).
    softening_per_K
        Relative loss of stiffness per kelvin of rise [1/K]; 0 is the paper's
        eq. (1). At most :data:`MAX_SOFTENING_PER_K`, so that the spring stays
        stiff over every rise the rig can reach.
    quadratic_per_K
        A static nonlinearity of the torque: ``c (dT + q dT^2)`` in place of
        ``c dT`` [1/K]; 0 is eq. (1). In :data:`QUADRATIC_RANGE_PER_K`.
    slow_gain_rad_per_K, slow_time_s
        A second, slow mode added to the angle, ``theta = theta_1 + theta_2``
        with ``slow_time_s dtheta_2/dt = slow_gain_rad_per_K dT - theta_2``
        (a second time constant); gain 0 is eq. (1).

    The candidate structures of :func:`tpf.selection.select_angle_model` are
    these terms, alone or combined.
    """

    c: float
    b: float
    k_s: float
    softening_per_K: float = 0.0
    quadratic_per_K: float = 0.0
    slow_gain_rad_per_K: float = 0.0
    slow_time_s: float = 30.0

    def _validate(self) -> None:
        _check_positive(self, "c", "b", "k_s", "slow_time_s")
        if not 0.0 <= self.softening_per_K <= MAX_SOFTENING_PER_K:
            raise ParameterError(f"AngleModel.softening_per_K must be in [0, {MAX_SOFTENING_PER_K:g}] 1/K, "
                                 f"got {self.softening_per_K!r}")
        lo, hi = QUADRATIC_RANGE_PER_K
        if not lo <= self.quadratic_per_K <= hi:
            raise ParameterError(f"AngleModel.quadratic_per_K must be in [{lo:g}, {hi:g}] 1/K, "
                                 f"got {self.quadratic_per_K!r}")
        if not self.slow_gain_rad_per_K >= 0.0:
            raise ParameterError(f"AngleModel.slow_gain_rad_per_K must be >= 0, got {self.slow_gain_rad_per_K!r}")

    @property
    def is_linear(self) -> bool:
        """Whether this is the paper's eq. (1) (no softening, no quadratic torque, no slow mode)."""
        return self.softening_per_K == 0.0 and self.quadratic_per_K == 0.0 and self.slow_gain_rad_per_K == 0.0

    @property
    def has_slow_mode(self) -> bool:
        """Whether the angle has a second, slow mode (``slow_gain_rad_per_K > 0``)."""
        return self.slow_gain_rad_per_K > 0.0

    def eq1_part(self) -> AngleModel:
        """The paper's eq. (1) with this model's ``c``, ``b``, ``k_s`` (every added term off)."""
        return AngleModel(c=self.c, b=self.b, k_s=self.k_s)

    def stiffness_factor(self, dT_K):
        """``1 - softening_per_K dT``: the spring's stiffness relative to ``k_s`` at a rise ``dT`` [K]."""
        return 1.0 - self.softening_per_K * dT_K

    @property
    def gain_rad_per_K(self) -> float:
        """Static gain ``c / k_s`` of eq. (2)."""
        return self.c / self.k_s

    @property
    def time_constant_s(self) -> float:
        """Time constant ``b / k_s`` of eq. (2)."""
        return self.b / self.k_s


@dataclass(frozen=True)
class ThermalModel(_Validated):
    """Coefficients ``b1..b5`` of the discrete thermal model, eq. (7).

    ``dT_k = b1 dT_{k-1} + b2 dR_k + b3 dV2_k + b4 dR_k^2 + b5 dR_k dV2_k``

    with ``dT`` in kelvin, ``dR = R - R_o`` in ohm and ``dV2 = V^2 - V_o^2`` in
    V^2, where V is the voltage across R2 (see :mod:`tpf.models`). The
    coefficients belong to the sampling period ``dt_s`` they were made for.
    """

    b1: float
    b2: float
    b3: float
    b4: float
    b5: float
    dt_s: float = 0.01

    def _validate(self) -> None:
        _check_positive(self, "dt_s")
        if not 0.0 <= self.b1 < 1.0:
            raise ParameterError(f"ThermalModel.b1 must be in [0, 1) for a stable model, got {self.b1}")
        if not self.b3 > 0.0:
            raise ParameterError(f"ThermalModel.b3 must be > 0 (more drive must heat the fibre: b3 = "
                                 f"dt/(C_v + alpha S_c dt) df/dV^2, and eq. (8) divides by it), got {self.b3}")
        if not MIN_B3 <= self.b3 <= MAX_THERMAL_COEFFICIENT:
            raise ParameterError(f"ThermalModel.b3 must be from {MIN_B3:g} to {MAX_THERMAL_COEFFICIENT:g} K/V^2 "
                                 f"(the drive must heat the fibre measurably), got {self.b3!r}")
        for name in ("b2", "b4", "b5"):
            if not abs(getattr(self, name)) <= MAX_THERMAL_COEFFICIENT:
                raise ParameterError(f"ThermalModel.{name} must be at most {MAX_THERMAL_COEFFICIENT:g} in "
                                     f"magnitude, got {getattr(self, name)!r}")

    def as_dict(self) -> dict[str, float]:
        return {"b1": self.b1, "b2": self.b2, "b3": self.b3, "b4": self.b4, "b5": self.b5}

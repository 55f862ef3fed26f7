"""Frozen parameter sets, validated when made: the controller's, the models of section II (eqs. 1, 7) and the virtual
rig's. A value not from the paper carries its reason; *calibrated* ones come from :mod:`tpfbook.calibrate`."""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field, fields, replace
from typing import Any

from . import paper
from .errors import ParameterError

__all__ = ["Bridge", "FibreParams", "Instruments", "RigParams", "RigStructure", "CONVECTION_LAWS", "ControllerConfig",
           "AngleModel", "ThermalModel", "COPPER_TCR_PER_K", "MAX_SOFTENING_PER_K", "expect", "QUADRATIC_RANGE_PER_K"]

#: Temperature coefficient of resistance of annealed copper at 20 degC [1/K] (handbook; the heater is enamelled
#: copper wire): the rig's default and what a controller designer assumes (Kalman, feed-forward, interlock).
COPPER_TCR_PER_K = 0.00393
#: Largest stiffness softening of an :class:`AngleModel` [1/K]: half the stiffness left at a 125 K rise, beyond
#: the 115 K interlock, so the softened eq. (1) stays a stable lag over every reachable rise.
MAX_SOFTENING_PER_K = 0.004
#: Range of the quadratic torque term [1/K]: the torque still rises with temperature up to 125 K
#: (``1 + 2 q dT > 0``), and at most 5 %/K growth (six times the linear torque at 100 K).
QUADRATIC_RANGE_PER_K = (-0.004, 0.05)
#: Resistors a bench circuit can hold [ohm]: outside, eq. (14) is ill-conditioned or overflows.
RESISTOR_RANGE_OHM = (0.01, 1e8)
#: Converter resolutions [bits] (48 bits switches quantisation off in a noise-free study).
CONVERTER_BITS = (1, 64)
#: Smallest b3 of eq. (7) [K/V^2 per sample]: below it a 4 V step needs years to heat the fibre by 1 K.
MIN_B3 = 1e-12
#: Largest magnitude of b2..b5: beyond it a milliohm would move the estimate by 1,000 K in one sample.
MAX_THERMAL_COEFFICIENT = 1e6
_RESISTORS = ("R1_ohm", "R2_ohm", "R3_ohm", "R4_ohm")


def expect(value: Any, cls: type, name: str) -> Any:
    """``value`` if it is a ``cls``, else a :class:`ParameterError` naming ``name`` (and a swap of the models)."""
    if isinstance(value, cls):
        return value
    hint = ""
    swapped = {"ThermalModel": "AngleModel", "AngleModel": "ThermalModel"}.get(cls.__name__)
    if swapped is not None and type(value).__name__ == swapped:
        hint = " (were the thermal and angle models swapped? thermal is eq. (7), angle eq. (1))"
    elif type(value).__name__ == "IdentificationResult":
        hint = f" (the identification result holds it: use .{'thermal' if cls.__name__ == 'ThermalModel' else 'angle'})"
    raise ParameterError(f"{name} must be a tpf.{cls.__name__}, got {type(value).__name__}{hint}")


class _Validated:
    """Numeric fields must be finite numbers; :meth:`_validate` adds each class's checks."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            number = not isinstance(value, bool) and isinstance(value, numbers.Real)
            if f.type in ("float", "int") and not number:
                raise ParameterError(f"{type(self).__name__}.{f.name} must be a number, got {value!r}")
            if number and not math.isfinite(value):
                raise ParameterError(f"{type(self).__name__}.{f.name} must be finite, got {value!r}")
        self._validate()

    def _validate(self) -> None:  # pragma: no cover - overridden
        pass

    def _positive(self, *names: str) -> None:
        for name in names:
            if not getattr(self, name) > 0:
                raise ParameterError(f"{type(self).__name__}.{name} must be > 0, got {getattr(self, name)!r}")

    def _nonnegative(self, *names: str) -> None:
        for name in names:
            if not getattr(self, name) >= 0:
                raise ParameterError(f"{type(self).__name__}.{name} must be >= 0, got {getattr(self, name)!r}")

    def _within(self, name: str, lo: float, hi: float, unit: str = "", low_open: bool = False) -> None:
        """``lo <= value <= hi`` (``lo < value`` with ``low_open``), else the error naming the range."""
        value = getattr(self, name)
        if not ((lo < value) if low_open else (lo <= value)) or not value <= hi:
            raise ParameterError(f"{type(self).__name__}.{name} must be in {'(' if low_open else '['}{lo:g}, "
                                 f"{hi:g}]{unit}, got {value!r}")

    def replace(self, **changes: Any):
        """A copy with ``changes`` applied (and validated again)."""
        return replace(self, **changes)


@dataclass(frozen=True)
class Bridge(_Validated):
    """The sensing module of eq. (14): heater ``R_TPF`` and ``R2`` in one arm across ``V_e``, two ``R1`` in the
    other, an amplifier of gain ``R4/R3``: ``V_out = (R4/R3) V_e (R2/(R_TPF + R2) - 1/2)``, inverted by eq. (14)."""

    R1_ohm: float = 1000.0   # reference arm: 4 mA at 4 V (no loading, no heating)
    R2_ohm: float = 6.2      # series, *calibrated* among E24 5.6-6.8: 0.26-0.29 W at 4 V; limits the current
    R3_ohm: float = 2000.0   # amplifier input; with R4 gain 5, so 7.7 V at 4 V, inside the AD's +/-10 V
    R4_ohm: float = 10000.0  # amplifier feedback

    def _validate(self) -> None:
        lo, hi = RESISTOR_RANGE_OHM
        for name in _RESISTORS:
            self._positive(name)
            if not lo <= getattr(self, name) <= hi:
                raise ParameterError(f"Bridge.{name} must be a resistor of {lo:g} to {hi:g} ohm, "
                                     f"got {getattr(self, name)!r}")

    @property
    def gain(self) -> float:
        """Amplifier gain ``R4/R3``."""
        return self.R4_ohm / self.R3_ohm

    def as_dict(self) -> dict[str, float]:
        return {k: getattr(self, k) for k in _RESISTORS}


@dataclass(frozen=True)
class FibreParams(_Validated):
    """One twisted fibre with its wound heater: two thermal nodes, the copper winding *w* (what the bridge
    measures) and the nylon fibre *f* (what twists); the paper lumps them into one."""

    fibre_diameter_m: float = 0.403e-3             # the paper: 0.403 mm nylon, 25 mm long,
    fibre_length_m: float = 25e-3
    wire_diameter_m: float = 0.1e-3                # 0.1 mm copper wire, 0.8 ohm at 25 degC
    heater_resistance_ohm: float = 0.8
    heater_reference_C: float = 25.0
    copper_tcr_per_K: float = COPPER_TCR_PER_K     # annealed copper (handbook)
    copper_resistivity_ohm_m: float = 1.68e-8      # fixes the wire's 0.37 m
    copper_heat_capacity_J_per_m3K: float = 3.45e6
    nylon_density_kg_per_m3: float = 1140.0        # nylon 6,6 (handbook)
    nylon_specific_heat_J_per_kgK: float = 1500.0  # the middle of 1300-1700
    wire_fibre_conductance_W_per_K: float = 0.03   # chosen: 8 um enamel, line contact ~0.2 W/K, air gaps: 0.12 s lag
    wire_coverage: float = 0.94                    # share of the surface that is winding: 234 turns of 0.1 mm
    surface_factor: float = 1.2                    # chosen: corrugation convects and radiates more (up to pi/2)
    emissivity: float = 0.9                        # enamel, an organic coating
    lead_conductance_W_per_K: float = 6e-4         # two 10 mm copper leads
    end_conductance_W_per_K: float = 1e-5          # 12.5 mm of nylon to each clamp
    shear_modulus_Pa: float = 0.5e9                # nylon 6 below its glass transition (0.2-0.8 GPa)
    shear_modulus_tc_per_K: float = 0.004          # chosen softening (glass transition near 50 degC), not in eq. (1)
    torque_coefficient_Nm_per_K: float = 7.0e-7    # chosen: Yip's c; 16 deg needs a 38 K rise (Haines 2014, Yip 2015)
    viscosity_Nms_per_rad: float = 1.5e-5          # chosen: a mechanical time constant of about 0.3 s

    def _validate(self) -> None:
        self._positive("fibre_diameter_m", "fibre_length_m", "wire_diameter_m", "heater_resistance_ohm",
                       "copper_tcr_per_K", "copper_resistivity_ohm_m", "copper_heat_capacity_J_per_m3K",
                       "nylon_density_kg_per_m3", "nylon_specific_heat_J_per_kgK", "wire_fibre_conductance_W_per_K",
                       "surface_factor", "shear_modulus_Pa", "torque_coefficient_Nm_per_K", "viscosity_Nms_per_rad")
        self._nonnegative("lead_conductance_W_per_K", "end_conductance_W_per_K", "shear_modulus_tc_per_K")
        self._within("wire_coverage", 0.0, 1.0, low_open=True)
        self._within("emissivity", 0.0, 1.0)

    @property
    def wire_length_m(self) -> float:
        """Heater wire length implied by its resistance (about 0.37 m)."""
        r20 = self.heater_resistance_ohm / (1.0 + self.copper_tcr_per_K * (self.heater_reference_C - 20.0))
        return r20 * (math.pi * self.wire_diameter_m**2 / 4.0) / self.copper_resistivity_ohm_m

    @property
    def wire_heat_capacity_J_per_K(self) -> float:
        """Heat capacity of the winding (about 0.010 J/K)."""
        return math.pi * self.wire_diameter_m**2 / 4.0 * self.wire_length_m * self.copper_heat_capacity_J_per_m3K

    @property
    def fibre_heat_capacity_J_per_K(self) -> float:
        """Heat capacity of the fibre (about 0.0055 J/K)."""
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
        """Passive torsional stiffness ``G J / L``, ``J = pi d^4 / 32`` (5.2e-5 N m/rad at 0.5 GPa)."""
        return self.shear_modulus_Pa * (math.pi * self.fibre_diameter_m**4 / 32.0) / self.fibre_length_m


@dataclass(frozen=True)
class Instruments(_Validated):
    """Noise, resolution and range of the rig's instruments: AD board PEX 321216, DA board PEX 340416 (16 bit over
    +/-10 V), power supply PMX35-3A (0-10 V in for 0-35 V out, at most 3 A; the virtual rig clips a command outside
    and counts it, :attr:`tpf.RunResult.clipped_samples`), a thermographic camera of the PI 230 class."""

    adc_range_V: float = 10.0
    adc_bits: int = 16
    bridge_noise_V: float = 0.4e-3   # chosen: rms at the AD input (0.05 K of heater at 4 V, 2 K at 0.1 V)
    bridge_offset_V: float = 0.1e-3  # trimmed offset
    dac_range_V: float = 10.0
    dac_bits: int = 16
    amplifier_gain: float = 3.5
    amplifier_max_V: float = 35.0
    amplifier_max_A: float = 3.0
    encoder_resolution_deg: float = 0.0225  # chosen: 16,000 counts per turn
    camera_noise_K: float = 0.1
    camera_resolution_K: float = 0.1
    camera_gain: float = 0.98        # the 0.6 mm target does not fill the pixel
    camera_offset_K: float = 0.5     # within the camera's +/-2 K
    camera_wire_weight: float = 0.9  # share of the heater in the reading: the winding covers 94 % of the view

    def _validate(self) -> None:
        self._positive("adc_range_V", "adc_bits", "dac_range_V", "dac_bits", "amplifier_gain", "amplifier_max_V",
                       "amplifier_max_A", "camera_gain")
        self._nonnegative("bridge_noise_V", "encoder_resolution_deg", "camera_noise_K", "camera_resolution_K")
        self._within("camera_wire_weight", 0.0, 1.0)
        lo, hi = CONVERTER_BITS
        for name in ("adc_bits", "dac_bits"):
            value = getattr(self, name)
            if not isinstance(value, numbers.Integral) or not lo <= value <= hi:
                raise ParameterError(f"Instruments.{name} must be a whole number of bits from {lo} to {hi}, "
                                     f"got {value!r}")

    @property
    def adc_lsb_V(self) -> float:
        """One AD count [V]: the full +/- range over 2^bits."""
        return 2.0 * self.adc_range_V / 2**self.adc_bits

    @property
    def dac_lsb_V(self) -> float:
        """One DA count, referred to the power amplifier's output [V]."""
        return 2.0 * self.dac_range_V / 2**self.dac_bits * self.amplifier_gain


#: The convection laws the virtual rig knows (:class:`RigStructure`).
CONVECTION_LAWS = ("mixed", "power")


@dataclass(frozen=True)
class RigStructure(_Validated):
    """Terms of the virtual rig's physics the calibrated rig does not have (the default: none); the named
    variants are in :mod:`tpf.rig.structures`."""

    torque_growth_per_K: float = 0.0     # torque c (1 + gamma (T_f - T_0)) [1/K], in [0, 0.05]; 0 is linear
    convection: str = "mixed"            # "mixed" (physics.mixed_convection_h) or "power" (physics.power_law_h):
    power_h_ref_W_per_m2K: float = 106.7  # h = h_ref (|T_w - T_a| / dT_ref)^n, n in [0, 1]
    power_dT_ref_K: float = 50.0
    power_exponent: float = 0.25
    creep_fraction: float = 0.0          # a relaxing (Maxwell) arm, a share of the pair's stiffness in [0, 10]
    creep_time_s: float = 20.0           # its relaxation time

    def _validate(self) -> None:
        if self.convection not in CONVECTION_LAWS:
            raise ParameterError(f"RigStructure.convection must be one of {CONVECTION_LAWS}, got {self.convection!r}")
        self._positive("power_h_ref_W_per_m2K", "power_dT_ref_K", "creep_time_s")
        self._within("power_exponent", 0.0, 1.0)
        self._within("torque_growth_per_K", 0.0, 0.05, " 1/K")
        self._within("creep_fraction", 0.0, 10.0)

    @property
    def is_default(self) -> bool:
        """Whether this is the calibrated rig's structure (no extra term)."""
        return self == RigStructure()

    @property
    def has_creep(self) -> bool:
        return self.creep_fraction > 0.0


@dataclass(frozen=True)
class RigParams(_Validated):
    """Everything the virtual rig is built from: the antagonistic pair (the heated fibre and the passive spring,
    unless an antagonistic controller drives it), each fibre's bridge, the instruments and :class:`RigStructure`.
    Above ``safe_ceiling_C`` the rig warns (:class:`~tpf.errors.OverheatWarning`) and flags the run; at ``damage_C``
    (the heat-set temperature, Haines et al. 2014; nylon 6,6 melts near 265 degC) it stops with
    :class:`~tpf.errors.FibreDamageError`."""

    active: FibreParams = field(default_factory=FibreParams)
    opposing: FibreParams = field(default_factory=FibreParams)
    bridge: Bridge = field(default_factory=Bridge)
    instruments: Instruments = field(default_factory=Instruments)
    ambient_C: float = 25.0                 # the thermostatic chamber (paper), in [-20, 80]
    chamber_air_speed_m_per_s: float = 0.5  # *calibrated* (0.05-0.5): the fan makes convection mixed
    sample_period_s: float = 0.01           # paper
    rest_voltage_V: float = 0.1             # the drive before a run starts, V_min
    safe_ceiling_C: float = 150.0
    damage_C: float = 180.0
    structure: RigStructure = field(default_factory=RigStructure)

    def _validate(self) -> None:
        self._positive("sample_period_s")
        self._nonnegative("rest_voltage_V", "chamber_air_speed_m_per_s")
        self._within("ambient_C", -20.0, 80.0, " degC")
        if not self.ambient_C < self.safe_ceiling_C:
            raise ParameterError("RigParams.safe_ceiling_C must be above the ambient temperature")
        if not self.safe_ceiling_C < self.damage_C:
            raise ParameterError(f"RigParams.damage_C ({self.damage_C!r} degC) must be above the safe ceiling "
                                 f"({self.safe_ceiling_C!r} degC)")


@dataclass(frozen=True)
class ControllerConfig(_Validated):
    """The controller's parameters (section IV): PI gains ``kp`` [V^2/K] and ``ki`` [V^2/(K s)] of eq. (9), the filter
    constant ``tau_s`` of eq. (3), the sampling period ``dt_s`` and the limits ``v_min_V``, ``v_max_V`` of eq. (13)."""

    kp: float = paper.KP
    ki: float = paper.KI
    tau_s: float = paper.TAU_S
    dt_s: float = paper.DT_S
    v_min_V: float = paper.V_MIN_V
    v_max_V: float = paper.V_MAX_V

    def _validate(self) -> None:
        self._positive("tau_s", "dt_s", "v_max_V")
        self._nonnegative("kp", "ki", "v_min_V")
        if not self.v_min_V < self.v_max_V:
            raise ParameterError(f"ControllerConfig: v_min_V ({self.v_min_V}) must be below v_max_V ({self.v_max_V})")


@dataclass(frozen=True)
class AngleModel(_Validated):
    """The temperature-to-angle model, eq. (1): ``c dT = b dtheta/dt + k_s (1 - s dT) theta`` (radians). The paper's eq.
    (1) has every added term 0 (the default). Only ``c/b`` and ``k_s/b`` shape eq. (2); :func:`tpf.identify` fixes the
    scale by ``k_s``, the pair's passive stiffness. A slow mode ``theta_2``:
    ``slow_time_s dtheta_2/dt = slow_gain_rad_per_K dT - theta_2``."""

    c: float                          # temperature coefficient [N m/K]
    b: float                          # viscosity [N m s/rad]
    k_s: float                        # spring constant at dT = 0 [N m/rad]
    softening_per_K: float = 0.0      # s, at most MAX_SOFTENING_PER_K
    quadratic_per_K: float = 0.0      # torque c (dT + q dT^2), in QUADRATIC_RANGE_PER_K
    slow_gain_rad_per_K: float = 0.0
    slow_time_s: float = 30.0

    def _validate(self) -> None:
        self._positive("c", "b", "k_s", "slow_time_s")
        self._within("softening_per_K", 0.0, MAX_SOFTENING_PER_K, " 1/K")
        self._within("quadratic_per_K", *QUADRATIC_RANGE_PER_K, " 1/K")
        self._nonnegative("slow_gain_rad_per_K")

    @property
    def is_linear(self) -> bool:
        """Whether this is the paper's eq. (1) (no softening, no quadratic torque, no slow mode)."""
        return self.softening_per_K == 0.0 and self.quadratic_per_K == 0.0 and self.slow_gain_rad_per_K == 0.0

    @property
    def has_slow_mode(self) -> bool:
        return self.slow_gain_rad_per_K > 0.0

    def eq1_part(self) -> AngleModel:
        """The paper's eq. (1) with this model's ``c``, ``b``, ``k_s``."""
        return AngleModel(c=self.c, b=self.b, k_s=self.k_s)

    def stiffness_factor(self, dT_K):
        """``1 - softening_per_K dT``: the stiffness relative to ``k_s`` at a rise ``dT`` [K]."""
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
    """The discrete thermal model, eq. (7): ``dT_k = b1 dT_{k-1} + b2 dR_k + b3 dV2_k + b4 dR_k^2 + b5 dR_k dV2_k``
    (``dT`` [K], ``dR = R - R_o`` [ohm], ``dV2 = V^2 - V_o^2`` [V^2], V across R2), for the period ``dt_s``."""

    b1: float
    b2: float
    b3: float
    b4: float
    b5: float
    dt_s: float = 0.01

    def _validate(self) -> None:
        self._positive("dt_s")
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
        return {k: getattr(self, k) for k in ("b1", "b2", "b3", "b4", "b5")}

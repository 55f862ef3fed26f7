"""Virtual rigs of other structures: the calibrated rig with one :class:`~tpf.params.RigStructure` term. ``"creep"``: a
relaxing arm in the joint (0.25 of the stiffness, 20 s); ``"torque"``: torque growing with the rise, constant stiffness;
``"convection"``: laminar ``h = 106.7 (dT / 50 K)^(1/4)`` instead of mixed convection."""

from __future__ import annotations

from dataclasses import dataclass, replace

from ..errors import ParameterError
from ..params import RigParams, RigStructure

__all__ = ["StructureVariant", "STRUCTURE_VARIANTS", "VARIANT_NAMES", "variant_params"]


@dataclass(frozen=True)
class StructureVariant:
    """One rig of another structure: name, one line on what it models, its :class:`~tpf.params.RigStructure`,
    and the fibres' stiffness softening (``FibreParams.shear_modulus_tc_per_K``; ``None``: the calibrated one)."""

    name: str
    models: str
    structure: RigStructure
    softening_per_K: float | None = None

    def params(self, base: RigParams | None = None) -> RigParams:
        """The variant of ``base`` (default the calibrated rig)."""
        base = base if base is not None else RigParams()
        p = replace(base, structure=self.structure)
        if self.softening_per_K is not None:
            p = replace(p, active=replace(p.active, shear_modulus_tc_per_K=self.softening_per_K),
                        opposing=replace(p.opposing, shear_modulus_tc_per_K=self.softening_per_K))
        return p


#: The variants, by name (see the module docstring for what each models and why its numbers).
STRUCTURE_VARIANTS: dict[str, StructureVariant] = {
    v.name: v for v in (
        StructureVariant("creep", "a relaxing arm in the joint: slow creep (stiffness 0.25 x the pair's, 20 s)",
                         RigStructure(creep_fraction=0.25, creep_time_s=20.0)),
        StructureVariant("torque", "torque coefficient growing with the rise (0.005 1/K), constant stiffness",
                         RigStructure(torque_growth_per_K=0.005), softening_per_K=0.0),
        StructureVariant("convection", "laminar natural-convection law h ~ dT^(1/4) instead of mixed convection",
                         RigStructure(convection="power", power_h_ref_W_per_m2K=106.7, power_dT_ref_K=50.0,
                                      power_exponent=0.25)))}
#: Their names, in the order the book shows them.
VARIANT_NAMES: tuple[str, ...] = tuple(STRUCTURE_VARIANTS)


def variant_params(name: str, base: RigParams | None = None) -> RigParams:
    """The :class:`~tpf.params.RigParams` of variant ``name`` (``"ours"``: ``base`` itself)."""
    if name == "ours":
        return base if base is not None else RigParams()
    if name not in STRUCTURE_VARIANTS:
        raise ParameterError(f"unknown rig structure {name!r}: choose 'ours' or one of {', '.join(VARIANT_NAMES)}")
    return STRUCTURE_VARIANTS[name].params(base)

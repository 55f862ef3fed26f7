"""Virtual rigs of other structures: the calibrated rig with a term its physics does not have.

A model identified on a simulator that shares its structure proves little:
eq. (1) with a softening spring is the calibrated rig's own joint law with the
passive fibre at ambient. The variants here differ from the calibrated rig in
the joint or in the heat transfer, so that the pipeline (Table I records,
identification, controllers, the achievable bound) can be run on rigs whose
structure no model of :mod:`tpf` was written for. Each is the calibrated
:class:`~tpf.params.RigParams` with one :class:`~tpf.params.RigStructure`
term switched on (and, for ``"torque"``, the softening it replaces switched
off); the physics is the one definition of :mod:`tpf.rig.physics`, so the rig,
its compiled core and the bound's CasADi model all run it.

The variants
------------

``"creep"`` -- a slow creep mode in the joint.
    Nylon is viscoelastic: under a held twist its stress relaxes over tens of
    seconds, and coiled nylon actuators creep at a constant load. The joint
    gains a relaxing (Maxwell) arm in parallel with the fibres' springs,
    stiffness a quarter of the pair's passive stiffness, relaxation time 20 s.
    A step of torque then moves the joint at once to 80 % of its final angle
    (the arm stiffens it by 1.25) and creeps to the rest with 20 s x 1.25 = 25 s,
    the order of the trajectory's periods (33 s and 17 s at 0.03 and 0.06 Hz),
    so the creep is neither frozen nor finished within a period. The static
    gain is the calibrated rig's (the arm carries no load at rest).

``"torque"`` -- a gain that grows with temperature in another way.
    Instead of a spring that softens (``k (1 - beta dT)``, the calibrated rig),
    the torque coefficient grows with the rise, ``c (1 + gamma dT)``, and the
    stiffness stays constant: the radial thermal expansion of drawn nylon,
    which drives the untwisting, grows steeply above its glass transition
    (about 50 degC dry). ``gamma = 0.005 1/K`` gives the static gain of the
    calibrated rig's softening (``1/(1 - 0.004 dT)``) to within 2 % up to a
    40 K rise, so the reach is alike; the dynamics differ: the time constant
    ``b / k`` no longer falls as the fibre warms.

``"convection"`` -- another convection law.
    The calibrated rig's mixed convection (natural and forced, Churchill-Chu
    with Churchill-Bernstein) is nearly constant in the rise (106 W/(m^2 K) at
    5 K, 107 at 50 K): its forced part dominates. This variant replaces it by
    the power law of laminar natural convection, ``h = h_ref (dT / 50 K)^(1/4)``
    (``Nu ~ Ra^(1/4)``), with ``h_ref = 106.7 W/(m^2 K)``, the calibrated
    value at 50 K, so the two rigs lose the same heat at a 50 K rise and reach
    similar temperatures; at 5 K this one loses 44 % less, at 100 K 19 % more.
    Cooling is slow near ambient and fast when hot: a heat transfer that eq. (7)
    (linear in the rise) does not have.

:func:`variant_params` gives a variant's :class:`~tpf.params.RigParams`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from ..errors import ParameterError
from ..params import RigParams, RigStructure

__all__ = ["StructureVariant", "STRUCTURE_VARIANTS", "VARIANT_NAMES", "variant_params"]


@dataclass(frozen=True)
class StructureVariant:
    """One rig of another structure: its name, what it models, and the terms switched on.

    Attributes
    ----------
    name
        Short name (a key of :data:`STRUCTURE_VARIANTS`).
    models
        One line: what the variant models (the module docstring has the reasons for the numbers).
    structure
        The :class:`~tpf.params.RigStructure` of its physics.
    softening_per_K
        The fibres' stiffness softening (``FibreParams.shear_modulus_tc_per_K``);
        ``None`` keeps the calibrated value.
    """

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
                                      power_exponent=0.25)),
    )
}
#: Their names, in the order the book shows them.
VARIANT_NAMES: tuple[str, ...] = tuple(STRUCTURE_VARIANTS)


def variant_params(name: str, base: RigParams | None = None) -> RigParams:
    """The :class:`~tpf.params.RigParams` of variant ``name`` (``"ours"``: ``base`` itself)."""
    if name == "ours":
        return base if base is not None else RigParams()
    if name not in STRUCTURE_VARIANTS:
        raise ParameterError(f"unknown rig structure {name!r}: choose 'ours' or one of {', '.join(VARIANT_NAMES)}")
    return STRUCTURE_VARIANTS[name].params(base)

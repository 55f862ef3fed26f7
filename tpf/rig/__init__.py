"""The rig: its interface, the one definition of its physics (:mod:`tpf.rig.physics`), its compiled core and
the virtual rig."""

from . import casadi, faults, physics
from .interface import Reading, Rig, TrueState
from .virtual import VirtualRig

__all__ = ["Reading", "Rig", "TrueState", "VirtualRig", "physics", "faults", "casadi"]

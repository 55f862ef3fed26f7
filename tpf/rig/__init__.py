"""The rig: its interface, the one definition of its physics, and every form of it.

``tpf.rig.physics`` defines the rates and instruments once; ``tpf.rig.core``
compiles them for the single-run rig (Numba), ``tpf.rig.virtual`` wraps that
core behind the :class:`Rig` protocol; ``tpf.rig.structures`` names rigs of
other structures (terms of the same physics, :class:`tpf.params.RigStructure`).
"""

from .interface import Reading, Rig, TrueState
from .virtual import VirtualRig

__all__ = ["Reading", "Rig", "TrueState", "VirtualRig"]

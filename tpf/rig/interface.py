"""The interface between controllers and rigs: what a rig accepts and what it reports.

A controller talks to a rig through :class:`Rig` alone: it sends drive voltages
and gets back :class:`Reading` s, the numbers a real AD board and encoder would
give. The virtual rig (:mod:`tpf.rig.virtual`) implements it from physics; a
driver for real hardware would implement the same two methods.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

from ..params import Bridge

__all__ = ["Reading", "TrueState", "Rig"]


class Reading(NamedTuple):
    """What the rig's instruments report at one sample.

    Attributes
    ----------
    v_out
        Bridge amplifier output of the active fibre, as the AD board read it [V].
    v_out_opposing
        The same for the opposing fibre [V] (0 when its bridge is not driven).
    angle_deg
        Encoder angle of the centre joint [deg], zero at reset.
    camera_C
        Thermographic camera reading of the active fibre [degC]; ``nan`` when
        the rig has no camera. Controllers never use it.
    """

    v_out: float
    v_out_opposing: float
    angle_deg: float
    camera_C: float


class TrueState(NamedTuple):
    """The virtual rig's true state (for evaluation, never for control)."""

    wire_C: float
    fibre_C: float
    wire_opposing_C: float
    fibre_opposing_C: float
    angle_deg: float
    R_ohm: float
    R_opposing_ohm: float
    v_applied_V: float
    v_applied_opposing_V: float
    ambient_C: float


@runtime_checkable
class Rig(Protocol):
    """The interface between controllers and rigs.

    ``reset()`` returns the reading at ``t_0``, with the rig at rest (drive at
    its rest voltage). ``step(v_in, v_in_opposing)`` applies the two drive
    voltages for one sample period and returns the reading at the end of it:
    so the reading at ``t_k`` was taken while the drive chosen at ``t_{k-1}``
    was on, which is what excited the bridge.
    """

    sample_period_s: float
    bridge: Bridge

    def reset(self) -> Reading: ...

    def step(self, v_in: float, v_in_opposing: float = 0.0) -> Reading: ...

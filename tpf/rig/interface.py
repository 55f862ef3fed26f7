"""The interface between controllers and rigs: what a rig accepts and what it reports.

A controller talks to a rig through :class:`Rig` alone: it sends drive voltages
and gets back :class:`Reading` s, the numbers a real AD board and encoder would
give. The virtual rig (:mod:`tpf.rig.virtual`) implements it from physics; a
driver for real hardware would implement the same two methods.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

from ..errors import ParameterError
from ..params import Bridge

__all__ = ["Reading", "TrueState", "Rig", "Protection", "command_error"]


def command_error(source: str, name: str, value: object, sample: int, dt_s: float) -> ParameterError:
    """The one refusal of a drive command that is not a finite number of volts (NaN, infinite, not a number).

    ``source`` says who gave it (``"VirtualRig.step"``, ``"controller 'mine'"``),
    ``name`` which drive (``v_in``, ``v_in_opposing``); ``sample`` is the
    sample the command was for, at ``t = sample * dt_s``.
    """
    text = repr(value)
    text = text if len(text) <= 40 else text[:37] + "..."
    return ParameterError(f"{source}: {name} = {text} for sample {sample} (t = {sample * dt_s:.2f} s) is not a "
                          f"finite number of volts; NaN and infinite commands are refused (the amplifier clips a "
                          f"finite command outside its supply range, and counts it)")


class Reading(NamedTuple):
    """What the rig's instruments report at one sample.

    ``v_out``, ``v_out_opposing``: the bridge amplifiers' outputs as the AD board read them [V] (0 for an
    undriven bridge); ``angle_deg``: the encoder [deg], zero at reset (the paper's controllers never read it:
    it scores a run); ``camera_C``: the thermographic camera [degC], ``nan`` without one (identification only).
    """

    v_out: float
    v_out_opposing: float
    angle_deg: float
    camera_C: float


class Protection(NamedTuple):
    """What a rig's protection saw since its last reset (:attr:`tpf.rig.VirtualRig.protection`).

    ``clipped_samples``: commands the amplifier clipped (outside 0..35 V, 3 A, by more than one DA step);
    ``max_clip_V``: the largest such difference [V]; ``over_ceiling_s``: when a fibre first crossed the safe
    ceiling (``None``: never); ``damaged``: a fibre reached its damage temperature.
    """

    clipped_samples: int
    max_clip_V: float
    over_ceiling_s: float | None
    damaged: bool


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

    ``reset()`` returns the reading at ``t_0`` with the rig at rest; ``step(v_in, v_in_opposing)`` holds the
    two drives [V] for one sample and returns the reading at its end (taken while that drive excited the
    bridge). A controller may use ``sample_period_s`` [s] and ``bridge`` (:class:`tpf.params.Bridge`, eq. 14).
    A NaN or infinite command is refused (:class:`~tpf.errors.ParameterError`); the amplifier clips a finite
    one outside its supply range.
    """

    sample_period_s: float
    bridge: Bridge

    def reset(self) -> Reading: ...

    def step(self, v_in: float, v_in_opposing: float = 0.0) -> Reading: ...

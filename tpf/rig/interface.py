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

    Attributes
    ----------
    v_out
        Bridge amplifier output of the active fibre, as the AD board read it [V].
    v_out_opposing
        The same for the opposing fibre [V] (0 when its bridge is not driven).
    angle_deg
        Encoder angle of the centre joint [deg], zero at reset. The paper's
        controllers never read it (they estimate the temperature from
        ``v_out`` alone); it is there to score a run, and for a controller
        that is meant to use angle feedback.
    camera_C
        Thermographic camera reading of the active fibre [degC]; ``nan`` when
        the rig has no camera. Controllers never use it.
    """

    v_out: float
    v_out_opposing: float
    angle_deg: float
    camera_C: float


class Protection(NamedTuple):
    """What a rig's protection saw since its last reset (:attr:`tpf.rig.VirtualRig.protection`).

    Attributes
    ----------
    clipped_samples
        Commands (of either drive) the amplifier clipped: outside its supply
        range (:class:`tpf.params.Instruments`: 0..35 V, 3 A), so that the
        applied drive differs from the command by more than one DA step.
    max_clip_V
        The largest difference between such a command and the drive applied [V].
    over_ceiling_s
        Time [s] at which a fibre first crossed the safe ceiling, ``None`` if none did.
    damaged
        Whether a fibre reached its damage temperature (the rig then refuses
        to go on until it is reset).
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

    ``reset()`` returns the reading at ``t_0``, with the rig at rest (drive at
    its rest voltage). ``step(v_in, v_in_opposing)`` applies the two drive
    voltages for one sample period and returns the reading at the end of it:
    so the reading at ``t_k`` was taken while the drive chosen at ``t_{k-1}``
    was on, which is what excited the bridge.

    A controller may use two attributes of its rig, as an experimenter knows
    them: ``sample_period_s`` (the sampling period [s]) and ``bridge`` (the
    sensing module's resistors, :class:`tpf.params.Bridge`, for eq. 14).

    Commands are volts: a NaN or infinite one is refused with a
    :class:`~tpf.errors.ParameterError` naming the sample; a finite one
    outside the amplifier's supply range is clipped by it (the virtual rig
    counts those in :attr:`~tpf.rig.VirtualRig.protection`).
    """

    sample_period_s: float
    bridge: Bridge

    def reset(self) -> Reading: ...

    def step(self, v_in: float, v_in_opposing: float = 0.0) -> Reading: ...

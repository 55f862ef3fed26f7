"""The interface between controllers and rigs: what a rig accepts and what it reports."""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

from ..errors import ParameterError
from ..params import Bridge

__all__ = ["Reading", "TrueState", "Rig", "Protection", "command_error"]


def command_error(source: str, name: str, value: object, sample: int, dt_s: float) -> ParameterError:
    """The one refusal of a drive ``name`` from ``source`` that is not a finite number of volts."""
    text = repr(value)
    text = text if len(text) <= 40 else text[:37] + "..."
    return ParameterError(f"{source}: {name} = {text} for sample {sample} (t = {sample * dt_s:.2f} s) is not a "
                          f"finite number of volts; NaN and infinite commands are refused (the amplifier clips a "
                          f"finite command outside its supply range, and counts it)")


class Reading(NamedTuple):
    """What the instruments report: bridges [V] (0 undriven), encoder [deg] (zero at reset), camera [degC] or ``nan``."""

    v_out: float
    v_out_opposing: float
    angle_deg: float
    camera_C: float


class Protection(NamedTuple):
    """What a rig's protection saw since reset: clipped commands, the largest clip [V], when the safe ceiling was first
    crossed [s] (``None``: never), damage."""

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
    """The interface between controllers and rigs: ``reset()`` at rest, ``step(v_in, v_in_opposing)`` for one sample
    [V]; ``sample_period_s``, ``bridge``. NaN or infinite commands raise, finite ones are clipped."""

    sample_period_s: float
    bridge: Bridge

    def reset(self) -> Reading: ...

    def step(self, v_in: float, v_in_opposing: float = 0.0) -> Reading: ...

"""The faulty rig (:class:`FaultyRig`: faults injected around any :class:`~tpf.rig.Rig`) and the hardware
:class:`Interlock`, which keeps the fibre below the safe ceiling even when the drive ignores its command."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import models
from ..errors import ParameterError
from ..params import COPPER_TCR_PER_K, Bridge
from .interface import Reading, Rig
from .physics import copper_resistance

__all__ = ["NOMINAL_HEATER_OHM", "Fault", "ReadingLost", "ReadingStuck", "ReadingSpikes", "ReadingDelayed",
           "HeaterOpen", "HeaterShort", "DASaturated", "CameraLost", "Interlock", "FaultyRig"]

#: The heater's nominal resistance from the paper [ohm].
NOMINAL_HEATER_OHM = 0.8


def _check(obj: Any, finite: tuple[str, ...] = (), positive: tuple[str, ...] = ()) -> None:
    for name in finite + positive:
        value = getattr(obj, name)
        if not math.isfinite(value) or (name in positive and not value > 0):
            raise ParameterError(f"{type(obj).__name__}.{name} must be finite{' and > 0' * (name in positive)}"
                                 f", got {value!r}")


@dataclass(frozen=True)
class Fault:
    """A fault active over ``start_s <= t < end_s`` [s] (``end_s`` may be ``inf``)."""

    start_s: float
    end_s: float
    _positive = ()  # (class attribute) fields that must be finite and > 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.start_s) and 0 <= self.start_s < self.end_s):
            raise ParameterError(f"{type(self).__name__}: need a finite start_s >= 0 and end_s after it, got "
                                 f"start_s={self.start_s!r}, end_s={self.end_s!r}")
        _check(self, positive=self._positive)


@dataclass(frozen=True)
class ReadingLost(Fault):
    """The bridge reading is lost: the AD board returns ``nan``."""


@dataclass(frozen=True)
class ReadingStuck(Fault):
    """The bridge reading freezes at ``value_V`` [V] (``None``: the last reading before the fault)."""

    value_V: float | None = None


@dataclass(frozen=True)
class ReadingSpikes(Fault):
    """Spikes uniform in ``+/- amplitude_V`` [V] on a sample with ``probability`` (own generator, ``seed``)."""

    amplitude_V: float = 5.0
    probability: float = 0.05
    seed: int = 0
    _positive = ("amplitude_V",)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0.0 < self.probability <= 1.0:
            raise ParameterError(f"ReadingSpikes.probability must be in (0, 1], got {self.probability!r}")


@dataclass(frozen=True)
class ReadingDelayed(Fault):
    """Each reading in the window is the one taken ``delay_samples`` earlier (a congested link)."""

    delay_samples: int = 5

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (isinstance(self.delay_samples, int) and self.delay_samples >= 1):
            raise ParameterError(f"ReadingDelayed.delay_samples must be an integer >= 1, got {self.delay_samples!r}")


@dataclass(frozen=True)
class HeaterOpen(Fault):
    """Open heater: no Joule heat, and the bridge reads ``-(R4/R3) V_e / 2`` (eq. 14 gives ``inf``)."""


@dataclass(frozen=True)
class HeaterShort(Fault):
    """Shorted heater: no Joule heat, and the bridge reads ``+(R4/R3) V_e / 2`` (eq. 14 gives 0 ohm)."""


@dataclass(frozen=True)
class DASaturated(Fault):
    """The drive stage rails at ``full_scale_V`` [V] whatever the command: only an :class:`Interlock` helps."""

    full_scale_V: float = 35.0
    _positive = ("full_scale_V",)


@dataclass(frozen=True)
class CameraLost(Fault):
    """The thermographic camera stops reporting (``camera_C`` is ``nan``); no controller uses it."""


@dataclass(frozen=True)
class Interlock:
    """Hardware over-temperature cut-out: a ratiometric comparator on ``V_R2 / V_e = R2 / (R + R2)``. Fires once per
    sample when the winding's resistance exceeds :attr:`trip_ohm` (the copper law at ``trip_C`` [degC], 20 K under the
    ceiling; an open heater trips it) and opens the drive's relay for ``hold_s`` [s]. ``heater_resistance_ohm``,
    ``reference_C``, ``tcr_per_K`` set the threshold."""

    trip_C: float = 130.0
    hold_s: float = 1.0
    heater_resistance_ohm: float = NOMINAL_HEATER_OHM
    reference_C: float = 25.0
    tcr_per_K: float = COPPER_TCR_PER_K

    def __post_init__(self) -> None:
        _check(self, ("trip_C", "reference_C"), ("hold_s", "heater_resistance_ohm", "tcr_per_K"))
        if not self.trip_C > self.reference_C:
            raise ParameterError(f"Interlock.trip_C ({self.trip_C}) must be above reference_C ({self.reference_C})")

    @property
    def trip_ohm(self) -> float:
        """Heater resistance at which the comparator fires [ohm]."""
        return copper_resistance(self.heater_resistance_ohm, self.reference_C, self.trip_C, self.tcr_per_K,
                                 self.reference_C)

    def trips(self, R_ohm: float) -> bool:
        """Whether the comparator fires for a heater resistance ``R_ohm`` (``nan`` and ``inf`` fire)."""
        return not R_ohm <= self.trip_ohm

    def hold_samples(self, dt_s: float) -> int:
        """``hold_s`` in whole samples (at least one)."""
        return max(1, int(round(self.hold_s / dt_s)))


_READING_FAULTS = (ReadingLost, ReadingStuck, ReadingSpikes, ReadingDelayed, CameraLost)
_LOG_KEYS = ("v_out_V", "v_arm_V", "interlock_open", "fault_active")


class FaultyRig:
    """A :class:`~tpf.rig.Rig` with injected :class:`Fault` s and an optional :class:`Interlock` around ``rig``.

    Per :meth:`step`: saturation, the interlock's relay, heater faults (reading rebuilt by eq. 14), then the
    reading faults. The inner ``snapshot()`` is passed on.

    Examples
    --------
    >>> from tpf.rig import VirtualRig
    >>> rig = FaultyRig(VirtualRig(seed=0), [ReadingLost(0.5, 1.0)])
    >>> readings = [rig.reset()] + [rig.step(1.0) for _ in range(100)]
    >>> math.isnan(readings[61].v_out), math.isnan(readings[21].v_out)
    (True, False)
    """

    def __init__(self, rig: Rig, faults: Sequence[Fault] = (), interlock: Interlock | None = None) -> None:
        faults = tuple(faults)
        if bad := [f for f in faults if not isinstance(f, Fault)]:
            raise ParameterError(f"FaultyRig: {bad[0]!r} is not a Fault")
        self.inner, self.faults, self.interlock = rig, faults, interlock
        self.sample_period_s = dt = float(rig.sample_period_s)
        self.bridge: Bridge = rig.bridge
        if getattr(rig, "snapshot", None) is not None:
            self.snapshot = rig.snapshot  # the truth, for evaluation only
        ins = getattr(getattr(rig, "params", None), "instruments", None)  # none known: ideal instruments
        self._adc_range, self._adc_lsb, self._offset_V, self._amp_max_V = (
            (math.inf, 0.0, 0.0, math.inf) if ins is None
            else (ins.adc_range_V, ins.adc_lsb_V, ins.bridge_offset_V, ins.amplifier_max_V))
        self._windows = [(f, int(round(f.start_s / dt)), int(round(f.end_s / dt)) if math.isfinite(f.end_s)
                          else 2**62) for f in faults]
        self._hold = interlock.hold_samples(dt) if interlock is not None else 0
        self._log: dict[str, list] = {k: [] for k in _LOG_KEYS}

    def _active(self, types: tuple[type, ...], k: int) -> list[Fault]:
        return [f for f, k0, k1 in self._windows if k0 <= k < k1 and isinstance(f, types)]

    def _adc(self, v: float) -> float:
        """The AD board: clip to its range, quantise to its counts."""
        lim, lsb = self._adc_range, self._adc_lsb
        if math.isfinite(lim):
            v = min(max(v, -lim), lim - lsb)
        return ((v / lsb + 0.5) // 1.0) * lsb if lsb > 0 else v

    def _analog_resistance(self, reading: Reading, v_e: float) -> float:
        R = getattr(getattr(self.inner, "state", None), "R_ohm", None)
        if R is not None:
            return float(R)
        if not reading.v_out > models.bridge_output(math.inf, v_e, self.bridge):  # at or past an open heater
            return math.inf
        return float(models.bridge_resistance(reading.v_out, v_e, self.bridge))

    def log(self) -> dict[str, np.ndarray]:
        """Per reading since reset: ``v_out_V``, ``v_arm_V`` (drive before it), ``interlock_open``, ``fault_active``."""
        return {k: np.asarray(v, dtype=float if k.startswith("v_") else bool) for k, v in self._log.items()}

    @property
    def interlock_trips(self) -> int:
        """Number of times the interlock has fired since the last reset."""
        return self._trips

    def reset(self) -> Reading:
        """Reset the inner rig and every fault's state; return the first reading (faults applied)."""
        self._k = self._open_until = self._trips = 0
        self._last_clean = None
        delays = [f.delay_samples for f in self.faults if isinstance(f, ReadingDelayed)]
        self._history: deque = deque(maxlen=1 + max(delays, default=0))
        self._stuck: dict[int, float] = {}
        self._rngs = {id(f): np.random.default_rng(f.seed) for f in self.faults if isinstance(f, ReadingSpikes)}
        self._log = {k: [] for k in _LOG_KEYS}
        return self._deliver(self.inner.reset(), 0, v_arm=math.nan, relay_open=False, touched=False)

    def step(self, v_in: float, v_in_opposing: float = 0.0) -> Reading:
        """Apply the (possibly faulted) drive for one sample; return the (possibly faulted) reading."""
        k = self._k
        sat = self._active((DASaturated,), k)
        touched, v = bool(sat), max(f.full_scale_V for f in sat) if sat else float(v_in)
        relay_open = self.interlock is not None and k < self._open_until
        v = 0.0 if relay_open else v
        heater = self._active((HeaterOpen, HeaterShort), k)
        v_arm = min(v, self._amp_max_V) if v > 0 else 0.0
        reading = self.inner.step(0.0 if heater else v, v_in_opposing)
        self._k = k = k + 1
        R_fault = None
        if heater:
            touched = True
            R_fault = math.inf if any(isinstance(f, HeaterOpen) for f in heater) else 0.0
            # the inner reading is undriven (noise alone): add eq. (14)'s forward model and the offset
            signal = models.bridge_output(R_fault, v_arm, self.bridge) + (self._offset_V if v_arm > 0 else 0.0)
            reading = reading._replace(v_out=self._adc(reading.v_out + signal))
        if self.interlock is not None and not relay_open and v_arm > 0:
            R = R_fault if R_fault is not None else self._analog_resistance(reading, v_arm)
            if self.interlock.trips(R):
                self._open_until = k + self._hold
                self._trips += 1
        return self._deliver(reading, k, v_arm=v_arm, relay_open=relay_open, touched=touched)

    def _deliver(self, reading: Reading, k: int, v_arm: float, relay_open: bool, touched: bool) -> Reading:
        self._history.append(reading)
        for f in self._active(_READING_FAULTS, k):
            touched = True
            if isinstance(f, ReadingDelayed):
                reading = self._history[max(0, len(self._history) - 1 - f.delay_samples)]
            elif isinstance(f, ReadingLost):
                reading = reading._replace(v_out=math.nan)
            elif isinstance(f, ReadingStuck):
                if id(f) not in self._stuck:
                    prev = self._last_clean if self._last_clean is not None else reading
                    self._stuck[id(f)] = f.value_V if f.value_V is not None else prev.v_out
                reading = reading._replace(v_out=self._stuck[id(f)])
            elif isinstance(f, ReadingSpikes):
                u, s = self._rngs[id(f)].random(2)
                if u < f.probability:
                    reading = reading._replace(v_out=self._adc(reading.v_out + f.amplitude_V * (2.0 * s - 1.0)))
            else:  # CameraLost
                reading = reading._replace(camera_C=math.nan)
        if not touched:
            self._last_clean = reading
        for key, value in zip(self._log, (reading.v_out, v_arm, relay_open, touched)):
            self._log[key].append(value)
        return reading

    @property
    def protection(self):
        """The inner rig's protection record, ``None`` if none."""
        return getattr(self.inner, "protection", None)

    @property
    def time_s(self) -> float:
        """Time of the latest reading [s]."""
        return self._k * self.sample_period_s

    @property
    def state(self):
        """The inner rig's true state (evaluation only), if it has one."""
        return getattr(self.inner, "state", None)


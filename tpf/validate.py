"""Limits on what :mod:`tpf` accepts (requests, file sizes, JSON), checked before any work or allocation. Every refusal
is a :class:`~tpf.errors.TPFError` with a one-line message naming the value (and the file)."""

from __future__ import annotations

import json
import math
import numbers
import os
import re
from typing import Any

from .errors import ParameterError, SchemaError, cut

__all__ = ["MAX_RUN_S", "MAX_PERIODS", "MAX_FREQUENCY_HZ", "MAX_SEED", "MAX_TRIAL_FILE_BYTES", "MAX_RIG_JSON_BYTES",
           "MAX_TRIAL_FILES", "MAX_JSON_DEPTH", "MAX_JSON_INTEGER_DIGITS", "check_number", "check_frequency",
           "check_periods", "check_seed", "check_run_request", "check_int", "check_workers",
           "cpu_count", "MAX_REPEATS", "MAX_TOTAL_TRIAL_BYTES", "strict_json_loads"]

#: Longest tracking run accepted [s]: an hour, 360,000 samples at 100 Hz (Table III's runs last 55 s and 105 s).
MAX_RUN_S = 3600.0
#: Most periods of the trajectory in one run.
MAX_PERIODS = 1000
#: Highest trajectory frequency accepted [Hz]: far above what the fibre (time constant: seconds) follows, 20 samples
#: per period at 10 ms (the Nyquist limit is checked too).
MAX_FREQUENCY_HZ = 5.0
#: Largest noise seed (keeps seeds printable).
MAX_SEED = 2**63 - 1

#: Largest trial CSV read [bytes]: a 70 s record at 100 Hz is about 0.3 MB; 32 MiB holds a two-hour record.
MAX_TRIAL_FILE_BYTES = 32 * 1024 * 1024
#: Largest ``rig.json`` read [bytes].
MAX_RIG_JSON_BYTES = 1024 * 1024
#: Most trial files in one directory (Table I has 15).
MAX_TRIAL_FILES = 200
#: Largest total size of a directory's trial files [bytes], checked before any is read (Table I: about 4.5 MB).
MAX_TOTAL_TRIAL_BYTES = 64 * 1024 * 1024
#: Most repeats of a benchmark (each single repeat is a 100 s run; each batched one 1,000 of them).
MAX_REPEATS = 100
#: Deepest nesting of JSON arrays and objects in ``rig.json``.
MAX_JSON_DEPTH = 32
#: Most digits of a JSON integer (a float holds about 17 significant digits).
MAX_JSON_INTEGER_DIGITS = 30


def check_number(value: Any, name: str) -> float:
    """``value`` as a finite float; refuse strings, booleans, ``None`` and non-finite values."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ParameterError(f"{name} must be a number, got {cut(repr(value))}")
    try:
        out = float(value)
    except (OverflowError, ValueError):
        raise ParameterError(f"{name} must be a finite number, got {cut(value)}") from None
    if not math.isfinite(out):
        raise ParameterError(f"{name} must be finite, got {value!r}")
    return out


def check_frequency(frequency_Hz: Any, dt_s: float = 0.01, name: str = "frequency") -> float:
    """A trajectory frequency: finite, > 0, below the Nyquist limit of ``dt_s`` and :data:`MAX_FREQUENCY_HZ`."""
    f = check_number(frequency_Hz, name)
    if not f > 0:
        raise ParameterError(f"{name} must be > 0 Hz, got {frequency_Hz!r}")
    nyquist = 0.5 / dt_s
    if f >= nyquist:
        raise ParameterError(f"{name} {f:g} Hz is at or above the Nyquist limit {nyquist:g} Hz of the "
                             f"{dt_s:g} s sample")
    if f > MAX_FREQUENCY_HZ:
        raise ParameterError(f"{name} {f:g} Hz is above the upper bound of {MAX_FREQUENCY_HZ:g} Hz "
                             f"(the fibre's thermal time constant is seconds)")
    return f


def check_int(value: Any, name: str, lo: int, hi: int, what: str = "", why: str = "") -> int:
    """``value`` as an int from ``lo`` to ``hi``; refuse booleans and non-integers (``what``: the unit)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ParameterError(f"{name} must be a whole number{what}, got {cut(repr(value))}")
    if not lo <= value <= hi:
        raise ParameterError(f"{name} must be from {lo} to {hi}{why}, got {cut(value)}")
    return int(value)


def check_periods(periods: Any, name: str = "periods") -> int:
    """A number of trajectory periods: an integer from 1 to :data:`MAX_PERIODS`."""
    return check_int(periods, name, 1, MAX_PERIODS, " of periods")


def check_seed(seed: Any, name: str = "seed") -> int | None:
    """A noise seed: ``None`` or an integer from 0 to :data:`MAX_SEED`."""
    if seed is None:
        return None
    return check_int(seed, name, 0, MAX_SEED)


def check_run_request(frequency_Hz: Any, periods: Any, dt_s: float = 0.01, rest_s: float = 5.0) -> float:
    """Check a tracking run's frequency and periods; return its duration ``rest_s + periods / f`` [s], at most
    :data:`MAX_RUN_S`."""
    f = check_frequency(frequency_Hz, dt_s)
    n = check_periods(periods)
    duration = rest_s + n / f
    if not duration <= MAX_RUN_S:
        raise ParameterError(f"a run of {n} period(s) at {f:g} Hz lasts {duration:.4g} s, more than the limit of "
                             f"{MAX_RUN_S:g} s (raise the frequency or lower the periods)")
    return duration


def cpu_count() -> int:
    """The CPUs this process may run on (its affinity, where the platform tells it), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def check_workers(workers: Any, name: str = "workers") -> int:
    """A number of worker processes from 1 to :func:`cpu_count` (``None``: two, or one on a single CPU)."""
    if workers is None:
        return min(2, cpu_count())
    return check_int(workers, name, 1, cpu_count(), " of processes", " (the CPUs available here)")


_STRING = re.compile(r'"(?:[^"\\]|\\.)*"', re.DOTALL)
_BRACKET = re.compile(r"[\[\]{}]")


def _json_depth(text: str) -> int:
    depth = best = 0
    for m in _BRACKET.finditer(_STRING.sub('""', text)):
        depth += 1 if m.group() in "[{" else -1
        best = max(best, depth)
    return best


def strict_json_loads(text: str, where: str) -> Any:
    """Parse JSON with bounded nesting and integers and no ``NaN``/``Infinity``; raise
    :class:`~tpf.errors.SchemaError` starting with ``where`` (the file)."""
    depth = _json_depth(text)
    if depth > MAX_JSON_DEPTH:
        raise SchemaError(f"{where}: JSON nested {depth} levels deep, more than the limit of {MAX_JSON_DEPTH}")

    def parse_int(digits: str) -> int:
        if len(digits.lstrip("-")) > MAX_JSON_INTEGER_DIGITS:
            raise SchemaError(f"{where}: an integer of {len(digits.lstrip('-')):,} digits, more than the limit "
                              f"of {MAX_JSON_INTEGER_DIGITS}")
        return int(digits)

    def parse_constant(name: str) -> float:
        raise SchemaError(f"{where}: {name} is not a finite number (JSON has no {name})")

    try:
        return json.loads(text, parse_int=parse_int, parse_constant=parse_constant)
    except json.JSONDecodeError as exc:
        raise SchemaError(f"{where}: not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})") from None
    except RecursionError:  # pragma: no cover - the depth check comes first
        raise SchemaError(f"{where}: JSON nested too deeply") from None

"""The recorded-data schema: reading, validating and writing it.

A directory of identification data holds

* one CSV per trial, named ``step_{V:.1f}V_trial{n}.csv``, with the columns
  ``time_s, v_in_V, v_out_V, temperature_C, angle_deg``;
* ``rig.json`` with ``R1_ohm``..``R4_ohm``, ``ambient_C``, ``v_min_V`` and
  ``sample_period_s`` (other keys are kept as metadata).

Row ``k`` is the sample at ``t_k``: ``v_out_V`` (bridge amplifier output),
``temperature_C`` (camera) and ``angle_deg`` (encoder) were read at ``t_k``;
``v_in_V`` is the drive commanded at ``t_k`` and held until ``t_{k+1}``. So the
bridge reading of row ``k`` was excited by ``v_in_V`` of row ``k-1`` (and the
first row by ``v_min_V``, the rest drive). Any rig, real or virtual, that
writes this schema can be identified by :mod:`tpf.identify`.

Every problem found raises a :class:`~tpf.errors.TPFError` subclass whose
message names the file and the problem.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataError, MissingFileError, OverwriteError, SchemaError
from ..params import Bridge

__all__ = [
    "COLUMNS",
    "RIG_KEYS",
    "TRIAL_PATTERN",
    "RigInfo",
    "Trial",
    "IdentificationData",
    "trial_filename",
    "read_rig_json",
    "read_trial",
    "read_directory",
    "write_trial",
    "write_rig_json",
    "atomic_write_text",
    "AMBIENT_TOLERANCE_K",
]

COLUMNS = ("time_s", "v_in_V", "v_out_V", "temperature_C", "angle_deg")
RIG_KEYS = ("R1_ohm", "R2_ohm", "R3_ohm", "R4_ohm", "ambient_C", "v_min_V", "sample_period_s")
TRIAL_PATTERN = re.compile(r"^step_(\d+\.\d)V_trial(\d+)\.csv$")

# Plausible ranges, to catch wrong units (a column in mV, kelvin instead of degC).
_RANGES = {
    "v_in_V": (-0.5, 40.0, "a drive voltage in volts (0..35 V); was it written in mV?"),
    "v_out_V": (-12.0, 12.0, "the AD board's +/-10 V range; was it written in mV?"),
    "temperature_C": (-40.0, 300.0, "degrees Celsius; was it written in kelvin or degF?"),
    "angle_deg": (-720.0, 720.0, "degrees; was it written in another unit?"),
}


def trial_filename(v_ref: float, trial: int) -> str:
    """File name of one trial: ``step_{V:.1f}V_trial{n}.csv``."""
    return f"step_{v_ref:.1f}V_trial{trial}.csv"


@dataclass(frozen=True)
class RigInfo:
    """The contents of ``rig.json``: what an experimenter knows about the rig."""

    R1_ohm: float
    R2_ohm: float
    R3_ohm: float
    R4_ohm: float
    ambient_C: float
    v_min_V: float
    sample_period_s: float
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def bridge(self) -> Bridge:
        return Bridge(R1_ohm=self.R1_ohm, R2_ohm=self.R2_ohm, R3_ohm=self.R3_ohm, R4_ohm=self.R4_ohm)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {k: getattr(self, k) for k in RIG_KEYS}
        out.update(self.extra)
        return out


@dataclass(frozen=True)
class Trial:
    """One step-response record (one CSV file)."""

    name: str
    v_ref: float
    trial: int
    time_s: np.ndarray
    v_in_V: np.ndarray
    v_out_V: np.ndarray
    temperature_C: np.ndarray
    angle_deg: np.ndarray

    def __len__(self) -> int:
        return len(self.time_s)

    def excitation(self, v_rest: float) -> np.ndarray:
        """Drive that excited the bridge at each row: ``v_in`` of the row before."""
        return np.concatenate(([v_rest], self.v_in_V[:-1]))


@dataclass(frozen=True)
class IdentificationData:
    """A directory's trials and its ``rig.json``."""

    directory: Path
    rig: RigInfo
    trials: tuple[Trial, ...]

    def voltages(self) -> list[float]:
        return sorted({t.v_ref for t in self.trials}, reverse=True)

    def select(self, trial_numbers) -> "IdentificationData":
        """The subset with the given trial numbers (for hold-out validation)."""
        keep = tuple(t for t in self.trials if t.trial in set(trial_numbers))
        if not keep:
            raise DataError(f"{self.directory}: no trials numbered {sorted(set(trial_numbers))}")
        return IdentificationData(self.directory, self.rig, keep)


# --------------------------------------------------------------------------- reading
def read_rig_json(path: str | os.PathLike) -> RigInfo:
    """Read and validate ``rig.json``."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(f"{path}: rig.json is missing (it must hold {', '.join(RIG_KEYS)})")
    try:
        raw = json.loads(path.read_text(encoding="utf-8-sig"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise SchemaError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(raw, dict):
        raise SchemaError(f"{path}: must hold a JSON object with keys {', '.join(RIG_KEYS)}")
    missing = [k for k in RIG_KEYS if k not in raw]
    if missing:
        raise SchemaError(f"{path}: missing key(s) {', '.join(missing)}")
    values: dict[str, float] = {}
    for key in RIG_KEYS:
        v = raw[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise SchemaError(f"{path}: {key} must be a finite number, got {v!r}")
        values[key] = float(v)
    for key in ("R1_ohm", "R2_ohm", "R3_ohm", "R4_ohm", "sample_period_s"):
        if values[key] <= 0:
            raise SchemaError(f"{path}: {key} must be > 0, got {values[key]}")
    if values["v_min_V"] < 0:
        raise SchemaError(f"{path}: v_min_V must be >= 0, got {values['v_min_V']}")
    extra = {k: v for k, v in raw.items() if k not in RIG_KEYS}
    return RigInfo(**values, extra=extra)


def read_trial(path: str | os.PathLike, sample_period_s: float | None = None) -> Trial:
    """Read and validate one trial CSV.

    Parameters
    ----------
    path
        A file named ``step_{V:.1f}V_trial{n}.csv``.
    sample_period_s
        If given, the time column must advance by this step (to 1 %).
    """
    path = Path(path)
    m = TRIAL_PATTERN.match(path.name)
    if not m:
        raise SchemaError(f"{path}: name does not match step_{{V:.1f}}V_trial{{n}}.csv")
    if not path.is_file():
        raise MissingFileError(f"{path}: file not found")
    text = _read_text(path)
    if not text.strip():
        raise DataError(f"{path}: file is empty")
    if "\x00" in text:
        raise DataError(f"{path}: contains NUL bytes: not a CSV text file")
    try:
        return _parse_trial(path, m, text, sample_period_s)
    except csv.Error as exc:
        raise DataError(f"{path}: not a readable CSV file ({exc})") from None


def _read_text(path: Path) -> str:
    """The file's text (UTF-8; a byte-order mark, as spreadsheet programs write, is dropped)."""
    try:
        return path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DataError(f"{path}: not a UTF-8 text file (byte {exc.start}: {exc.reason})") from None


def _parse_trial(path: Path, m: re.Match, text: str, sample_period_s: float | None) -> Trial:
    reader = csv.reader(io.StringIO(text))
    header = [h.strip() for h in next(reader)]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        hint = ""
        if len(header) == 1 and any(sep in header[0] for sep in ";\t|"):
            hint = "; the header is one field: columns must be separated by commas"
        raise SchemaError(f"{path}: missing column(s) {', '.join(missing)} (found {', '.join(header)}){hint}")
    idx = [header.index(c) for c in COLUMNS]
    rows = []
    for lineno, row in enumerate(reader, start=2):
        if not row or all(not cell.strip() for cell in row):
            continue
        if len(row) < len(header):
            raise DataError(f"{path}: line {lineno} has {len(row)} values, expected {len(header)}")
        try:
            vals = [float(row[i]) for i in idx]
        except ValueError:
            bad = next(COLUMNS[j] for j, i in enumerate(idx) if not _is_float(row[i]))
            cell = row[idx[COLUMNS.index(bad)]]
            what = "is empty" if not cell.strip() else f"is not a number ({cell!r})"
            raise DataError(f"{path}: line {lineno}: {bad} {what}") from None
        rows.append(vals)
    if len(rows) < 2:
        raise DataError(f"{path}: needs at least two data rows, found {len(rows)}")
    arr = np.array(rows, dtype=float)
    for j, col in enumerate(COLUMNS):
        bad = ~np.isfinite(arr[:, j])
        if bad.any():
            line = int(np.argmax(bad)) + 2
            raise DataError(f"{path}: {col} has {int(bad.sum())} NaN or infinite value(s), first at line {line}")
    t = arr[:, 0]
    d = np.diff(t)
    if (d <= 0).any():
        line = int(np.argmax(d <= 0)) + 3
        raise DataError(f"{path}: time_s does not increase at line {line}")
    step = sample_period_s if sample_period_s is not None else float(np.median(d))
    own = float(np.median(d))
    if np.max(np.abs(d - own)) <= 0.01 * own < abs(own - step):
        raise DataError(f"{path}: sampled every {own:.6g} s, but rig.json gives sample_period_s = {step:.6g} s")
    if np.max(np.abs(d - step)) > 0.01 * step:
        line = int(np.argmax(np.abs(d - step))) + 3
        raise DataError(f"{path}: uneven sampling: time step {d[line - 3]:.6g} s at line {line}, expected {step:.6g} s")
    for j, col in enumerate(COLUMNS[1:], start=1):
        lo, hi, hint = _RANGES[col]
        if arr[:, j].min() < lo or arr[:, j].max() > hi:
            raise DataError(f"{path}: {col} spans {arr[:, j].min():.4g}..{arr[:, j].max():.4g}, outside {lo}..{hi}: expected {hint}")
    return Trial(name=path.name, v_ref=float(m.group(1)), trial=int(m.group(2)),
                 time_s=t, v_in_V=arr[:, 1], v_out_V=arr[:, 2], temperature_C=arr[:, 3], angle_deg=arr[:, 4])


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def read_directory(directory: str | os.PathLike) -> IdentificationData:
    """Read every trial of a directory and its ``rig.json``, validating all of it."""
    directory = Path(directory)
    if not directory.is_dir():
        raise MissingFileError(f"{directory}: not a directory")
    rig = read_rig_json(directory / "rig.json")
    files = sorted(p for p in directory.iterdir() if TRIAL_PATTERN.match(p.name))
    if not files:
        raise MissingFileError(f"{directory}: no trial files named step_{{V:.1f}}V_trial{{n}}.csv")
    trials = tuple(read_trial(p, rig.sample_period_s) for p in files)
    for tr in trials:
        _check_ambient(directory / tr.name, tr, rig)
    return IdentificationData(directory=directory, rig=rig, trials=trials)


#: A record starts at rest: its first camera readings must lie within this
#: many kelvin of ``rig.json``'s ambient (catches kelvin or degF columns).
AMBIENT_TOLERANCE_K = 15.0


def _check_ambient(path: Path, trial: Trial, rig: RigInfo) -> None:
    start = float(np.median(trial.temperature_C[: max(1, min(len(trial), 50))]))
    if abs(start - rig.ambient_C) > AMBIENT_TOLERANCE_K:
        hint = ""
        if abs(start - 273.15 - rig.ambient_C) <= AMBIENT_TOLERANCE_K:
            hint = ": was it written in kelvin?"
        elif abs((start - 32.0) / 1.8 - rig.ambient_C) <= AMBIENT_TOLERANCE_K:
            hint = ": was it written in degF?"
        raise DataError(f"{path}: temperature_C starts at {start:.4g}, more than {AMBIENT_TOLERANCE_K:g} K from "
                        f"the ambient_C of {rig.ambient_C:g} degC in rig.json (a record starts at rest){hint}")


# --------------------------------------------------------------------------- writing
def atomic_write_text(path: str | os.PathLike, text: str, force: bool = False) -> Path:
    """Write ``text`` to ``path`` atomically; refuse to replace a file unless ``force``.

    The text goes to a temporary file in the same directory, which is then
    renamed over the target, so an interrupted write leaves no half-written
    file behind.
    """
    path = Path(path)
    if path.exists() and not force:
        raise OverwriteError(f"{path}: already exists (use --force / force=True to overwrite)")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", newline="") as fh:
            fh.write(text)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual mode
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_trial(path: str | os.PathLike, time_s, v_in_V, v_out_V, temperature_C, angle_deg,
                force: bool = False) -> Path:
    """Write one trial CSV in the schema (fixed decimals, so files are reproducible)."""
    buf = io.StringIO()
    buf.write(",".join(COLUMNS) + "\n")
    for row in zip(time_s, v_in_V, v_out_V, temperature_C, angle_deg):
        t, vi, vo, tc, ang = row
        buf.write(f"{t:.2f},{vi:.6f},{vo:.6f},{tc:.2f},{ang:.4f}\n")
    return atomic_write_text(path, buf.getvalue(), force=force)


def write_rig_json(path: str | os.PathLike, info: RigInfo, force: bool = False) -> Path:
    """Write ``rig.json``."""
    return atomic_write_text(path, json.dumps(info.to_dict(), indent=2) + "\n", force=force)

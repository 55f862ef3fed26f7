"""The recorded-data schema: one CSV per trial, ``step_{V:.1f}V_trial{n}.csv``, with :data:`COLUMNS`, and ``rig.json``
with :data:`RIG_KEYS`. Row ``k``'s bridge reading was excited by row ``k-1``'s drive (the first by ``v_min_V``). A
record follows eq. (15), each phase at least :data:`MIN_PHASE_S`; every problem is a TPFError naming the file."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataError, FileAccessError, MissingFileError, ParameterError, SchemaError, TPFError, cut, quoted
from ..params import Bridge
from ..safeio import atomic_write_bytes, describe_os_error, read_regular_file
from ..validate import (MAX_RIG_JSON_BYTES, MAX_TOTAL_TRIAL_BYTES, MAX_TRIAL_FILE_BYTES, MAX_TRIAL_FILES,
                        strict_json_loads)

__all__ = ["COLUMNS", "RIG_KEYS", "TRIAL_PATTERN", "RigInfo", "Trial", "IdentificationData", "trial_filename",
           "read_rig_json", "read_trial", "read_directory", "write_trial", "write_rig_json", "trial_csv_text",
           "rig_json_text", "atomic_write_text", "AMBIENT_TOLERANCE_K", "MIN_PHASE_S"]

COLUMNS = ("time_s", "v_in_V", "v_out_V", "temperature_C", "angle_deg")
RIG_KEYS = ("R1_ohm", "R2_ohm", "R3_ohm", "R4_ohm", "ambient_C", "v_min_V", "sample_period_s")
TRIAL_PATTERN = re.compile(r"^step_(0|[1-9][0-9]*)\.([0-9])V_trial([1-9][0-9]*)\.csv$", re.ASCII)
#: Any name that claims to be a trial file; it must then be the canonical one.
_TRIAL_LIKE = re.compile(r"^step_(.+)V_trial(.+)\.csv$", re.IGNORECASE | re.DOTALL)

# What rig.json may hold (resistors: those of Bridge; the rest catches wrong units and absurd values).
_RIG_RANGES = {"ambient_C": (-40.0, 100.0, "degC"), "v_min_V": (0.0, 35.0, "V (the amplifier gives 0..35 V)"),
               "sample_period_s": (1e-4, 10.0, "s")}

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


def read_rig_json(path: str | os.PathLike) -> RigInfo:
    """Read and validate ``rig.json``."""
    path = Path(path)
    try:
        text = read_regular_file(path, MAX_RIG_JSON_BYTES, "rig.json file").decode("utf-8-sig")
    except MissingFileError:
        raise MissingFileError(f"{path}: rig.json is missing (it must hold {', '.join(RIG_KEYS)})") from None
    except UnicodeDecodeError as exc:
        raise SchemaError(f"{path}: not valid JSON (not UTF-8 text at byte {exc.start})") from None
    raw = strict_json_loads(text, str(path))
    if not isinstance(raw, dict):
        raise SchemaError(f"{path}: must hold a JSON object with keys {', '.join(RIG_KEYS)}")
    missing = [k for k in RIG_KEYS if k not in raw]
    if missing:
        raise SchemaError(f"{path}: missing key(s) {', '.join(missing)}")
    values: dict[str, float] = {}
    for key in RIG_KEYS:
        v = raw[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise SchemaError(f"{path}: {key} must be a finite number, got {cut(repr(v))}")
        values[key] = float(v)
    for key in ("R1_ohm", "R2_ohm", "R3_ohm", "R4_ohm", "sample_period_s", "v_min_V"):
        sign = ">=" if key == "v_min_V" else ">"
        if not (values[key] >= 0 if sign == ">=" else values[key] > 0):
            raise SchemaError(f"{path}: {key} must be {sign} 0, got {values[key]}")
    for key, (lo, hi, unit) in _RIG_RANGES.items():
        if not lo <= values[key] <= hi:
            raise SchemaError(f"{path}: {key} = {values[key]:g} is outside {lo:g}..{hi:g} {unit}")
    try:
        Bridge(**{k: values[k] for k in ("R1_ohm", "R2_ohm", "R3_ohm", "R4_ohm")})
    except ParameterError as exc:
        raise SchemaError(f"{path}: {exc}") from None
    extra = {k: v for k, v in raw.items() if k not in RIG_KEYS}
    return RigInfo(**values, extra=extra)


def read_trial(path: str | os.PathLike, sample_period_s: float | None = None) -> Trial:
    """Read and validate one trial CSV; with ``sample_period_s`` its time must advance by that step (to 1 %)."""
    path = Path(path)
    m = TRIAL_PATTERN.match(path.name)
    if not m:
        raise SchemaError(f"{path}: name does not match step_{{V:.1f}}V_trial{{n}}.csv")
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
        return read_regular_file(path, MAX_TRIAL_FILE_BYTES, "trial file").decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DataError(f"{path}: not a UTF-8 text file (byte {exc.start}: {exc.reason})") from None


def _parse_trial(path: Path, m: re.Match, text: str, sample_period_s: float | None) -> Trial:
    reader = csv.reader(io.StringIO(text))
    header = [h.strip() for h in next(reader)]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        one = len(header) == 1 and any(sep in header[0] for sep in ";\t|")
        hint = "; the header is one field: columns must be separated by commas" if one else ""
        raise SchemaError(f"{path}: missing column(s) {', '.join(missing)} (found {quoted(', '.join(header))}){hint}")
    idx = [header.index(c) for c in COLUMNS]
    rows = []
    for lineno, row in enumerate(reader, start=2):
        if not row or all(not cell.strip() for cell in row):
            continue
        if len(row) != len(header):
            hint = "; a decimal comma (12,345) splits a value in two: use a point" if len(row) > len(header) else ""
            raise DataError(f"{path}: line {lineno} has {len(row)} values, expected {len(header)} (one per "
                            f"column of the header){hint}")
        try:
            cells = [row[i] for i in idx]
            vals = [float(c) for c in cells]
            joined = "".join(cells)
            if "_" in joined or not joined.isascii():  # float() also reads "1_0" as 10 and non-ASCII digits
                bad = next(c for c in cells if "_" in c or not c.isascii())
                raise DataError(f"{path}: line {lineno}: {COLUMNS[cells.index(bad)]} is not a plain decimal "
                                f"number ({quoted(bad)})")
        except ValueError as exc:
            if isinstance(exc, DataError):
                raise
            bad = next(COLUMNS[j] for j, i in enumerate(idx) if not _is_float(row[i]))
            cell = row[idx[COLUMNS.index(bad)]]
            what = "is empty" if not cell.strip() else f"is not a number ({quoted(cell)})"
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
        (lo, hi, hint), a, b = _RANGES[col], arr[:, j].min(), arr[:, j].max()
        if a < lo or b > hi:
            raise DataError(f"{path}: {col} spans {a:.4g}..{b:.4g}, outside {lo}..{hi}: expected {hint}")
    return Trial(name=path.name, v_ref=float(f"{m.group(1)}.{m.group(2)}"), trial=int(m.group(3)),
                 time_s=t, v_in_V=arr[:, 1], v_out_V=arr[:, 2], temperature_C=arr[:, 3], angle_deg=arr[:, 4])


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def read_directory(directory: str | os.PathLike) -> IdentificationData:
    """Read and validate every trial of a directory and its ``rig.json`` (every failure a TPFError naming the path)."""
    directory = Path(directory)
    try:
        return _read_directory(directory)
    except OSError as exc:
        if isinstance(exc, TPFError):
            raise
        where = exc.filename if exc.filename is not None else directory
        if isinstance(exc, FileNotFoundError):
            raise MissingFileError(f"{where}: vanished while it was read: {describe_os_error(exc)}") from None
        raise FileAccessError(f"{where}: cannot read: {describe_os_error(exc)}") from None


def _read_directory(directory: Path) -> IdentificationData:
    try:
        st = os.stat(directory)
    except (FileNotFoundError, NotADirectoryError):
        raise MissingFileError(f"{directory}: not a directory") from None
    if not stat.S_ISDIR(st.st_mode):
        raise MissingFileError(f"{directory}: not a directory")
    rig = read_rig_json(directory / "rig.json")
    files = _trial_files(directory)
    if not files:
        raise MissingFileError(f"{directory}: no trial files named step_{{V:.1f}}V_trial{{n}}.csv")
    total = sum(os.stat(p).st_size for p in files)   # bound the whole read before any file is parsed
    if total > MAX_TOTAL_TRIAL_BYTES:
        raise DataError(f"{directory}: its {len(files)} trial files hold {total:,} bytes together, more than the "
                        f"limit of {MAX_TOTAL_TRIAL_BYTES:,} bytes (the Table I set holds about 4.5 MB)")
    trials = tuple(read_trial(p, rig.sample_period_s) for p in files)
    for tr in trials:
        _check_ambient(directory / tr.name, tr, rig)
        _check_protocol(directory / tr.name, tr, rig)
    return IdentificationData(directory=directory, rig=rig, trials=trials)


def _trial_files(directory: Path) -> list[Path]:
    """The directory's trial files, sorted; refuses non-canonical names, two files for one trial, too many."""
    claims: dict[tuple[str, str], list[Path]] = {}
    for p in sorted(directory.iterdir()):
        like = _TRIAL_LIKE.match(p.name)
        if like:
            v_text, n_text = like.groups()
            key = (v_text, n_text)
            if re.fullmatch(r"[0-9]+(\.[0-9]+)?", v_text, re.ASCII) and re.fullmatch(r"[0-9]+", n_text, re.ASCII):
                key = (f"{float(v_text):.1f}", str(int(n_text)))
            claims.setdefault(key, []).append(p)
    if len(claims) > MAX_TRIAL_FILES:
        raise DataError(f"{directory}: {len(claims)} trial files, more than the limit of {MAX_TRIAL_FILES} "
                        "(Table I has 15)")
    files = []
    for (v_text, n_text), paths in claims.items():
        if len(paths) > 1:
            raise SchemaError(f"{paths[0]}: claims the same trial as {', '.join(q.name for q in paths[1:])} "
                              f"(trial {n_text} at {v_text} V); keep one of them")
        p = paths[0]
        if not TRIAL_PATTERN.match(p.name):
            canonical = f"step_{v_text}V_trial{n_text}.csv"
            hint = f": the canonical name is {canonical}" if TRIAL_PATTERN.match(canonical) else ""
            raise SchemaError(f"{p}: not a canonical trial file name step_{{V:.1f}}V_trial{{n}}.csv "
                              f"(ASCII digits, one decimal, no leading zeros){hint}")
        files.append(p)
    return sorted(files)


#: Each phase of the step protocol (rest, heating, cooling) must last at least this long [s].
MIN_PHASE_S = 1.0


def _check_protocol(path: Path, trial: Trial, rig: RigInfo) -> None:
    """The record follows eq. (15): rest at ``v_min_V``, a step to the voltage of its name, cooling at ``v_min_V``."""
    v, dt = trial.v_in_V, rig.sample_period_s
    need = max(2, int(math.ceil(MIN_PHASE_S / dt - 1e-9)))
    tol = 0.05  # the name holds one decimal
    heating = v > rig.v_min_V + tol
    if not heating.any():
        raise DataError(f"{path}: v_in_V never rises above v_min_V = {rig.v_min_V:g} V: no heating step "
                        f"(a record needs rest, heating and cooling, eq. 15; it has {len(trial)} rows)")
    first, last = int(np.argmax(heating)), len(v) - 1 - int(np.argmax(heating[::-1]))
    if first < need:
        raise DataError(f"{path}: only {first * dt:.4g} s of rest before the step, at least {MIN_PHASE_S:g} s needed")
    if last - first + 1 < need:
        raise DataError(f"{path}: heating lasts only {(last - first + 1) * dt:.4g} s, at least {MIN_PHASE_S:g} s "
                        "needed")
    cooling = len(v) - 1 - last
    if cooling < need:
        raise DataError(f"{path}: the record ends at {trial.time_s[-1]:.4g} s with {cooling * dt:.4g} s of "
                        f"cooling, at least {MIN_PHASE_S:g} s needed: is it truncated? (eq. 15: rest, heating, "
                        "cooling)")
    v_step = float(np.median(v[first:last + 1]))
    if abs(v_step - trial.v_ref) > tol:
        raise DataError(f"{path}: the file name says {trial.v_ref:.1f} V, but v_in_V steps to {v_step:.4g} V")
    if np.ptp(trial.v_out_V) == 0.0:
        raise DataError(f"{path}: v_out_V is constant at {trial.v_out_V[0]:g} V: the bridge signal is missing")


#: A record starts at rest: its first camera readings lie within this many kelvin of the ambient [K].
AMBIENT_TOLERANCE_K = 15.0


def _check_ambient(path: Path, trial: Trial, rig: RigInfo) -> None:
    start = float(np.median(trial.temperature_C[: max(1, min(len(trial), 50))]))
    if abs(start - rig.ambient_C) > AMBIENT_TOLERANCE_K:
        hint = (": was it written in kelvin?" if abs(start - 273.15 - rig.ambient_C) <= AMBIENT_TOLERANCE_K
                else ": was it written in degF?" if abs((start - 32.0) / 1.8 - rig.ambient_C) <= AMBIENT_TOLERANCE_K
                else "")
        raise DataError(f"{path}: temperature_C starts at {start:.4g}, more than {AMBIENT_TOLERANCE_K:g} K from "
                        f"the ambient_C of {rig.ambient_C:g} degC in rig.json (a record starts at rest){hint}")


def atomic_write_text(path: str | os.PathLike, text: str, force: bool = False) -> Path:
    """Write ``text`` to ``path`` atomically (:func:`tpf.safeio.atomic_write_bytes`, parents created)."""
    return atomic_write_bytes(path, text.encode("utf-8"), force=force, make_parents=True)


def write_trial(path: str | os.PathLike, time_s, v_in_V, v_out_V, temperature_C, angle_deg,
                force: bool = False) -> Path:
    """Write one trial CSV in the schema (fixed decimals, so files are reproducible)."""
    return atomic_write_text(path, trial_csv_text(time_s, v_in_V, v_out_V, temperature_C, angle_deg), force=force)


def trial_csv_text(time_s, v_in_V, v_out_V, temperature_C, angle_deg) -> str:
    """The text of one trial CSV (what :func:`write_trial` writes)."""
    return ",".join(COLUMNS) + "\n" + "".join(f"{t:.2f},{vi:.6f},{vo:.6f},{tc:.2f},{ang:.4f}\n" for t, vi, vo, tc, ang
                                             in zip(time_s, v_in_V, v_out_V, temperature_C, angle_deg))


def write_rig_json(path: str | os.PathLike, info: RigInfo, force: bool = False) -> Path:
    """Write ``rig.json``."""
    return atomic_write_text(path, rig_json_text(info), force=force)


def rig_json_text(info: RigInfo) -> str:
    """The text of ``rig.json`` (what :func:`write_rig_json` writes)."""
    return json.dumps(info.to_dict(), indent=2) + "\n"

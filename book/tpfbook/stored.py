"""Stored results of the book's long studies: what a chapter loads instead of recomputing it.

A study that takes longer than a chapter should (a minute or more) is computed once by
``python -m tpfbook stored NAME --force`` and written to ``book/data/stored/NAME.json``, with the
inputs it was computed from (the identified models, the rig's parameters, the seeds). A chapter
loads it with :func:`load`, which refuses a file made from other inputs and names the command
that remakes it; the tests recompute a part of every stored study and compare
(``tests/test_stored*.py``). :mod:`tpfbook.recompute` lists the stored studies by name.

The file format is JSON. Frozen dataclasses, NumPy arrays and tuples are written with a type tag
(:func:`encode`) and read back only as one of the types the caller allows (:func:`decode`), so a
stored file can never name code to run.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from tpf import IdentificationResult
from tpf.data import atomic_write_text
from tpf.errors import DataError, MissingFileError

from ._paths import book_data_path

__all__ = ["STORED_DIR", "StaleResultError", "stored_path", "command_for", "encode", "decode",
           "identification_inputs", "save", "load", "stored_inputs"]

#: Where the stored studies live: ``book/data/stored``.
STORED_DIR = book_data_path("stored")
#: Relative tolerance when a loader compares the inputs it is given with the stored ones: identified
#: coefficients round differently across machines (NumPy's SIMD kernels) by far less than this.
INPUT_RTOL = 1e-6


class StaleResultError(DataError):
    """A stored result was computed from other inputs than the ones a chapter gives."""


def stored_path(name: str) -> Path:
    """``book/data/stored/NAME.json``."""
    return STORED_DIR / f"{name}.json"


def command_for(name: str) -> str:
    """The command that remakes stored study ``name``."""
    return f"python -m tpfbook stored {name} --force"


# --------------------------------------------------------------------------- the codec
def encode(obj: Any) -> Any:
    """``obj`` as JSON values: dataclasses, arrays and tuples tagged, the rest as they are."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        fields = {f.name: encode(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.init}
        return {"__dataclass__": type(obj).__qualname__, "fields": fields}
    if isinstance(obj, np.ndarray):
        return {"__array__": obj.tolist(), "dtype": obj.dtype.str}
    if isinstance(obj, tuple):
        return {"__tuple__": [encode(v) for v in obj]}
    if isinstance(obj, list):
        return [encode(v) for v in obj]
    if isinstance(obj, Mapping):
        if not all(isinstance(k, str) for k in obj):
            raise TypeError(f"stored mappings need string keys, got {list(obj)[:3]!r}")
        return {k: encode(v) for k, v in obj.items()}
    if isinstance(obj, np.generic):
        return obj.item()
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    raise TypeError(f"cannot store a {type(obj).__name__}")


def decode(raw: Any, types: Iterable[type] = ()) -> Any:
    """The inverse of :func:`encode`; a tagged dataclass must be one of ``types`` (DataError if not)."""
    allowed = {t.__qualname__: t for t in types}
    return _decode(raw, allowed)


def _decode(raw: Any, allowed: dict[str, type]) -> Any:
    if isinstance(raw, list):
        return [_decode(v, allowed) for v in raw]
    if not isinstance(raw, dict):
        return raw
    if "__dataclass__" in raw:
        cls = allowed.get(raw["__dataclass__"])
        if cls is None:
            raise DataError(f"stored result holds a {raw['__dataclass__']!r}, which this loader does not read")
        return cls(**{k: _decode(v, allowed) for k, v in raw["fields"].items()})
    if "__array__" in raw:
        return np.asarray(raw["__array__"], dtype=np.dtype(raw["dtype"]))
    if "__tuple__" in raw:
        return tuple(_decode(v, allowed) for v in raw["__tuple__"])
    return {k: _decode(v, allowed) for k, v in raw.items()}


# --------------------------------------------------------------------------- inputs
def identification_inputs(ident: IdentificationResult) -> dict[str, Any]:
    """The numbers a result computed from ``ident`` depends on: eq. (7)'s and eq. (1)'s coefficients
    and ``R_o`` (compared to :data:`INPUT_RTOL` when loading)."""
    th, an = ident.thermal, ident.angle
    return {"b": [float(getattr(th, f"b{i}")) for i in range(1, 6)],
            "angle": [float(an.gain_rad_per_K), float(an.k_s)], "R_o_ohm": float(ident.R_o_ohm)}


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        return set(a) == set(b) and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, bool) or isinstance(b, bool) or isinstance(a, str) or isinstance(b, str):
        return a == b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return math.isclose(a, b, rel_tol=INPUT_RTOL, abs_tol=0.0) or a == b
    return a == b


# --------------------------------------------------------------------------- save and load
def save(name: str, result: Any, inputs: Mapping[str, Any], force: bool = False, **meta: Any) -> Path:
    """Write ``result`` (anything :func:`encode` takes) as stored study ``name``, with the ``inputs`` it was
    computed from and ``meta`` (wall time, notes); atomic, and an existing file is replaced only with ``force``."""
    payload = {"study": name, "simulated": True, "command": command_for(name),
               "inputs": encode(dict(inputs)), **{k: encode(v) for k, v in meta.items()}, "result": encode(result)}
    return atomic_write_text(stored_path(name), json.dumps(payload, indent=1) + "\n", force=force)


def _read(name: str) -> dict[str, Any]:
    path = stored_path(name)
    if not path.is_file():
        raise MissingFileError(f"{path}: no stored result {name!r} (make it with {command_for(name)})")
    try:
        raw = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataError(f"{path}: not a stored result ({exc}); remake it with {command_for(name)}") from None
    if not isinstance(raw, dict) or raw.get("study") != name or "result" not in raw:
        raise DataError(f"{path}: not the stored result {name!r}; remake it with {command_for(name)}")
    return raw


def stored_inputs(name: str) -> dict[str, Any]:
    """The inputs stored study ``name`` was computed from."""
    return decode(_read(name)["inputs"])


def load(name: str, inputs: Mapping[str, Any], types: Iterable[type] = ()) -> Any:
    """Stored study ``name``, after checking it was computed from ``inputs`` (numbers to :data:`INPUT_RTOL`).

    Raises
    ------
    MissingFileError
        No such file; the message names the command that makes it.
    StaleResultError
        It was computed from other inputs (another identification, rig or seed list).
    """
    raw = _read(name)
    stored = decode(raw["inputs"])
    given = decode(encode(dict(inputs)))
    if not _same(stored, given):
        diff = sorted(k for k in set(stored) | set(given) if not _same(stored.get(k), given.get(k)))
        raise StaleResultError(f"{stored_path(name)} was computed from other inputs ({', '.join(diff)} differ); "
                               f"remake it with {command_for(name)}")
    return decode(raw["result"], types)

"""Exceptions raised by :mod:`tpf`: every error on bad input is a :class:`TPFError` (one printable line),
each also the matching built-in (``ValueError``, ``FileNotFoundError``, ...) so ordinary ``except`` works."""

from __future__ import annotations

__all__ = ["TPFError", "ParameterError", "DataError", "SchemaError", "MissingFileError", "OverwriteError",
           "FileAccessError", "BusyError", "FibreDamageError", "OverheatWarning", "ProvenanceError", "FitError",
           "one_line", "quoted", "cut", "QUOTE_LIMIT"]

#: Longest piece of a user's input quoted in a message [characters]; the rest is cut (its length is given).
QUOTE_LIMIT = 40


def one_line(text: str) -> str:
    """``text`` with control characters escaped (a newline in a path becomes ``\\n``): one printable line."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(text))


def quoted(text: object, limit: int = QUOTE_LIMIT) -> str:
    """``repr(text)`` cut to ``limit`` characters (with the whole length): never echo a 32 MB header whole."""
    text = str(text)
    if len(text) <= limit:
        return repr(text)
    return f"{text[:limit]!r}... ({len(text):,} characters)"


def cut(text: object, limit: int = QUOTE_LIMIT) -> str:
    """``str(text)`` cut to ``limit`` characters, the length of the whole given when cut (see :func:`quoted`)."""
    if isinstance(text, int) and not isinstance(text, bool) and abs(text) > 10 ** limit:
        return f"an integer of {len(str(abs(text))) if abs(text) < 10 ** 4000 else 'over 4,000'} digits"
    text = str(text)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text):,} characters)"


class TPFError(Exception):
    """Base class of every error :mod:`tpf` raises on bad input; its message is one line (:func:`one_line`)."""

    def __str__(self) -> str:
        return one_line(super().__str__())


class ParameterError(TPFError, ValueError):
    """A parameter is outside its physical or logical range."""


class DataError(TPFError, ValueError):
    """A recorded data file is malformed (values, sampling, units)."""


class SchemaError(DataError):
    """A recorded data file does not follow the schema (columns, keys)."""


class ProvenanceError(TPFError, ValueError):
    """Something a controller needs from identification is missing (the message says what to pass)."""


class FitError(DataError):
    """An identification that cannot fit these records (the fit is singular or diverges)."""


class MissingFileError(TPFError, FileNotFoundError):
    """A file or directory the schema requires is absent."""


class OverwriteError(TPFError, FileExistsError):
    """Writing would replace a file that already exists (pass ``force=True``)."""


class FileAccessError(TPFError, OSError):
    """A file cannot be read or written (disk full, size limit, permissions, not a regular file)."""


class BusyError(TPFError, BlockingIOError):
    """Another run is writing the same output (a concurrent ``generate-data``)."""


class FibreDamageError(TPFError, RuntimeError):
    """A fibre reached :attr:`tpf.RigParams.damage_C`: the rig stops; :attr:`result` holds the run up to then."""

    result = None


class OverheatWarning(UserWarning):
    """A fibre crossed the rig's safe ceiling (:attr:`tpf.params.RigParams.safe_ceiling_C`)."""

"""Exceptions raised by :mod:`tpf`.

Every error the library raises on bad input derives from :class:`TPFError`, so a
caller (the command line, a course notebook) can catch one class and report its
one-line message. Each subclass also derives from the matching built-in
exception (``ValueError``, ``FileNotFoundError``) so ordinary ``except`` clauses
keep working.
"""

from __future__ import annotations

__all__ = [
    "TPFError",
    "ParameterError",
    "DataError",
    "SchemaError",
    "MissingFileError",
    "OverwriteError",
    "FileAccessError",
    "BusyError",
    "FibreDamageError",
    "OverheatWarning",
    "ProvenanceError",
    "FitError",
    "one_line",
    "quoted",
    "cut",
    "QUOTE_LIMIT",
]

#: Longest piece of a user's input quoted in a message [characters]; the rest is cut (its length is given).
QUOTE_LIMIT = 40


def one_line(text: str) -> str:
    """``text`` with control characters escaped (a newline in a path becomes ``\\n``): one printable line."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(text))


def quoted(text: object, limit: int = QUOTE_LIMIT) -> str:
    """``repr(text)`` of a piece of input, cut to ``limit`` characters (a header line, a cell, an argument).

    A message quotes what it refuses, but never more than a few dozen
    characters of it: the first line of some other file, or a 32 MB header,
    would otherwise be echoed whole.
    """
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
    """Base class of every error raised by :mod:`tpf` on bad input.

    Its message is always one line: control characters in it (a newline in a
    file name, say) are shown escaped.
    """

    def __str__(self) -> str:
        return one_line(super().__str__())


class ParameterError(TPFError, ValueError):
    """A parameter is outside its physical or logical range."""


class DataError(TPFError, ValueError):
    """A recorded data file is malformed (values, sampling, units)."""


class SchemaError(DataError):
    """A recorded data file does not follow the schema (columns, keys)."""


class ProvenanceError(TPFError, ValueError):
    """Something a controller needs from identification is missing: the message says what to pass.

    Raised, for example, when a Kalman design is asked for from bare models
    (no records to fit the two-node model to): nothing falls back to the
    shipped data when a user gave models of their own.
    """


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
    """The (virtual) fibre reached its damage temperature: the rig stops.

    Raised by :class:`tpf.rig.VirtualRig` when a fibre reaches
    :attr:`tpf.params.RigParams.damage_C`. :func:`tpf.loop.run` attaches
    the run up to that sample as :attr:`result` (a
    :class:`~tpf.loop.RunResult`), so that what happened can be plotted.
    """

    result = None


class OverheatWarning(UserWarning):
    """A fibre crossed the rig's safe ceiling (:attr:`tpf.params.RigParams.safe_ceiling_C`)."""

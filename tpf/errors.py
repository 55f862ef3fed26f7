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
]


def one_line(text: str) -> str:
    """``text`` with control characters escaped (a newline in a path becomes ``\\n``): one printable line."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(text))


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

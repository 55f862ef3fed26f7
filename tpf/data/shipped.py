"""Where the shipped data are: package data, found with :mod:`importlib.resources`.

The identification experiments, the stored bounds and the stored Monte Carlo
are installed with the package, so :func:`data_dir` finds them after a plain
``pip install`` as well as in a source tree. Set the environment variable
``TPF_DATA_DIR`` to a directory in the data schema to use other
identification data instead (for example those of a real rig).
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

from ..errors import MissingFileError, ParameterError

__all__ = ["DATA_DIR_ENV", "data_dir", "shipped_path"]

#: Environment variable that, when set, replaces the shipped identification data.
DATA_DIR_ENV = "TPF_DATA_DIR"


def shipped_path(*parts: str) -> Path:
    """Path of a file or directory shipped in ``tpf/data`` (e.g. ``"bounds", "bounds.json"``)."""
    root = resources.files(__package__)
    if not isinstance(root, Path):  # a zipped install: our readers need real files
        raise MissingFileError(f"tpf's data are not on the file system ({root}); install tpf unzipped")
    return root.joinpath(*parts)


def data_dir() -> Path:
    """The identification data: ``$TPF_DATA_DIR`` if set, else the shipped ``identification`` directory.

    ``TPF_DATA_DIR`` set but empty (``TPF_DATA_DIR=$DIR`` with ``DIR`` unset) is refused
    (:class:`~tpf.errors.ParameterError`), never read as "use the shipped data".
    """
    override = os.environ.get(DATA_DIR_ENV)
    if override is not None:
        if not override.strip():
            raise ParameterError(f"{DATA_DIR_ENV} is set but empty: give a directory, or unset it to use the "
                                 "shipped data")
        return Path(override)
    return shipped_path("identification")

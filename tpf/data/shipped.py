"""The shipped identification data (package data, found with :mod:`importlib.resources`, so a plain ``pip
install`` has them); ``TPF_DATA_DIR`` names a directory in the data schema to use instead (a real rig's)."""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

from ..errors import MissingFileError, ParameterError

__all__ = ["DATA_DIR_ENV", "data_dir", "shipped_path"]

#: Environment variable that, when set, replaces the shipped identification data.
DATA_DIR_ENV = "TPF_DATA_DIR"


def shipped_path(*parts: str) -> Path:
    """Path of a file or directory shipped in ``tpf/data`` (e.g. ``"identification", "rig.json"``)."""
    root = resources.files(__package__)
    if not isinstance(root, Path):  # a zipped install: our readers need real files
        raise MissingFileError(f"tpf's data are not on the file system ({root}); install tpf unzipped")
    return root.joinpath(*parts)


def data_dir() -> Path:
    """``$TPF_DATA_DIR`` if set, else the shipped ``identification`` directory; set but empty (``$DIR`` unset) is
    a :class:`~tpf.errors.ParameterError`, never read as "use the shipped data"."""
    override = os.environ.get(DATA_DIR_ENV)
    if override is not None:
        if not override.strip():
            raise ParameterError(f"{DATA_DIR_ENV} is set but empty: give a directory, or unset it to use the "
                                 "shipped data")
        return Path(override)
    return shipped_path("identification")

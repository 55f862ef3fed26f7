"""Where the book's stored results live: ``book/data/`` beside this package."""

from __future__ import annotations

from pathlib import Path

__all__ = ["BOOK_DATA", "book_data_path"]

_HERE = Path(__file__).resolve().parent
#: ``book/data``: the stored results of the studies (bounds, Monte Carlo, calibration, reproducibility);
#: in an installed (non-editable) tpfbook, the copy shipped inside the package (``tpfbook/data``).
BOOK_DATA = _HERE / "data" if (_HERE / "data").is_dir() else _HERE.parent / "data"


def book_data_path(*parts: str) -> Path:
    """A file under :data:`BOOK_DATA` (it may not exist: the loaders say how to make it)."""
    return BOOK_DATA.joinpath(*parts)

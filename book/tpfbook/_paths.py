"""Where the book's stored results live: ``book/data/`` beside this package."""

from __future__ import annotations

from pathlib import Path

__all__ = ["BOOK_DATA", "book_data_path"]

#: ``book/data``: the stored results of the studies (bounds, Monte Carlo, calibration, reproducibility).
BOOK_DATA = Path(__file__).resolve().parent.parent / "data"


def book_data_path(*parts: str) -> Path:
    """A file under :data:`BOOK_DATA` (it may not exist: the loaders say how to make it)."""
    return BOOK_DATA.joinpath(*parts)

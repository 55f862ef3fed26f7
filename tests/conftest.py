"""Shared fixtures: the shipped identification data and the models identified from it.

The book's helper package (``book/tpfbook``, chapter-only computations) is not
part of tpf; its tests import it from the source tree.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

import tpf

BOOK = Path(__file__).resolve().parent.parent / "book"
if str(BOOK) not in sys.path:
    sys.path.insert(0, str(BOOK))


@pytest.fixture(scope="session")
def data_dir():
    return tpf.data_dir()


@pytest.fixture(scope="session")
def identified(data_dir):
    """Output-error identification of the shipped data (computed once per session)."""
    return tpf.identify(data_dir)

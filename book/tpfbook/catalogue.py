"""The library's bad-input catalogue, for the appendix on faults and bad input.

The catalogue is test data of the library (``tests/bad_input_catalogue.py``: each
case, and the exception the library must raise for it); ``tests/test_bad_input.py``
runs every case. The appendix shows the same cases and their messages, so it loads
that one file, from the repository the book is built in, rather than a copy.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

__all__ = ["CATALOGUE_PATH", "load"]

#: The catalogue, beside the tests that use it.
CATALOGUE_PATH = Path(__file__).resolve().parents[2] / "tests" / "bad_input_catalogue.py"


def load(path: Path = CATALOGUE_PATH) -> ModuleType:
    """The catalogue module (``file_cases()``, ``parameter_cases()``, ``check_file_case``, ...)."""
    spec = importlib.util.spec_from_file_location("bad_input_catalogue", path)
    if spec is None or spec.loader is None:
        raise FileNotFoundError(f"{path}: the bad-input catalogue is not there")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module        # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module

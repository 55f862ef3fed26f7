"""The stored studies, by name: what ``python -m tpfbook stored NAME --force`` recomputes.

Each entry takes the identification of the shipped records and ``force`` and writes
``book/data/stored/NAME.json`` (:mod:`tpfbook.stored`), returning its path.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from tpf import IdentificationResult

from . import designs, stored_studies

__all__ = ["STUDIES"]

#: name -> function(ident, force) writing the stored study; listed in the order they are recomputed.
STUDIES: dict[str, Callable[[IdentificationResult, bool], Path]] = {
    designs.KALMAN_DESIGN: designs.save_kalman_design,
    stored_studies.IDENT_BOOTSTRAP: stored_studies.save_bootstrap,
    stored_studies.BEYOND_SWEEP: stored_studies.save_beyond_sweep,
}

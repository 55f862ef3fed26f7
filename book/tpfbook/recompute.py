"""The stored studies, by name: what ``python -m tpfbook stored NAME --force`` recomputes.

Each entry takes the identification of the shipped records and ``force`` and writes
``book/data/stored/NAME.json`` (:mod:`tpfbook.stored`), returning its path.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from tpf import IdentificationResult

from . import designs, estimation, fidelity, predictive, stored_studies

__all__ = ["STUDIES"]

#: name -> function(ident, force) writing the stored study; listed in the order they are recomputed.
STUDIES: dict[str, Callable[[IdentificationResult, bool], Path]] = {
    designs.KALMAN_DESIGN: designs.save_kalman_design,
    estimation.KALMAN_COVERAGE: estimation.save_coverage_study,
    fidelity.HYPOTHESES_STUDY: fidelity.save_hypotheses,
    fidelity.ANGLE_MAP_STUDY: fidelity.save_angle_map,
    fidelity.CAMERA_STUDY: fidelity.save_camera_gains,
    stored_studies.IDENT_BOOTSTRAP: stored_studies.save_bootstrap,
    stored_studies.BEYOND_SWEEP: stored_studies.save_beyond_sweep,
    predictive.CHOICE_STUDIES: predictive.save_choice_studies,
    predictive.MPC_STATE_STUDY: predictive.save_mpc_state_study,
    predictive.PREDICTIVE_SWEEP: predictive.save_predictive_sweep,
}

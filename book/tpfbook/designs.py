"""Designs the chapters share, stored: the Kalman filter's design from the identification records.

:func:`tpf.control.design_kalman` replays the extended Kalman filter over the step trials some forty
times to size the fibre's process noise (half a minute); chapters 6, 7, 8 and 10 all use the same
design, so it is computed once by ``python -m tpfbook stored kalman-design --force`` and loaded here.
``tests/test_stored.py`` recomputes it and compares.
"""

from __future__ import annotations

from pathlib import Path

from tpf import AngleModel, Bridge, IdentificationResult, SensorModel, ThermalModel, TwoNodeModel
from tpf.control import KalmanDesign, design_kalman

from . import stored

__all__ = ["KALMAN_DESIGN", "kalman_design", "compute_kalman_design", "save_kalman_design"]

#: The stored study's name (``book/data/stored/kalman-design.json``).
KALMAN_DESIGN = "kalman-design"
_TYPES = (KalmanDesign, ThermalModel, TwoNodeModel, SensorModel, Bridge, AngleModel)


def compute_kalman_design(ident: IdentificationResult) -> KalmanDesign:
    """``design_kalman(ident)``: the default design from ``ident``'s records (what is stored)."""
    return design_kalman(ident)


def save_kalman_design(ident: IdentificationResult, force: bool = False) -> Path:
    """Compute the design from ``ident`` and store it (replacing a stored one only with ``force``)."""
    return stored.save(KALMAN_DESIGN, compute_kalman_design(ident), stored.identification_inputs(ident), force=force)


def kalman_design(ident: IdentificationResult) -> KalmanDesign:
    """The stored default Kalman design of ``ident`` (StaleResultError if it was made from another identification;
    MissingFileError, naming the command, if there is none). Equal to ``design_kalman(ident)`` to the tolerance
    ``tests/test_stored.py`` checks."""
    return stored.load(KALMAN_DESIGN, stored.identification_inputs(ident), types=_TYPES)

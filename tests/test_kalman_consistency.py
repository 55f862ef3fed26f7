"""The two-node filter's fibre band is honest: process noise on the fibre node, across noise seeds."""

from dataclasses import replace

import pytest

from tpfbook.estimation import (COVERAGE_FREQUENCIES_HZ, COVERAGE_SEEDS, TUNING_FREQUENCIES_HZ, TUNING_SEEDS,
                                two_sigma_coverage)
from tpf.loop import tracking_run
from tpfbook import designs


@pytest.fixture(scope="module")
def design(identified):
    """The default design of the shipped identification, ``design_kalman(identified)``: its stored copy
    (tpfbook.designs.kalman_design), which tests/test_stored.py holds equal to a fresh ``design_kalman``."""
    return designs.kalman_design(identified)


def test_fibre_process_noise_is_sized(design):
    # measured: 5.2e-3 K^2 per step (1.4 times the median rule's 3.7e-3; two orders above the winding's B B^T q_P)
    assert 2e-3 < design.q_fibre_K2 < 1e-2


def test_scored_seeds_and_frequencies_were_not_tuned_on():
    assert not set(COVERAGE_SEEDS) & set(TUNING_SEEDS) and 1 not in COVERAGE_SEEDS + TUNING_SEEDS
    assert not set(COVERAGE_FREQUENCIES_HZ) & set(TUNING_FREQUENCIES_HZ)


def test_two_sigma_band_needs_the_fibre_noise(identified, design):
    run = tracking_run("proposed", 0.06, identified, seed=1)
    rig = identified.data.rig
    without = two_sigma_coverage(replace(design, q_fibre_K2=0.0), [run], rig.bridge, rig.v_min_V)
    with_noise = two_sigma_coverage(design, [run], rig.bridge, rig.v_min_V)
    # measured at 0.06 Hz, seed 1: coverage 0.12 without, NEES ~280
    assert without["coverage"] < 0.3
    assert with_noise["rms_K"] < without["rms_K"]
    assert 0.85 < with_noise["nis"] < 1.15


# The 2-sigma band across ten seeds (0.03, 0.06, 0.1 Hz; mean 0.90-0.99, no seed below 0.85, the median
# rule alone lower) is the stored study of chapter 7: tests/test_stored_estimation.py checks those claims
# on the stored file and replays its extreme seeds.

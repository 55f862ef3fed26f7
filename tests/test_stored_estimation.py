"""The Kalman chapter's stored study (book/data/stored/kalman-coverage-seeds.json), recomputed in part, and the
checks the chapter makes of the stored Kalman design.

The coverage study is sixty closed-loop runs of the Kalman controller (ten seeds, three frequencies, the default
design and the median rule alone); the test here replays two of its seeds at 0.03 Hz for both designs: seed 11,
the lowest of both designs' coverage at that frequency, and seed 2.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tpf.control import FIBRE_NOISE_FACTOR, design_kalman
from tpfbook import designs, estimation, stored

#: The part recomputed: one frequency, the lowest-coverage seed and a typical one.
PART_HZ, PART_SEEDS = 0.03, (2, 11)
# Tolerances measured by recomputing the part with the designs' process noises nudged by 1e-9 to 1e-5 (relative):
# the closed loop amplifies such nudges to at most 0.010 of coverage, 1.1e-3 deg of RMS and 0.008 K of mean error;
# these are about twice that.
COVERAGE_ATOL, RMS_ATOL_DEG, MEAN_ERROR_ATOL_K = 0.02, 3e-3, 0.015


@pytest.fixture(scope="module")
def design(identified):
    return designs.kalman_design(identified)


@pytest.fixture(scope="module")
def kept(identified):
    return estimation.coverage_study(identified)


def test_the_stored_coverage_study_recomputes_in_part(identified, design, kept):
    for name, d in estimation.coverage_designs(design).items():
        out = estimation.coverage_across_seeds(d, identified.thermal, identified.angle,
                                               frequencies=(PART_HZ,), seeds=PART_SEEDS)
        back = estimation.SeedCoverage.from_summary(out, PART_SEEDS).summary()
        assert back == out                              # the loader rebuilds what coverage_across_seeds returns
        cols = [estimation.COVERAGE_SEEDS.index(s) for s in PART_SEEDS]
        for key, atol in (("coverage", COVERAGE_ATOL), ("rms_deg", RMS_ATOL_DEG),
                          ("mean_error_K", MEAN_ERROR_ATOL_K)):
            np.testing.assert_allclose(out[key][PART_HZ], np.asarray(kept[name][key][PART_HZ])[cols],
                                       rtol=0.0, atol=atol, err_msg=f"{name} {key}")


def test_the_stored_coverage_study_holds_what_the_chapter_says(kept):
    d, a = kept["design"], kept["alone"]
    assert d["n"] == a["n"] == len(estimation.COVERAGE_SEEDS) * len(estimation.COVERAGE_FREQUENCIES_HZ) == 30
    assert tuple(d["per_frequency"]) == estimation.COVERAGE_FREQUENCIES_HZ
    for f, st in d["per_frequency"].items():
        assert 0.90 <= st["mean"] <= 0.99 and st["min"] >= 0.85, (f, st)
        # the rule alone covers less on average and on its lowest seed, and the fibre estimate runs warm
        assert a["per_frequency"][f]["mean"] < st["mean"] and a["per_frequency"][f]["min"] < st["min"] - 0.03
        assert np.mean(d["mean_error_K"][f]) > 0


def test_the_stored_coverage_study_is_refused_for_other_seeds(identified, monkeypatch):
    monkeypatch.setattr(estimation, "COVERAGE_SEEDS", tuple(range(2, 7)))
    with pytest.raises(stored.StaleResultError, match="seeds differ"):
        estimation.coverage_study(identified)


def test_the_stored_design_is_design_kalman_but_for_the_fibre_noise(identified, design):
    # the check the chapter's setup cell makes (the whole design is recomputed in tests/test_stored.py)
    live = design_kalman(identified, fibre_noise=False)
    assert estimation.design_difference(live, replace(design, q_fibre_K2=0.0)) < 1e-6
    assert estimation.design_difference(live, design) == 1.0      # q_f: 0 against the stored, relative 1


def test_the_stored_fibre_noise_meets_the_median_rule(identified, design):
    # fibre_process_noise bisects log q_f to 0.05; the median moves by ~0.11 per unit of log q_f near it
    # (measured: 0.675 at the rule's q_f, 0.639 at 1.4 times it), so the rule holds to ~0.006 at the stored one
    rule = replace(design, q_fibre_K2=design.q_fibre_K2 / FIBRE_NOISE_FACTOR)
    assert estimation.fibre_median_z(rule, identified) == pytest.approx(estimation.MEDIAN_ABS_NORMAL, abs=0.006)

"""Tests of tpfbook.fidelity: chapter 06b's hypotheses for the paper's proposed row, tested on both rows.

Every expected value comes from the paper's Table III, from the structure of the
controllers (a feed-forward error cannot reach the feedback-only controller; a
camera gain cancels between eqs. 7 and 1) or from another code path, never from
a copied run.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tpfbook.reproducibility import TOLERANCES
from tpf.errors import ParameterError
from tpf.loop import tracking_run
from tpf.params import RigParams
from tpf.rig import VirtualRig
from tpfbook import fidelity as F

RMS_TOL = TOLERANCES["rms_deg"].value


@pytest.fixture(scope="module")
def models(identified):
    return identified.thermal, identified.angle


def test_the_criterion_accepts_the_paper_and_refuses_a_miss():
    assert F.survives(F.PAPER)
    off = {k: dict(v) for k, v in F.PAPER.items()}
    off["feedback"][0.06] += F.TOLERANCE_DEG * 1.01
    assert not F.survives(off)
    assert F.largest_miss(off, "feedback") == pytest.approx(F.TOLERANCE_DEG * 1.01)
    assert F.largest_miss(off, "proposed") == 0.0


def test_neutral_feed_forward_variant_is_the_proposed_controller(models):
    thermal, angle = models
    for f in F.FREQS:
        plain = tracking_run("proposed", f, thermal, angle, seed=3, periods=1, scored_periods=1)
        rig = VirtualRig(seed=3, camera=False)
        ctrl = F.FeedForwardVariant(thermal, angle, rig.bridge, frequency_Hz=f, ff_tau_s=0.7)
        same = tracking_run(ctrl, f, rig=rig, seed=3, periods=1, scored_periods=1)
        assert same.rms() == pytest.approx(plain.rms(), abs=RMS_TOL)


def test_feed_forward_errors_cannot_move_the_feedback_row(models):
    thermal, angle = models
    plain = tracking_run("feedback", 0.06, thermal, angle, seed=2, periods=1, scored_periods=1).rms()
    for opts in ({"ff_gain": 3.0}, {"ff_shift_s": 1.0}, {"ff_tau_s": 0.2}, {"ff_time_constant": 2.0}):
        rig = VirtualRig(seed=2, camera=False)
        ctrl = F.FeedForwardVariant(thermal, angle, rig.bridge, feedforward=False, frequency_Hz=0.06, **opts)
        r = tracking_run(ctrl, 0.06, rig=rig, seed=2, periods=1, scored_periods=1)
        assert r.rms() == pytest.approx(plain, abs=RMS_TOL)
        # ... while the same error does move the proposed controller
        moved = F.ff_variant_run(thermal, angle, "proposed", 0.06, seed=2, **opts).rms()
        assert abs(moved - tracking_run("proposed", 0.06, thermal, angle, seed=2).rms()) > 10 * RMS_TOL


def test_a_lead_reads_the_trajectory_it_was_given(models):
    thermal, angle = models
    rig = VirtualRig(seed=1, camera=False)
    ctrl = F.FeedForwardVariant(thermal, angle, rig.bridge, frequency_Hz=0.03, ff_shift_s=0.5)
    with pytest.raises(ParameterError, match="trajectory"):
        tracking_run(ctrl, 0.06, rig=rig, seed=1, periods=1, scored_periods=1)
    with pytest.raises(ParameterError, match="frequency_Hz"):
        F.FeedForwardVariant(thermal, angle, rig.bridge, ff_shift_s=0.5)


def test_the_fitted_angle_mismatch_breaks_the_feedback_row(models):
    """Eq. (1) scaled to meet the paper's proposed row takes the feedback row far from the paper's."""
    thermal, angle = models
    g, l = 0.881, 2.99
    mis = F.mismatch_rows(thermal, angle, g, l)
    assert F.largest_miss(mis["rms"], "proposed") < F.TOLERANCE_DEG     # it meets the row it was fitted to
    assert F.largest_miss(mis["rms"], "feedback") > 3 * F.TOLERANCE_DEG  # and breaks the other one
    assert not F.survives(mis["rms"])
    base = F.mismatch_rows(thermal, angle, 1.0, 1.0)
    for f in F.FREQS:   # the feedback-only controller's lag, which the paper reports, mostly goes
        assert mis["lag_s"]["feedback"][f] < 0.5 * base["lag_s"]["feedback"][f]
        assert mis["rms"]["feedback"][f] < base["rms"]["feedback"][f]


def test_a_camera_gain_cancels_in_the_proposed_controller():
    """Records made with another camera gain move c/k_s, not the proposed row; the feedback row moves.

    On the chapter's stored study, which ``tests/test_stored_fidelity.py`` recomputes at two of its gains."""
    default = RigParams().instruments.camera_gain
    ref, *others = F.stored_camera_gains()
    assert ref.camera_gain == default and others
    for other in others:
        ratio = other.camera_gain / default
        assert other.gain_ratio == pytest.approx(1 / ratio, rel=0.02)
        assert other.static_ratio == pytest.approx(ratio, rel=0.02)
        for f in F.FREQS:
            assert other.rows["proposed"][f] == pytest.approx(ref.rows["proposed"][f], abs=0.02)
            assert abs(other.rows["feedback"][f] - ref.rows["feedback"][f]) > 0.05


def test_fit_hypothesis_takes_the_best_grid_point(models):
    thermal, angle = models
    h = dataclasses.replace(F.HYPOTHESES[0], bounds=((0.5, 1.5),))
    r = F.fit_hypothesis(h, thermal, angle, points=3)
    np.testing.assert_allclose(r.grid, [0.5, 1.0, 1.5])
    cost = sum((r.grid_rms[f] - F.PAPER_PROPOSED[f]) ** 2 for f in F.FREQS)
    assert r.values == (r.grid[int(np.argmin(cost))],)
    assert r.degrees_of_freedom == 1
    assert r.rows["feedback"][0.03] == pytest.approx(tracking_run("feedback", 0.03, thermal, angle, seed=1).rms(),
                                                     abs=RMS_TOL)
    assert "survives" in F.hypotheses_table([r]).splitlines()[0]


def test_verdict_table_reports_each_row_miss(models):
    thermal, angle = models
    h = dataclasses.replace(F.HYPOTHESES[1], bounds=((1.0, 1.0),))   # the identified feed-forward
    r = F.fit_hypothesis(h, thermal, angle, points=1)
    line = F.verdict_table([r]).splitlines()[-1]
    assert line.split()[-1] == "no"
    assert f"{F.largest_miss(r.rows, 'proposed'):.1f}" in line and f"{F.largest_miss(r.rows, 'feedback'):.1f}" in line


def test_only_a_strong_feed_forward_survives_among_the_timing_and_gain_errors(models):
    """The chapter's verdict: u_FF about three times too strong meets both rows; a lead alone cannot."""
    thermal, angle = models
    strong = F.fit_hypothesis(dataclasses.replace(F.HYPOTHESES[0], bounds=((3.0, 3.5),)), thermal, angle, points=3)
    assert strong.survives and strong.degrees_of_freedom == 1
    lead = next(h for h in F.HYPOTHESES if h.parameters == ("lead",))
    timed = F.fit_hypothesis(lead, thermal, angle, points=9)
    assert not timed.survives
    assert F.largest_miss(timed.rows, "proposed") > 2 * F.TOLERANCE_DEG

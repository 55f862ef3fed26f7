"""The reproducibility contract: measured spreads stay inside the tolerances the tests and the book use."""

from __future__ import annotations

import numpy as np
import pytest

from tpf.data.schema import read_directory
from tpf.errors import ParameterError
from tpf.loop import tracking_run
from tpfbook.reproducibility import TOLERANCES, compare_runs, measure_reproducibility, nudged_identification


@pytest.fixture(scope="module")
def report(data_dir, identified):
    return measure_reproducibility(read_directory(data_dir), identified, controllers=("feedback", "proposed"),
                                   frequencies=(0.06,), seeds=(2, 3))


def test_nudges_stay_within_the_tolerances(report):
    assert report.within_tolerance(), report.table()
    assert len(report.rows) == 2 * 4 + 4     # four metrics of two runs; two stored bounds, two stored MC rows
    assert len(report.nudges) == 5


def test_a_nudge_of_the_rig_never_reaches_the_readings(report):
    """The instruments quantise an ulp of the rig's state away: the loop repeats exactly."""
    assert report.rig_nudge_runs == 4
    assert report.rig_nudge_divergences == 0


def test_a_nudge_of_the_model_moves_the_proposed_loop(report):
    """The spread is real (not zero by construction): a model nudge sends the proposed loop down another path."""
    row = next(r for r in report.rows if r.quantity == "proposed 0.06 Hz: RMS")
    assert 0 < row.nudge_spread <= TOLERANCES["rms_deg"].value
    # the physical spread across seeds exceeds the numerical one
    assert row.seed_spread > row.nudge_spread


def test_tolerances_are_not_wider_than_the_measurement_justifies(report):
    """Each closed-loop tolerance is at most 100 times the largest spread measured for its kind."""
    for key in ("rms_deg", "estimation_rms_K", "max_fibre_C"):
        spread = max(r.nudge_spread for r in report.rows if r.tolerance is TOLERANCES[key])
        assert TOLERANCES[key].value <= 100 * spread, key


def test_identification_moves_by_less_than_its_tolerance(report):
    rel = report.identification_rel
    assert set(rel) == {"b1", "b2", "b3", "b4", "b5", "c", "b"}
    assert max(rel.values()) <= TOLERANCES["identification"].value
    assert max(rel.values()) > 0          # the nudge did reach the fit


def test_report_renders(report):
    text = report.table()
    assert "1-ulp nudge" in text and "proposed 0.06 Hz: RMS" in text
    out = report.to_json()
    assert out["rows"][0]["tolerance"] == TOLERANCES[("rms_deg")].value
    ax = report.plot()
    assert len(ax.get_yticklabels()) == len(report.rows)


def test_nudged_identification_refuses_nothing_silently(data_dir, identified):
    data = read_directory(data_dir)
    again = nudged_identification(data, trial=3, sample=10, column="angle_deg")
    assert again.thermal.b3 == pytest.approx(identified.thermal.b3, rel=TOLERANCES["identification"].value)


def test_compare_runs_refuses_runs_of_different_length(identified):
    a = tracking_run("feedback", 0.1, identified.thermal, identified.angle, seed=1, periods=1, scored_periods=1)
    b = tracking_run("feedback", 0.1, identified.thermal, identified.angle, seed=1, periods=2, scored_periods=1)
    with pytest.raises(ParameterError):
        compare_runs(a, b)
    assert np.isfinite(compare_runs(a, a).max_state_rel)

"""Chapter 06b's stored studies (book/data/stored/fidelity-*.json), each recomputed in part and compared.

The tolerances: a run's RMS and phase lag to ``TOLERANCES["rms_deg"]`` and ``["phase_lag_s"]``, what the
reproducibility study measured when a command crosses a DA step differently; the fit of eq. (1) to all four
numbers, whose objective is flat near its optimum, to a few times how far it moved when restarted from a
nudged starting point (g by 8e-4, l by 0.011, the rows by up to 0.008 deg); identified coefficients to 1e-6 relative,
far above how they round across machines.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tpf.loop import tracking_run
from tpfbook import fidelity as F, stored
from tpfbook.reproducibility import TOLERANCES

RMS_TOL = TOLERANCES["rms_deg"].value
LAG_TOL = TOLERANCES["phase_lag_s"].value
#: fit_all_four's (g, l) and rows [deg]: a few times their move from a nudged start.
ALL_FOUR_TOL = {"g": 4e-3, "l": 0.05, "rows_deg": 0.03}


@pytest.fixture(scope="module")
def models(identified):
    return identified.thermal, identified.angle


@pytest.fixture(scope="module")
def hypotheses(identified):
    return F.stored_hypotheses(identified)


def _rows_close(fresh, kept, tol):
    for k in F.CONTROLLERS:
        for f in F.FREQS:
            assert fresh[k][f] == pytest.approx(kept[k][f], abs=tol), (k, f)


def _score(h, models, values, seed=F.SCORE_SEED):
    runs = {k: {f: h.run(*models, k, f, seed, values) for f in F.FREQS} for k in F.CONTROLLERS}
    return ({k: {f: r.rms() for f, r in v.items()} for k, v in runs.items()},
            {k: {f: r.phase_lag_s() for f, r in v.items()} for k, v in runs.items()})


def test_the_stored_hypotheses_are_the_feed_forward_ones_fitted_on_their_grids(hypotheses):
    assert [r.hypothesis for r in hypotheses] == list(F.feed_forward_hypotheses())
    for r in hypotheses:
        if r.grid.size:       # the fitted value is the grid point nearest the paper's row
            cost = sum((r.grid_rms[f] - F.PAPER_PROPOSED[f]) ** 2 for f in F.FREQS)
            assert len(r.grid) == 49 and r.values == (r.grid[int(np.argmin(cost))],)
        assert r.survives == F.survives(r.rows)


def test_stored_one_parameter_fits_recompute_at_three_grid_points(hypotheses, models):
    """Each one-parameter hypothesis: its curve at the ends and at the fitted point (fitting seed),
    and both rows at the fitted value (scoring seed)."""
    for r in (r for r in hypotheses if r.grid.size):
        h = r.hypothesis
        for i in (0, int(np.flatnonzero(r.grid == r.values[0])[0]), len(r.grid) - 1):
            for f in F.FREQS:
                fresh = h.run(*models, "proposed", f, F.FIT_SEED, (r.grid[i],)).rms()
                assert fresh == pytest.approx(r.grid_rms[f][i], abs=RMS_TOL), (h.name, i, f)
        rows, lags = _score(h, models, r.values)
        _rows_close(rows, r.rows, RMS_TOL)
        _rows_close(lags, r.lag_s, LAG_TOL)


def test_the_stored_two_parameter_fit_beats_its_grid_neighbours(hypotheses, models):
    """u_FF x g with a lead: the stored point is no worse than the four grid points around it, and its rows
    recompute."""
    r = next(r for r in hypotheses if len(r.values) == 2)
    h = r.hypothesis
    steps = [(hi - lo) / 8 for lo, hi in h.bounds]      # the 9 x 9 grid's steps

    def cost(values):
        return sum((h.run(*models, "proposed", f, F.FIT_SEED, values).rms() - F.PAPER_PROPOSED[f]) ** 2
                   for f in F.FREQS)

    best = cost(r.values)
    for axis in (0, 1):
        for sign in (-1, 1):
            v = list(r.values)
            v[axis] += sign * steps[axis]
            lo, hi = h.bounds[axis]
            if lo - 1e-9 <= v[axis] <= hi + 1e-9:
                assert best <= cost(tuple(v)) + 2 * RMS_TOL ** 2, (axis, sign)
    rows, lags = _score(h, models, r.values)
    _rows_close(rows, r.rows, RMS_TOL)
    _rows_close(lags, r.lag_s, LAG_TOL)


def test_the_stored_angle_map_recomputes_at_corners_and_centre(identified, models):
    kept = F.stored_angle_map(identified)
    assert kept.gains == F.MAP_GAINS and kept.lags == F.MAP_LAGS
    gi, li = [0, 4, 6], [0, 6]
    fresh = F.angle_grids(*models, [kept.gains[i] for i in gi], [kept.lags[j] for j in li])
    for k in F.CONTROLLERS:
        for f in F.FREQS:
            np.testing.assert_allclose(fresh[k][f], kept.grids[k][f][np.ix_(gi, li)], rtol=0, atol=RMS_TOL)
    # the identified eq. (1) (g = l = 1) is the chapter's plain run
    assert kept.grids["proposed"][0.06][4, 1] == pytest.approx(
        tracking_run("proposed", 0.06, *models, seed=F.SCORE_SEED).rms(), abs=RMS_TOL)


def test_the_stored_fit_to_all_four_numbers_recomputes(identified, models):
    kept = F.stored_angle_map(identified)
    (g, l), rows = F.fit_all_four(*models)
    assert g == pytest.approx(kept.all_four[0], abs=ALL_FOUR_TOL["g"])
    assert l == pytest.approx(kept.all_four[1], abs=ALL_FOUR_TOL["l"])
    _rows_close(rows, kept.all_four_rows, ALL_FOUR_TOL["rows_deg"])
    assert not F.survives(kept.all_four_rows)


def test_the_stored_camera_study_recomputes_at_two_gains():
    kept = F.stored_camera_gains()
    assert tuple(r.camera_gain for r in kept) == F.CAMERA_GAINS
    fresh = F.camera_gain_study([F.CAMERA_GAINS[0], F.CAMERA_GAINS[2]])
    for new, old in zip(fresh, (kept[0], kept[2])):
        assert new.camera_gain == old.camera_gain
        for name in ("gain_ratio", "static_ratio", "time_constant_s"):
            assert getattr(new, name) == pytest.approx(getattr(old, name), rel=1e-6, abs=0.0), name
        _rows_close(new.rows, old.rows, RMS_TOL)


def test_the_stored_fidelity_studies_refuse_another_identification(identified):
    other = dataclasses.replace(identified, R_o_ohm=identified.R_o_ohm * (1 + 1e-3))
    for load in (F.stored_hypotheses, F.stored_angle_map):
        with pytest.raises(stored.StaleResultError, match="R_o_ohm differ"):
            load(other)

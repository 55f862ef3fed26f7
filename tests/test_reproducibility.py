"""The reproducibility contract: measured spreads stay inside the tolerances the tests and the book use.

Also the stored results that the measurement recomputes, against their files: the book's stored
reproducibility measurement (book/data/reproducibility.json), the bound at 0.06 Hz
(book/data/bounds) and two rigs of the single-run controllers' Monte Carlo (book/data/robustness).
The measurement's runs and these tests' are the same computations, so they share one module (one
pytest-xdist worker under ``--dist loadscope``) and each solve and Monte Carlo is computed once here
(:func:`computed_once`); every comparison is made as before.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from tpf.data.schema import read_directory
from tpf.errors import ParameterError
from tpf.loop import tracking_run
from tpf.params import RigParams
from tpfbook import reproducibility as book_repro
from tpfbook.bounds import load_bounds
from tpfbook.montecarlo import MC_EXTRAS_PATH, load_monte_carlo
from tpfbook.reproducibility import TOLERANCES, compare_runs, measure_reproducibility, nudged_identification


def _once(fn, cache: dict, ignore: tuple[str, ...] = ()):
    """``fn`` computed once per distinct call (arguments by their repr; ``ignore`` keywords left out)."""
    def wrapper(*args, **kwargs):
        key = repr((args, sorted((k, v) for k, v in kwargs.items() if k not in ignore)))
        if key not in cache:
            cache[key] = fn(*args, **kwargs)
        return cache[key]
    return wrapper


@pytest.fixture(scope="module")
def computed_once():
    """``solve_bound`` and ``extras_monte_carlo`` as the measurement calls them, each call computed once.

    Returns the two memoised functions, for this module's tests to ask for the same solves and
    Monte Carlo runs. ``data_dir`` is not part of the key: every call here passes the shipped data
    (as a folder or as the records read from it).
    """
    solves, runs = {}, {}
    solve = _once(book_repro.solve_bound, solves)
    extras = _once(book_repro.extras_monte_carlo, runs, ignore=("data_dir",))
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(book_repro, "solve_bound", solve)
        mp.setattr(book_repro, "extras_monte_carlo", extras)
        yield solve, extras


@pytest.fixture(scope="module")
def report(data_dir, identified, computed_once):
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


# --------------------------------------------------------------------------- the stored measurement
# The full measurement takes minutes (``cd book && python -m tpfbook.reproducibility --force``); here
# its feedback rows at 0.06 Hz are measured again (in ``report``) and compared with the stored rows, to
# the tolerances the measurement itself justifies.
@pytest.fixture(scope="module")
def stored():
    return book_repro.load()


def test_stored_file_is_what_the_command_writes(stored):
    meta = stored.data["meta"]
    assert meta["command"] == book_repro.COMMAND
    assert {"rows", "nudges", "seeds", "rig_nudge_divergences", "rig_nudge_runs"} <= set(stored.data)
    # strict JSON (no NaN): the file can be read by any JSON parser
    json.loads(book_repro.DEFAULT_PATH.read_text(), parse_constant=lambda c: pytest.fail(f"{c} in file"))


def test_stored_measurement_keeps_the_contract(stored):
    assert stored.data["within_tolerance"]
    assert stored.data["rig_nudge_divergences"] == 0
    for row in stored.rows:
        assert row["nudge_spread"] <= row["tolerance"], row["quantity"]


def test_a_cheap_part_recomputes_to_the_stored_rows(stored, report):
    by_name = {r["quantity"]: r for r in stored.rows}
    fresh = [row for row in report.rows if row.quantity.startswith("feedback 0.06 Hz: ")]
    assert len(fresh) == 4
    for row in fresh:
        old = by_name[row.quantity]
        assert row.tolerance.value == old["tolerance"], row.quantity
        # the same run, on this machine or another: within the measured tolerance
        assert abs(row.nominal - old["nominal"]) <= row.tolerance.value, (row.quantity, row.nominal, old)
        assert row.nudge_spread <= row.tolerance.value, row.quantity


def test_the_stored_table_prints_only_the_decimals_the_tolerance_allows(stored):
    text = repr(stored.table())
    rms = next(r for r in stored.rows if r["quantity"] == "feedback 0.06 Hz: RMS")
    assert rms["digits"] == TOLERANCES["rms_deg"].digits
    assert f"{rms['nominal']:.{rms['digits']}f}" in text
    assert f"{rms['nominal']:.{rms['digits'] + 1}f}" not in text


# --------------------------------------------------------------------------- stored bound, stored Monte Carlo
@pytest.mark.parametrize("antagonistic", [False, True])
def test_one_stored_frequency_recomputes(computed_once, antagonistic):
    """A cold solve at 0.06 Hz matches the stored (warm-started, made on another machine) value.

    To IPOPT's convergence tolerance (measured: about 1e-12), also on a rig one ulp off.
    """
    solve, _ = computed_once
    table = load_bounds()
    stored = table.result(0.06, antagonistic)
    p = RigParams()
    nudged = dataclasses.replace(p, chamber_air_speed_m_per_s=float(np.nextafter(p.chamber_air_speed_m_per_s, 1.0)))
    for params in (p, nudged):
        fresh = solve(0.06, antagonistic=antagonistic, params=params, settings=table.settings)
        assert fresh.success
        assert fresh.rms_deg == pytest.approx(stored.rms_deg, rel=TOLERANCES["bound"].value, abs=0.0)


@pytest.mark.parametrize("nudge", [False, True], ids=["as identified", "b1 one ulp larger"])
def test_stored_monte_carlo_of_the_single_run_controllers_recomputes(computed_once, identified, data_dir, nudge):
    """book/data/robustness holds the Kalman and antagonistic Monte Carlo on all 200 rigs; recompute two rigs.

    The stored file was made on another machine: the identification fits and
    the Kalman filter's matrix products differ there by ulps, and a closed loop
    turns that into about 1e-5 deg of RMS. The comparison is to the measured
    closed-loop tolerance, and once more with ``b1`` one ulp larger, which sends
    every loop down another path on any machine.
    """
    _, extras = computed_once
    stored = load_monte_carlo(MC_EXTRAS_PATH)
    assert stored.n_rigs == 200 and stored.frequencies == (0.06,)
    for name in ("kalman", "antagonistic"):
        assert np.isfinite(stored.rms_deg[name]).all()
    thermal = identified.thermal
    if nudge:
        thermal = thermal.replace(b1=float(np.nextafter(thermal.b1, 2.0)))
    fresh = extras(thermal, identified.angle, data_dir=data_dir, extras_n_rigs=2, workers=1)
    assert np.array_equal(fresh.factors, stored.factors) and np.array_equal(fresh.seeds, stored.seeds)
    tol = TOLERANCES["rms_deg"].value
    for name in ("kalman", "antagonistic"):
        np.testing.assert_allclose(fresh.rms_deg[name][:2], stored.rms_deg[name][:2], rtol=0, atol=tol)
        np.testing.assert_allclose(fresh.nominal_rms_deg[name], stored.nominal_rms_deg[name], rtol=0, atol=tol)

"""The book's stored reproducibility measurement (book/data/reproducibility.json) against a fresh one.

The full measurement takes minutes (``cd book && python -m tpfbook.reproducibility --force``);
here one controller at one frequency is measured again and compared with the stored rows, to the
tolerances the measurement itself justifies (``tpfbook.reproducibility.TOLERANCES``).
"""

from __future__ import annotations

import json

import pytest

from tpfbook.reproducibility import TOLERANCES, measure_reproducibility
from tpf.data import read_directory
from tpfbook import reproducibility as book_repro


@pytest.fixture(scope="module")
def stored():
    return book_repro.load()


@pytest.fixture(scope="module")
def fresh(data_dir, identified):
    return measure_reproducibility(read_directory(data_dir), identified, controllers=("feedback",),
                                   frequencies=(0.06,), seeds=(2,), stored=False)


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


def test_a_cheap_part_recomputes_to_the_stored_rows(stored, fresh):
    by_name = {r["quantity"]: r for r in stored.rows}
    assert len(fresh.rows) == 4
    for row in fresh.rows:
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

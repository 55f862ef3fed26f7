"""The stored study of chapter 11 (book/results/other_rigs.json): its shape, and a part of it recomputed.

The full study (every rig, controller, frequency and ten seeds) takes minutes;
this recomputes one rig at one frequency for one seed and two controllers and
holds the stored numbers to the measured tolerances of
:data:`tpfbook.reproducibility.TOLERANCES`: closed-loop RMS and bound as
they are; the validation errors to ten times the identification's (they are
computed from fitted coefficients, each within it).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

from tpfbook.reproducibility import TOLERANCES

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "book"))
structures = pytest.importorskip("tpfbook.structures")


@pytest.fixture(scope="module")
def stored():
    return structures.load_study()


def test_the_stored_study_covers_every_rig_controller_frequency_and_seed(stored):
    assert stored["schema"] == "tpfbook.other_rigs/1"
    assert stored["seeds"] == list(structures.SCORED_SEEDS) and len(stored["seeds"]) >= 10
    assert set(stored["rigs"]) == set(structures.RIGS)
    for name, r in stored["rigs"].items():
        assert set(r["bound_deg"]) == {f"{f:g}" for f in structures.FREQUENCIES}
        assert set(r["rms_deg"]) == set(structures.CONTROLLER_KINDS)
        for kind, per in r["rms_deg"].items():
            for f, values in per.items():
                assert len(values) == len(stored["seeds"])
                assert all(math.isnan(v) or v > 0 for v in values), (name, kind, f)
        sel = r["selection"]
        assert sel["choice"] in sel["candidates"]
    rows = structures.variants_rows(stored)
    assert len(rows) == len(structures.RIGS) * len(structures.FREQUENCIES) * len(structures.CONTROLLER_KINDS)


def test_a_part_recomputed_matches_the_stored_study(stored):
    name, f = "torque", 0.06
    part = structures.rig_study(name, seeds=(stored["seeds"][0],), frequencies=(f,), kinds=("proposed", "mpc"))
    ref = stored["rigs"][name]
    assert part["selection"]["choice"] == ref["selection"]["choice"]
    for cand, err in part["selection"]["validation_rmse_deg"].items():
        assert err == pytest.approx(ref["selection"]["validation_rmse_deg"][cand],
                                    rel=TOLERANCES["identification"].value * 10)
    key = f"{f:g}"
    assert part["bound_deg"][key] == pytest.approx(ref["bound_deg"][key], rel=TOLERANCES["bound"].value)
    for kind in ("proposed", "mpc"):
        assert part["rms_deg"][kind][key][0] == pytest.approx(ref["rms_deg"][kind][key][0],
                                                              abs=TOLERANCES["rms_deg"].value), kind

"""The stored calibration surface (book/data/calibration/surface.json) against a live evaluation."""

import json
from pathlib import Path

import pytest

from tpfbook.calibrate import evaluate_rig
from tpf.params import RigParams

SURFACE = Path(__file__).resolve().parent.parent / "book" / "data" / "calibration" / "surface.json"


def test_stored_surface_matches_the_calibrated_point():
    surf = json.loads(SURFACE.read_text())
    params = RigParams()
    here = {"chamber_air_speed_m_per_s": params.chamber_air_speed_m_per_s, "R2_ohm": params.bridge.R2_ohm}
    stored = next(p for p in surf["points"] if p["values"] == here)
    live = evaluate_rig(params, values=here)
    for f, rms in live.feedback_rms.items():
        # same pipeline, same seeds: equal on one machine; BLAS/SIMD rounding elsewhere stays far below this
        assert stored["feedback_rms_deg"][str(f)] == pytest.approx(rms, abs=2e-3)
    assert stored["holds_peak"] == live.holds_peak
    # the widened grid's best rig that holds the peak is interior (not at an edge of the air-speed axis)
    speeds = surf["grid"]["chamber_air_speed_m_per_s"]
    assert min(speeds) < surf["best_holding_peak"]["chamber_air_speed_m_per_s"] < max(speeds)

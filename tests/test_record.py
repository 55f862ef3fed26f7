"""rerun recordings: written column-wise, read back with rerun's own reader."""

from __future__ import annotations

import numpy as np
import pytest

from tpf.errors import OverwriteError
from tpf.loop import tracking_run
from tpf.record import SERIES, groups_of, save_rrd
from tpfbook.runs import read_rrd_counts, read_rrd_views


@pytest.fixture(scope="module")
def result(identified):
    return tracking_run("proposed", 0.06, identified.thermal, identified.angle, seed=2, periods=1,
                        scored_periods=1)


def test_recording_has_every_entity_with_every_sample(result, tmp_path):
    path = save_rrd(result, tmp_path / "run.rrd")
    counts = read_rrd_counts(path)
    expected = {"angle/desired", "angle/measured", "angle/true", "temperature/desired", "temperature/estimated",
                "temperature/true", "input/v_in", "input/u_ff", "input/u_fb", "sensor/r_tpf"}
    assert set(SERIES) == expected
    assert counts == {entity: len(result.time_s) for entity in expected}


def test_extra_series_and_overwrite_protection(result, tmp_path):
    band = np.asarray(result.dT_est_K) + 1.0
    path = save_rrd(result, tmp_path / "run.rrd", extra={"temperature/upper": (band, "upper", (1, 2, 3))})
    assert read_rrd_counts(path)["temperature/upper"] == len(result.time_s)
    with pytest.raises(OverwriteError):
        save_rrd(result, path)
    with pytest.raises(ValueError, match="expected"):
        save_rrd(result, tmp_path / "bad.rrd", extra={"x/y": (band[:-1], "short", (0, 0, 0))})
    assert not (tmp_path / "bad.rrd").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["run.rrd"]   # no temporary files left behind


def test_recording_carries_one_plot_per_group(result, tmp_path):
    """The blueprint in the file: one time-series view per group, extra groups included."""
    band = np.asarray(result.dT_est_K)
    path = save_rrd(result, tmp_path / "run.rrd", extra={"temperature/upper": (band, "upper", (1, 2, 3)),
                                                         "kalman/gain": (band, "gain", (4, 5, 6))})
    assert read_rrd_views(path) == {"angle": "TimeSeries", "temperature": "TimeSeries", "input": "TimeSeries",
                                    "sensor": "TimeSeries", "kalman": "TimeSeries"}
    assert groups_of(["/sensor/r", "angle/x", "zeta/q", "input/v"]) == ["angle", "input", "sensor", "zeta"]

"""The committed data are what the generator makes; the schema is read back faithfully."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tpf.data.schema import COLUMNS, RIG_KEYS, read_directory, read_rig_json, trial_filename
from tpf.errors import OverwriteError
from tpf.experiments import TABLE_I_VOLTAGES, generate_identification_data, trial_seed


def test_regenerating_reproduces_the_committed_files(tmp_path, data_dir):
    seed = json.loads((data_dir / "rig.json").read_text())["seed"]
    written = generate_identification_data(tmp_path, seed=seed)
    assert len(written) == 16
    for path in written:
        assert path.read_bytes() == (data_dir / path.name).read_bytes(), path.name


def test_committed_directory_follows_the_schema(data_dir):
    data = read_directory(data_dir)
    assert data.voltages() == list(TABLE_I_VOLTAGES)
    assert len(data.trials) == 15
    assert {t.trial for t in data.trials} == {1, 2, 3}
    for t in data.trials:
        assert len(t) == 7001
        assert np.allclose(np.diff(t.time_s), data.rig.sample_period_s)
    raw = json.loads((data_dir / "rig.json").read_text())
    assert set(RIG_KEYS) <= set(raw)
    assert raw["simulated"] is True
    header = (data_dir / trial_filename(4.0, 1)).read_text().splitlines()[0]
    assert header.split(",") == list(COLUMNS)


def test_trials_differ_by_noise_only(data_dir):
    data = read_directory(data_dir)
    t1, t2 = (next(t for t in data.trials if t.v_ref == 3.0 and t.trial == n) for n in (1, 2))
    assert not np.array_equal(t1.v_out_V, t2.v_out_V)
    assert np.array_equal(t1.v_in_V, t2.v_in_V)
    assert np.abs(t1.angle_deg - t2.angle_deg).max() < 0.5
    assert len({trial_seed(0, v, n) for v in TABLE_I_VOLTAGES for n in (1, 2, 3)}) == 15


def test_generate_refuses_to_overwrite(tmp_path):
    generate_identification_data(tmp_path, seed=1, voltages=(1.8,), trials=1)
    before = (tmp_path / "rig.json").read_text()
    with pytest.raises(OverwriteError, match="already exists"):
        generate_identification_data(tmp_path, seed=2, voltages=(1.8,), trials=1)
    assert (tmp_path / "rig.json").read_text() == before
    generate_identification_data(tmp_path, seed=2, voltages=(1.8,), trials=1, force=True)
    assert read_rig_json(tmp_path / "rig.json").extra["seed"] == 2

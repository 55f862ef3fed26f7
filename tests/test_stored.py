"""The book's stored studies (book/data/stored): the codec, the input check, and each study recomputed (in part).

Every stored study has a test here that recomputes it, or a representative part of it, from the library and
compares with the stored file: a change to the library that moves a stored number fails here, and
``python -m tpfbook stored NAME --force`` remakes the file.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

import tpf
from tpf.control import design_kalman
from tpf.errors import DataError, MissingFileError, OverwriteError
from tpfbook import designs, stored
from tpfbook.recompute import STUDIES


def test_every_registered_study_is_stored():
    for name in STUDIES:
        raw = json.loads(stored.stored_path(name).read_text())
        assert raw["study"] == name and raw["command"] == stored.command_for(name) and raw["simulated"]


def test_the_codec_round_trips_dataclasses_arrays_and_tuples():
    value = {"design": tpf.ThermalModel(0.99, 0.002, 0.013, -0.19, 0.016), "a": np.arange(3.0),
             "t": (1, "x", [np.int64(2), None]), "nan": math.nan}
    back = stored.decode(json.loads(json.dumps(stored.encode(value))), types=(tpf.ThermalModel,))
    assert back["design"] == value["design"] and back["t"] == (1, "x", [2, None])
    assert back["a"].dtype == np.float64 and np.array_equal(back["a"], value["a"]) and math.isnan(back["nan"])


def test_a_stored_type_the_loader_does_not_allow_is_refused():
    raw = stored.encode(tpf.ThermalModel(0.99, 0.002, 0.013, -0.19, 0.016))
    with pytest.raises(DataError, match="ThermalModel"):
        stored.decode(raw, types=())


def test_loading_checks_the_inputs_and_names_the_command(identified, monkeypatch, tmp_path):
    monkeypatch.setattr(stored, "STORED_DIR", tmp_path)
    with pytest.raises(MissingFileError, match="python -m tpfbook stored kalman-design --force"):
        designs.kalman_design(identified)
    inputs = stored.identification_inputs(identified)
    stored.save("kalman-design", 1.0, inputs)
    with pytest.raises(OverwriteError):
        stored.save("kalman-design", 2.0, inputs)
    assert stored.load("kalman-design", inputs) == 1.0
    nudged = dict(inputs, b=[b * (1 + 1e-9) for b in inputs["b"]])      # far below the tolerance: the same
    assert stored.load("kalman-design", nudged) == 1.0
    other = dict(inputs, b=[b * (1 + 1e-4) for b in inputs["b"]])       # another identification
    with pytest.raises(stored.StaleResultError, match="b differ"):
        stored.load("kalman-design", other)


def test_a_damaged_stored_file_is_a_clear_error(monkeypatch, tmp_path):
    monkeypatch.setattr(stored, "STORED_DIR", tmp_path)
    stored.stored_path("x").write_text("{not json")
    with pytest.raises(DataError, match="not a stored result"):
        stored.load("x", {})


def test_the_stored_kalman_design_is_the_one_design_kalman_makes(identified):
    fresh = design_kalman(identified)
    kept = designs.kalman_design(identified)

    def numbers(obj):
        return np.array([v for v in _flatten(dataclasses.asdict(obj))])

    # the two-node fit rounds differently across machines far below 1e-6; the fibre's process noise is a
    # bisection on the median of a replayed filter, and moved by 3.3e-6 relative with NumPy's AVX-512
    # kernels switched off (make test-no-avx512): it is held to 1e-4, thirty times that
    q_kept, q_fresh = kept.q_fibre_K2, fresh.q_fibre_K2
    np.testing.assert_allclose(numbers(dataclasses.replace(kept, q_fibre_K2=0.0)),
                               numbers(dataclasses.replace(fresh, q_fibre_K2=0.0)), rtol=1e-6, atol=0.0)
    assert q_kept == pytest.approx(q_fresh, rel=1e-4, abs=0.0)


def _flatten(d):
    for v in d.values():
        if isinstance(v, dict):
            yield from _flatten(v)
        else:
            yield float(v)

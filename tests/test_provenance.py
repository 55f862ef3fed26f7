"""An identification carries its records, and every controller takes its models from it.

Nothing falls back to the shipped records when the user gave their own: a Kalman design follows the
records of the IdentificationResult (here recorded on a virtual rig with other RigParams), and bare models
that lack something raise a ProvenanceError saying what to pass.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from scipy import signal

import tpf
from tpf.cli import main
from tpf.control.factory import build_controller
from tpf.control.kalman import design_kalman, make_kalman_controller
from tpfbook import designs
from tpf.identify import identify_two_node
from tpf.two_node import TwoNodeModel
from tpf.errors import FitError, ProvenanceError
from tpf.experiments import generate_identification_data
from tpf.control.factory import predictive_angle_model
from tpf.params import RigParams
from tpf.rig.virtual import VirtualRig

#: Another rig: a slower chamber fan (the fibre's convective loss, and with it the two-node model, change).
OTHER = replace(RigParams(), chamber_air_speed_m_per_s=0.15)


@pytest.fixture(scope="module")
def other(tmp_path_factory):
    directory = tmp_path_factory.mktemp("other-rig")
    generate_identification_data(directory, seed=3, params=OTHER)
    return directory, tpf.identify(directory)


def test_identification_knows_its_records(other, identified, data_dir):
    directory, ident = other
    assert ident.directory == directory and ident.data.rig == tpf.read_directory(directory).rig
    assert identified.directory == data_dir
    assert ident.to_json()["directory"] == str(directory)
    # the predictive controllers' angle model is chosen from these records, and kept with them
    model = predictive_angle_model(ident)
    assert model is ident.memo["angle_selection"].model and model == ident.memo["angle_selection"].models[
        ident.memo["angle_selection"].choice]
    assert replace(ident).memo == {}  # a copy never inherits designs made for another


def test_kalman_design_follows_the_identifications_records(other, identified):
    _, ident = other
    # the shipped records' design: its stored copy, which tests/test_stored.py holds equal to design_kalman(identified)
    mine, shipped = design_kalman(ident), designs.kalman_design(identified)
    assert design_kalman(ident) is mine  # made once per identification
    # the slower fan shows in the two-node model fitted to these records
    assert not math.isclose(mine.two_node.G_w_W_per_K, shipped.two_node.G_w_W_per_K, rel_tol=0.05)
    assert build_controller("kalman", ident, VirtualRig(OTHER, seed=2, camera=False)).estimator.design is mine

    def run(controller, rig):
        return tpf.tracking_run(controller, 0.06, rig=rig, periods=1, scored_periods=1)

    rig = VirtualRig(OTHER, seed=2, camera=False)
    via_ident = tpf.tracking_run("kalman", 0.06, ident, rig=rig, periods=1, scored_periods=1)
    rig = VirtualRig(OTHER, seed=2, camera=False)
    right = run(make_kalman_controller(ident.thermal, ident.angle, rig, design=mine), rig)
    rig = VirtualRig(OTHER, seed=2, camera=False)
    wrong = run(make_kalman_controller(ident.thermal, ident.angle, rig, design=shipped), rig)
    np.testing.assert_allclose(via_ident.dT_est_K, right.dT_est_K, rtol=0, atol=1e-9)
    assert np.max(np.abs(via_ident.dT_est_K - wrong.dT_est_K)) > 0.05  # measured: about 1 K


def test_bare_models_never_fall_back_to_the_shipped_records(identified):
    rig = VirtualRig(seed=1, camera=False)
    with pytest.raises(ProvenanceError, match="design="):
        build_controller("kalman", identified.thermal, identified.angle, rig)
    with pytest.raises(ProvenanceError, match="design="):
        tpf.tracking_run("kalman", 0.06, identified.thermal, identified.angle)
    with pytest.raises(ProvenanceError, match="source="):
        design_kalman(identified.thermal)
    with pytest.raises(ProvenanceError, match=r"tpf\.identify\(directory\)"):
        design_kalman(replace(identified, data=None))
    # the explicit form stays what it was where it is unambiguous
    a = tpf.tracking_run("proposed", 0.06, identified, periods=1, scored_periods=1)
    b = tpf.tracking_run("proposed", 0.06, identified.thermal, identified.angle, periods=1, scored_periods=1)
    assert a.rms() == b.rms()
    with pytest.raises(tpf.TPFError, match="not both"):
        tpf.tracking_run("proposed", 0.06, identified, identified.angle)


def test_cli_takes_every_model_from_data(other, capsys):
    directory, ident = other
    assert main(["track", "--controller", "mpc", "--frequency", "0.06", "--periods", "1", "--data", str(directory),
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    expected = tpf.tracking_run("mpc", 0.06, ident, periods=1, scored_periods=1).rms()
    assert out["rms_deg"] == pytest.approx(expected, abs=1e-9)


@pytest.mark.parametrize("corruption", ["flipped", "flat"])
def test_records_the_two_node_model_cannot_fit(identified, corruption):
    """A bridge signal that falls as the fibre heats, or never moves: a FitError, and the Kalman controller refuses."""
    data = identified.data.select([1])

    def corrupt(t):
        v = t.v_out_V
        return replace(t, v_out_V=2.0 * v[0] - v if corruption == "flipped" else np.full_like(v, np.median(v)))

    bad = replace(data, trials=tuple(corrupt(t) for t in data.trials))
    with pytest.raises(FitError, match="two-node model of the Kalman filter cannot be fitted"):
        identify_two_node(bad)
    with pytest.raises(FitError, match="use the proposed controller"):
        build_controller("kalman", replace(identified, data=bad), VirtualRig(seed=1, camera=False))


def test_two_node_discretisation_is_exact_and_total():
    m = TwoNodeModel(0.011, 0.007, 0.027, 0.0044, 0.01)
    a, b = m.discrete()
    ac, bc = m.continuous()
    ad, bd, *_ = signal.cont2discrete((ac, bc[:, None], np.eye(2), np.zeros((2, 1))), 0.01, method="zoh")
    np.testing.assert_allclose(a, ad, rtol=1e-10)
    np.testing.assert_allclose(b, bd[:, 0], rtol=1e-10)
    # a contact far faster than the sample (the eigenvector form went singular on such fits): still finite
    a, b = TwoNodeModel(0.011, 0.007, 1e6, 0.0044, 0.01).discrete()
    assert np.isfinite(a).all() and np.isfinite(b).all()

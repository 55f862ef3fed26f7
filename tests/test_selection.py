"""The angle model's structure chosen from records (tpf.selection), and the predictive controllers on it."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

import tpf
import tpf.params
import tpf.rig.structures
import tpf.rig.virtual
import tpf.selection
from tpf.control.factory import build_controller, predictive_angle_model
from tpf.control.preview import PreviewInverse, SinusoidReference
from tpf.errors import DataError, ParameterError
from tpf.models import AngleDynamics, simulate_angle
from tpf.params import AngleModel
from tpf.rig.structures import variant_params
from tpf.rig.virtual import VirtualRig
from tpf.selection import CANDIDATES, select_angle_model
from tpfbook.identification import identify_angle_softening, selection_table

DT = 0.01
BASE = dict(c=7.0e-7, b=4.6e-5, k_s=1.036e-4)
MODELS = {
    "eq1": AngleModel(**BASE),
    "softening": AngleModel(**BASE, softening_per_K=0.002),
    "quadratic": AngleModel(**BASE, quadratic_per_K=0.004),
    "slow": AngleModel(**BASE, slow_gain_rad_per_K=1.5e-3, slow_time_s=25.0),
    "all": AngleModel(**BASE, softening_per_K=0.001, quadratic_per_K=0.002, slow_gain_rad_per_K=1e-3,
                      slow_time_s=25.0),
}


def _rise(n=3000, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    return 30.0 + 25.0 * np.sin(2 * np.pi * 0.05 * t) + rng.normal(0.0, 0.5, n)


@pytest.mark.parametrize("name", list(MODELS))
def test_dynamics_step_is_the_simulated_model(name):
    model, dT = MODELS[name], _rise()
    dyn = AngleDynamics(model, DT)
    state, out = dyn.initial_state(), []
    for d in dT:
        state = dyn.step(state, d)
        out.append(sum(state))
    np.testing.assert_allclose(out, np.degrees(simulate_angle(model, dT, DT)), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("name", ["slow", "quadratic", "all"])
def test_dynamics_prediction_is_its_linearisation(name):
    """``predict`` gives the model along the plan exactly, and to first order about it (a Gauss-Newton step:
    the error shrinks four times when the step halves; exactly for the linear slow-mode model)."""
    model = MODELS[name]
    dyn = AngleDynamics(model, DT)
    n, M = 400, 8
    S = np.kron(np.eye(M), np.ones((n // M, 1))) * 2.0  # each input lifts its block's rise by 2 K per unit
    state = (1.5, 0.3)
    warm = np.full(M, 10.0)
    theta_bar, G = dyn.predict(state, S @ warm, S)

    def sim(u):
        s, out = state, []
        for d in S @ u:
            s = dyn.step(s, d)
            out.append(sum(s))
        return np.asarray(out)

    np.testing.assert_allclose(theta_bar, sim(warm), rtol=1e-10)
    step = np.random.default_rng(1).uniform(-3.0, 3.0, M)
    e1 = np.max(np.abs(theta_bar + G @ step - sim(warm + step)))
    e2 = np.max(np.abs(theta_bar + G @ (0.5 * step) - sim(warm + 0.5 * step)))
    if name == "slow":
        assert e1 < 1e-9
    else:
        assert 1e-8 < e1 and 3.5 < e1 / e2 < 4.5


@pytest.mark.parametrize("name", ["softening", "slow", "all"])
def test_preview_inverse_holds_the_model_on_the_trajectory(name):
    """The model driven by the preview's rise (no lead) follows the trajectory to the discretisation error,
    a hundred times closer than the model driven by eq. (1)'s inverse."""
    model = MODELS[name]
    ref = SinusoidReference(0.06)
    t = np.arange(int(60.0 / DT)) * DT
    inv = PreviewInverse(model, DT, lead_s=0.0)
    inv.set_reference(ref)
    inv.reset()
    dT = np.array([inv.step(0.0) for _ in t])
    np.testing.assert_allclose(dT, inv.desired_rise_K(t), rtol=1e-12, atol=1e-12)
    err = np.degrees(simulate_angle(model, dT, DT)) - ref.angle_deg(t)
    plain = PreviewInverse(model.eq1_part(), DT, lead_s=0.0)
    plain.set_reference(ref)
    err_eq1 = np.degrees(simulate_angle(model, plain.desired_rise_K(t), DT)) - ref.angle_deg(t)
    assert np.max(np.abs(err)) < 0.02
    assert np.max(np.abs(err)) < 0.01 * np.max(np.abs(err_eq1))


@pytest.mark.parametrize("kind", ["preview", "mpc"])
def test_predictive_controllers_run_on_every_structure(kind, identified):
    for model in (MODELS["slow"], MODELS["all"]):
        angle = model.replace(c=identified.angle.c, b=identified.angle.b, k_s=identified.angle.k_s)
        rig = VirtualRig(variant_params("creep"), seed=4, camera=False)
        res = tpf.tracking_run(build_controller(kind, identified.thermal, angle, rig), 0.06, rig=rig, seed=4)
        assert np.isfinite(res.rms()) and res.v_in_V.max() <= 4.0 + 1e-12


# --------------------------------------------------------------------------- the selection
@pytest.fixture(scope="module")
def torque_records(tmp_path_factory):
    """Records of the 'torque' rig: one trial per voltage (the selection's cost is in its fits)."""
    d = tmp_path_factory.mktemp("torque")
    tpf.generate_identification_data(d, seed=3, params=variant_params("torque"), trials=1)
    return d


SMALL = ("eq1", "softening", "quadratic")


def test_selection_takes_records_only():
    params = list(inspect.signature(select_angle_model).parameters)
    assert params == ["source", "candidates"]


def test_selection_chooses_what_the_records_support(torque_records):
    """The torque grows with the rise on this rig: a quadratic torque validates best, eq. (1) far worse."""
    sel = select_angle_model(torque_records, candidates=SMALL)
    assert sel.choice == "quadratic"
    assert sel.validation_rmse_deg["eq1"] > 3 * sel.validation_rmse_deg["quadratic"]
    assert set(sel.per_voltage_rmse_deg["eq1"]) == set(sel.voltages) and len(sel.voltages) == 5
    assert "quadratic" in selection_table(sel) and sel.to_json()["choice"] == "quadratic"
    assert sel.model == sel.models["quadratic"]


def test_selection_never_reads_a_rig(torque_records, monkeypatch):
    """With every rig constructor poisoned and the model's scale changed, the selection is the same."""
    before = select_angle_model(torque_records, candidates=SMALL)

    def poisoned(*args, **kwargs):
        raise AssertionError("the selection read a rig")

    monkeypatch.setattr(tpf.rig.virtual.VirtualRig, "__init__", poisoned)
    monkeypatch.setattr(tpf.params.RigParams, "__post_init__", poisoned)
    monkeypatch.setattr(tpf.params.RigStructure, "__post_init__", poisoned)
    monkeypatch.setattr(tpf.rig.structures, "variant_params", poisoned)
    scale = tpf.selection.nominal_pair_stiffness()
    monkeypatch.setattr(tpf.selection, "nominal_pair_stiffness", lambda: 3.0 * scale)
    after = select_angle_model(torque_records, candidates=SMALL)
    assert after.choice == before.choice
    for n in SMALL:
        assert after.validation_rmse_deg[n] == pytest.approx(before.validation_rmse_deg[n], rel=1e-6)
    assert after.model.k_s == pytest.approx(3.0 * before.model.k_s)


def test_selection_refuses_bad_requests(torque_records, tmp_path):
    with pytest.raises(ParameterError, match="candidates"):
        select_angle_model(torque_records, candidates=("eq1", "cubic"))
    d = tmp_path / "two"
    tpf.generate_identification_data(d, seed=3, voltages=(3.0, 4.0), trials=1)
    with pytest.raises(DataError, match="three voltages"):
        select_angle_model(d)
    assert CANDIDATES[0] == "eq1"


def test_on_the_shipped_records_the_selection_is_the_softening_fit(data_dir, identified):
    """On the calibrated rig's records the selection keeps eq. (1) with the softening spring: the model the
    predictive controllers had before, bit for bit (so the sweep is unchanged)."""
    sel = select_angle_model(data_dir)
    assert sel.choice == "softening"
    assert predictive_angle_model(identified.angle, data_dir) == identify_angle_softening(data_dir)

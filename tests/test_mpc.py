"""Tests of tpf.control.mpc: the receding-horizon controller on eqs. (7) and (1) (issue 13)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from tpf.analysis.faults import default_scenarios, run_suite
from tpf.control.factory import CONTROLLERS, build_controller
from tpf.control.interface import FAULT_READING
from tpf.control.mpc import MPCController
from tpf.control.preview import SinusoidReference
from tpf.errors import ParameterError
from tpf.loop import run, tracking_run
from tpf.params import COPPER_TCR_PER_K
from tpf.rig.virtual import VirtualRig
from tpf.analysis.reproducibility import TOLERANCES
from tpf.analysis.robustness import MC_PREDICTIVE_PATH, load_monte_carlo, predictive_monte_carlo


@pytest.fixture()
def mpc(identified):
    rig = VirtualRig(seed=2, camera=False)
    return build_controller("mpc", identified.thermal, identified.angle, rig, horizon_s=1.0), rig


def test_prediction_is_the_linearised_model_simulated(mpc, identified):
    """free + G u equals a step-by-step simulation of the affine model the QP plans with."""
    ctrl, rig = mpc
    ctrl.set_reference(SinusoidReference(0.06))
    ctrl.reset(rig.reset())
    ctrl._theta = 1.5
    dT0, dR, R, u0 = 20.0, 0.06, 0.84, 2.0
    free, G = ctrl._predict_matrices(dT0, dR, R, u0)
    rng = np.random.default_rng(0)
    u_blocks = rng.uniform(0.01, 9.0, ctrl.M)
    th = identified.thermal
    s2 = ((R + rig.bridge.R2_ohm) / rig.bridge.R2_ohm) ** 2
    kappa = COPPER_TCR_PER_K * (R - dR)
    a = th.b1 + kappa * (th.b2 + 2 * th.b4 * dR + th.b5 * u0 / s2)
    h = (th.b3 + th.b5 * dR) / s2
    c0 = th.b1 * dT0 + th.b2 * dR + th.b4 * dR**2 + (th.b3 + th.b5 * dR) * u0 / s2 - a * dT0 - h * u0
    u = np.repeat(u_blocks, ctrl.L)
    dT, theta, thetas = dT0, 1.5, []
    for uj in u:
        dT = a * dT + c0 + h * uj
        theta = ctrl._p * theta + (1 - ctrl._p) * ctrl._g * dT
        thetas.append(theta)
    assert np.allclose(free + G @ u_blocks, np.asarray(thetas)[ctrl._rows], rtol=1e-9, atol=1e-9)


def test_bad_choices_are_refused(identified):
    rig = VirtualRig(seed=1, camera=False)
    for kw in ({"resolve_every": 0}, {"horizon_s": 0.05}, {"move_weight": -1.0}, {"max_rise_K": 0.0}):
        with pytest.raises(ParameterError):
            build_controller("mpc", identified.thermal, identified.angle, rig, **kw)
    with pytest.raises(ParameterError, match="trajectory in advance"):
        build_controller("mpc", identified.thermal, identified.angle, rig).reset(rig.reset())


def test_mpc_tracks_within_the_limits_and_beats_the_proposed_controller(identified):
    assert "mpc" in CONTROLLERS
    th, an = identified.thermal, identified.angle
    rig = VirtualRig(seed=3, camera=False)
    ctrl = build_controller("mpc", th, an, rig)
    res = tracking_run(ctrl, 0.06, rig=rig, seed=3)
    pr = tracking_run("proposed", 0.06, th, an, seed=3)
    assert res.controller == "mpc" and ctrl.solve_failures == 0 and ctrl.solve_count > 900
    assert res.rms() < 0.5 * pr.rms()
    assert res.v_in_V.max() <= res.v_max_V + 1e-12 and res.v_in_V.min() >= 0.1 - 1e-12
    assert res.max_fibre_temperature_C < 140.0


def test_lost_reading_commands_v_min(identified):
    th, an = identified.thermal, identified.angle
    rig = VirtualRig(seed=4, camera=False)
    ctrl = build_controller("mpc", th, an, rig)
    ctrl.set_reference(SinusoidReference(0.06))
    ctrl.reset(rig.reset())
    reading = rig.reset()
    for _ in range(1200):  # to t = 12 s, before the first peak
        v, _ = ctrl.command(reading, 0.0)
        reading = rig.step(v, 0.0)
    assert v > 0.1  # running (trajectory has started)
    v, _ = ctrl.command(reading._replace(v_out=float("nan")), 0.0)
    assert v == ctrl.config.v_min_V and ctrl.fault == FAULT_READING


def test_predictive_controllers_pass_fault_scenarios(identified):
    chosen = [sc for sc in default_scenarios() if sc.name in ("reading_lost", "da_saturated")]
    report = run_suite(identified.thermal, identified.angle, scenarios=chosen, controllers=("preview", "mpc"))
    assert report.passed


def test_stored_predictive_monte_carlo_recomputes(identified, data_dir):
    """tpf/data/robustness holds preview and MPC on the 200 Monte Carlo rigs at 0.06 Hz; recompute two rigs.

    To the measured closed-loop tolerance (tpf.analysis.reproducibility): the stored file may come from
    another machine, where SIMD and BLAS rounding send the loops down other, equally good paths.
    """

    stored = load_monte_carlo(MC_PREDICTIVE_PATH)
    assert stored.n_rigs == 200 and stored.frequencies == (0.06,)
    fresh = predictive_monte_carlo(identified.thermal, identified.angle, data_dir=data_dir, extras_n_rigs=2,
                                   workers=1)
    assert np.array_equal(fresh.factors, stored.factors) and np.array_equal(fresh.seeds, stored.seeds)
    for name in ("preview", "mpc"):
        assert np.isfinite(stored.rms_deg[name]).all()
        np.testing.assert_allclose(fresh.rms_deg[name][:2], stored.rms_deg[name][:2], rtol=0, atol=TOLERANCES["rms_deg"].value)
        np.testing.assert_allclose(fresh.nominal_rms_deg[name], stored.nominal_rms_deg[name], rtol=0, atol=TOLERANCES["rms_deg"].value)

"""Tests of tpf.control.mpc: the receding-horizon controller on eqs. (7) and (1) (issue 13)."""

from __future__ import annotations

import numpy as np
import pytest

from tpfbook.faults import default_scenarios, run_suite
from tpfbook.sweep import resolve_controllers
from tpf.control.factory import (CONTROLLERS, PREDICTIVE_CONTROLLERS, angle_model_for, build_controller,
                                predictive_angle_model)
from tpf.control.interface import FAULT_READING
from tpf.control.mpc import _block_lengths
from tpf.control.preview import SinusoidReference
from tpf.errors import ParameterError, ProvenanceError
from tpf.loop import tracking_run
from tpf.models import simulate_angle
from tpf.params import COPPER_TCR_PER_K, RigParams
from tpf.rig.virtual import VirtualRig
from tpfbook.reproducibility import TOLERANCES
from tpfbook import montecarlo
from tpfbook.montecarlo import (MC_PREDICTIVE_PATH, REIDENTIFIED_MPC, identified_on_rig, load_monte_carlo,
                                    predictive_monte_carlo)


@pytest.fixture(scope="module")
def identified_once():
    """:func:`tpfbook.montecarlo.identified_on_rig`'s identification, computed once per rig in this module.

    The re-identification on the calibrated rig is made by the test of ``identified_on_rig`` and again by
    the stored predictive Monte Carlo's nominal run: the same records (the Table I protocol, seed 0, on
    the same parameters), so the same identification. The first call per (seed, parameters) records
    and identifies as before; a later one returns that result (the controller is still built anew).
    Returns the number of identifications actually computed.
    """
    real_generate, real_identify = montecarlo.generate_identification_data, montecarlo.identify
    made, pending, computed = {}, {}, []

    def generate(directory, *args, **kwargs):
        key = repr((args, sorted(kwargs.items())))
        pending[str(directory)] = key
        if key not in made:
            return real_generate(directory, *args, **kwargs)
        return None   # the records are not read again: identify returns the result they gave

    def identify(directory, *args, **kwargs):
        key = pending.pop(str(directory), None)
        if key is None or args or kwargs:
            return real_identify(directory, *args, **kwargs)
        if key not in made:
            made[key] = real_identify(directory)
            computed.append(key)
        return made[key]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(montecarlo, "generate_identification_data", generate)
        mp.setattr(montecarlo, "identify", identify)
        yield computed


def _simulate_plan(ctrl, thermal, bridge, model, dT0, dR, R, u0, u_blocks, theta0_deg):
    """The model the QP plans with, stepped sample by sample: eq. (7) linearised, then eq. (1) as identified."""
    s2 = ((R + bridge.R2_ohm) / bridge.R2_ohm) ** 2
    kappa = COPPER_TCR_PER_K * (R - dR)
    th = thermal
    a = th.b1 + kappa * (th.b2 + 2 * th.b4 * dR + th.b5 * u0 / s2)
    h = (th.b3 + th.b5 * dR) / s2
    c0 = th.b1 * dT0 + th.b2 * dR + th.b4 * dR**2 + (th.b3 + th.b5 * dR) * u0 / s2 - a * dT0 - h * u0
    dT, rises = dT0, []
    for uj in np.repeat(u_blocks, ctrl._lengths):
        dT = a * dT + c0 + h * uj
        rises.append(dT)
    theta = np.degrees(simulate_angle(model, np.asarray(rises), ctrl.config.dt_s, np.radians(theta0_deg)))
    return theta[ctrl._rows]


@pytest.mark.parametrize("softening", [False, True])
def test_prediction_is_the_model_simulated(identified, softening):
    """free + G u is the planning model stepped by hand: exactly for the paper's eq. (1), and to first
    order about the warm-start plan (a Gauss-Newton step: the error shrinks 4 x when the step halves)
    for the softening spring."""
    model = identified.angle_softening if softening else identified.angle
    rig = VirtualRig(seed=2, camera=False)
    ctrl = build_controller("mpc", identified.thermal, model, rig, horizon_s=1.0)
    ctrl.set_reference(SinusoidReference(0.06))
    ctrl.reset(rig.reset())
    ctrl._theta = (1.5, 0.0)  # the angle model's state: eq. (1)'s angle, no slow mode
    dT0, dR, R, u0 = 20.0, 0.06, 0.84, 2.0
    rng = np.random.default_rng(0)
    warm = rng.uniform(0.01, 9.0, ctrl.M)
    free, G = ctrl._predict_matrices(dT0, dR, R, u0, warm)

    def error(u):
        sim = _simulate_plan(ctrl, identified.thermal, rig.bridge, model, dT0, dR, R, u0, u, 1.5)
        return np.max(np.abs(free + G @ u - sim))

    assert error(warm) < 1e-9
    step = rng.uniform(-2.0, 2.0, ctrl.M)
    if not softening:
        assert error(warm + step) < 1e-9
    else:
        e1, e2 = error(warm + step), error(warm + 0.5 * step)
        assert 1e-6 < e1 < 0.05 and 3.5 < e1 / e2 < 4.5


def test_bad_choices_are_refused(identified):
    rig = VirtualRig(seed=1, camera=False)
    for kw in ({"resolve_every": 0}, {"horizon_s": 0.05}, {"move_weight": -1.0}, {"max_rise_K": 0.0},
               {"coarse_every": 0}, {"coarse_every": 2.5}, {"fine_s": -1.0}, {"fine_s": float("nan")}):
        with pytest.raises(ParameterError):
            build_controller("mpc", identified.thermal, identified.angle, rig, **kw)
    with pytest.raises(ParameterError, match="trajectory in advance"):
        build_controller("mpc", identified.thermal, identified.angle, rig).reset(rig.reset())


def test_move_blocking_covers_the_horizon():
    """Blocks of resolve_every over fine_s, then of coarse_every; they add up to the horizon."""
    lengths = _block_lengths(500, 5, 100, 25)
    assert lengths.sum() == 500 and list(lengths[:20]) == [5] * 20 and set(lengths[20:]) == {25}
    assert _block_lengths(300, 5, 300, 25).tolist() == [5] * 60  # fine over the whole horizon: uniform
    assert _block_lengths(503, 5, 100, 25).sum() == 505  # rounded up to whole decisions
    assert len(_block_lengths(3, 5, 0, 25)) == 2  # never fewer than two blocks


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
    report = run_suite(identified.thermal, identified.angle, scenarios=chosen, controllers=("preview", "mpc"),
                       predictive_angle=identified.angle_softening)
    assert report.passed


def test_stored_predictive_monte_carlo_recomputes(identified, data_dir, identified_once):
    """book/data/robustness holds preview and MPC on the 200 Monte Carlo rigs at 0.06 Hz; recompute two rigs.

    To the measured closed-loop tolerance (tpfbook.reproducibility): the stored file may come from
    another machine, where SIMD and BLAS rounding send the loops down other, equally good paths.
    """

    stored = load_monte_carlo(MC_PREDICTIVE_PATH)
    assert stored.n_rigs == 200 and stored.frequencies == (0.06,)
    fresh = predictive_monte_carlo(identified.thermal, identified.angle, data_dir=data_dir, extras_n_rigs=2,
                                   workers=1)
    assert np.array_equal(fresh.factors, stored.factors) and np.array_equal(fresh.seeds, stored.seeds)
    for name in ("preview", "mpc", REIDENTIFIED_MPC):
        assert np.isfinite(stored.rms_deg[name]).all()
        np.testing.assert_allclose(fresh.rms_deg[name][:2], stored.rms_deg[name][:2], rtol=0, atol=TOLERANCES["rms_deg"].value)
        np.testing.assert_allclose(fresh.nominal_rms_deg[name], stored.nominal_rms_deg[name], rtol=0, atol=TOLERANCES["rms_deg"].value)


def test_predictive_controllers_are_built_on_the_softening_model(identified):
    """angle_model_for gives preview and MPC eq. (1) with the softening spring, every other controller the paper's
    eq. (1); the sweep's factories and the fault suite do the same; eq. (4)'s controllers refuse a softening model."""
    soft = identified.angle_softening
    for kind in PREDICTIVE_CONTROLLERS:   # chosen from the records: on the shipped ones, the softening fit
        assert angle_model_for(kind, identified) == soft
    for kind in ("feedback", "proposed", "kalman", "antagonistic"):
        assert angle_model_for(kind, identified) is identified.angle
    rig = VirtualRig(seed=1, camera=False)
    with pytest.raises(ParameterError, match=r"eq\. \(4\)"):
        build_controller("proposed", identified.thermal, soft, rig)
    assert build_controller("preview", identified.thermal, soft, rig).angle is soft
    with pytest.raises(ProvenanceError, match="records"):  # bare eq. (1): no records to fit the softening to
        resolve_controllers(["proposed", "preview", "mpc"], identified.thermal, identified.angle)
    specs, factories = resolve_controllers(["proposed", "preview", "mpc"], identified)
    assert specs["proposed"].angle is identified.angle
    for kind in PREDICTIVE_CONTROLLERS:
        built = factories[kind](identified.thermal, identified.angle, VirtualRig(seed=1, camera=False))
        assert built.angle == soft
    assert predictive_angle_model(soft) is soft
    assert predictive_angle_model(identified) is identified.memo["angle_selection"].model
    with pytest.raises(ProvenanceError):
        predictive_angle_model(identified.angle)


def test_identified_on_rig_reidentifies_the_rig_it_is_given(identified, identified_once):
    """On the calibrated rig the protocol reproduces the shipped records (seed 0), so the models agree to the
    identification tolerance; on a drifted rig they follow the drift of the angle gain."""
    tol = TOLERANCES["identification"].value
    ctrl = identified_on_rig("mpc", None, None, VirtualRig(seed=1, camera=False))
    soft = identified.angle_softening
    assert ctrl.angle.c == pytest.approx(soft.c, rel=tol) and ctrl.angle.b == pytest.approx(soft.b, rel=tol)
    assert ctrl.thermal.b3 == pytest.approx(identified.thermal.b3, rel=tol)
    stiff = RigParams().replace(active=RigParams().active.replace(
        torque_coefficient_Nm_per_K=1.15 * RigParams().active.torque_coefficient_Nm_per_K))
    drifted = identified_on_rig("mpc", None, None, VirtualRig(stiff, seed=1, camera=False))
    assert drifted.angle.gain_rad_per_K / soft.gain_rad_per_K == pytest.approx(1.15, rel=0.02)


def test_importing_the_mpc_does_not_import_casadi():
    """CasADi is imported when an MPC is built, not by ``import tpf.control.mpc`` (light import)."""
    import subprocess
    import sys

    code = "import sys, tpf.control.mpc, tpf.rig.casadi; print('casadi' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False", out.stderr

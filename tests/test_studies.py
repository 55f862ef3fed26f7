"""Tests of tpfbook.studies: the computations behind the book's chapters 4 to 6.

Expected values are derived by hand or by an independent route (an analytic
formula, another library function), never copied from a run. Models come from
the rig's physics (:func:`tpfbook.studies.physical_thermal_model`), not from the
data directory, so these tests stay fast and independent of the data.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from tpfbook import studies as S
from tpfbook.calibrate import DEFAULT_GRID, PAPER_FEEDBACK_RMS, CalibrationPoint
from tpf.errors import ParameterError
from tpf.experiments import desired_angle_deg
from tpf.identify import FitQuality, IdentificationResult, PreparedTrial
from tpf.loop import tracking_run
from tpf.models import power_partials, simulate_thermal, thermal_model_from_physics
from tpf.params import AngleModel, Bridge, FibreParams, RigParams, ThermalModel


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def physics_models():
    """One-node thermal model of the rig's physics and an angle model from its mechanics."""
    thermal, _, _ = S.physical_thermal_model()
    return thermal, S.rig_angle_model()


def _synthetic_trial(model: ThermalModel, name: str, v2: float, n: int = 1500, dt: float = 0.01,
                     seed: int = 0) -> PreparedTrial:
    """A step trial made by eq. (7) itself: dV2 steps up and down; dR follows the temperature."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    dV2 = np.where((t > 1.0) & (t < 0.6 * t[-1]), v2, 0.0)
    # dR a noisy copper thermometer of a first-order temperature (not eq. 7's own output)
    lag = np.zeros(n)
    for k in range(1, n):
        lag[k] = 0.996 * lag[k - 1] + 0.004 * 2.5 * dV2[k]
    dR = 0.0031 * lag + 2e-4 * rng.standard_normal(n)
    dT = simulate_thermal(model, dR, dV2)
    return PreparedTrial(name=name, v_ref=math.sqrt(v2), trial=1, dt=dt, time_s=t, R=0.8 + dR, dR=dR, dV2=dV2,
                         dT=dT, theta=np.zeros(n), R_o=0.8, V_o=0.09, T_o=25.0)


# --------------------------------------------------------------------------- datasheet
def test_datasheet_lists_every_numeric_field_with_units_and_sources():
    params = RigParams().replace(chamber_air_speed_m_per_s=0.3)
    rows = S.datasheet(params, derived=False)
    by_name = {(r.part, r.name): r for r in rows}
    assert by_name[("rig", "chamber_air_speed_m_per_s")].value == 0.3  # read from the object given
    assert by_name[("rig", "chamber_air_speed_m_per_s")].unit == "m/s"
    assert by_name[("bridge", "R2_ohm")].unit == "ohm"
    assert by_name[("bridge", "R2_ohm")].source == "calibrated"
    assert by_name[("fibre", "fibre_diameter_m")].source == "paper"
    assert by_name[("fibre", "lead_conductance_W_per_K")].unit == "W/K"
    assert by_name[("fibre", "copper_tcr_per_K")].unit == "1/K"
    assert by_name[("fibre", "nylon_specific_heat_J_per_kgK")].unit == "J/(kg K)"
    assert by_name[("fibre", "viscosity_Nms_per_rad")].unit == "N m s/rad"
    assert by_name[("fibre", "torque_coefficient_Nm_per_K")].source == "chosen"
    # one row per numeric field, nothing else
    n_numeric = sum(1 for obj in (params.active, params.bridge, params.instruments, params)
                    for name, v in vars(obj).items() if isinstance(v, (int, float)) and not isinstance(v, bool))
    assert len(rows) == n_numeric
    assert all(r.source in {"paper", "calibrated", "chosen", "handbook"} for r in rows)


def test_datasheet_derived_rows_match_the_properties():
    rows = {r.name: r for r in S.datasheet() if r.source == "derived"}
    fib = FibreParams()
    assert rows["torsion_stiffness_Nm_per_rad"].value == pytest.approx(
        fib.shear_modulus_Pa * math.pi * fib.fibre_diameter_m**4 / 32 / fib.fibre_length_m)
    # the whole property docstring is carried along
    doc = " ".join(FibreParams.torsion_stiffness_Nm_per_rad.__doc__.replace("``", "").split())
    assert rows["torsion_stiffness_Nm_per_rad"].note == doc
    assert rows["gain"].value == pytest.approx(5.0)


def test_every_parameter_has_its_datasheet_note_and_a_new_one_is_refused():
    from tpf import Bridge, FibreParams, Instruments, RigParams

    for cls in (FibreParams, Bridge, Instruments, RigParams):
        notes = S._attribute_docs(cls)
        assert all(notes[f] for f in notes), cls.__name__

    @dataclass
    class Bridge:  # the name of a noted class, with a field the notes do not know
        R2_ohm: float = 6.2
        R9_ohm: float = 1.0

    with pytest.raises(KeyError, match="R9_ohm"):
        S._attribute_docs(Bridge)


# --------------------------------------------------------------------------- bridge, losses, sensing
def test_bridge_round_trip_is_exact():
    err = S.bridge_round_trip(Bridge(), np.linspace(0.5, 1.5, 21), [0.1, 1.0, 4.0])
    assert err.shape == (3,)
    assert np.all(err < 1e-12)


def test_loss_budget_balances_the_joule_power():
    b = S.loss_budget(3.0)
    assert b.wire_C > b.fibre_C > 25.0  # heat flows from the winding into the fibre
    assert all(v > 0 for v in b.paths.values())
    assert b.total_loss_W == pytest.approx(b.joule_W, rel=1e-4)  # steady state: heat in = heat out


def test_sensing_noise_scales_inversely_with_the_drive():
    sn = S.sensing_noise_vs_drive([0.2, 2.0], settle_s=10.0, samples=600, seed=3)
    # the measured scatter agrees with first-order propagation of the AD noise
    np.testing.assert_allclose(sn.temperature_std_K, sn.predicted_std_K, rtol=0.2)
    # the bridge signal is proportional to the drive, so the noise in kelvin is ~1/V
    assert sn.temperature_std_K[0] / sn.temperature_std_K[1] == pytest.approx(10.0, rel=0.25)
    assert sn.sensitivity_mV_per_K[1] / sn.sensitivity_mV_per_K[0] == pytest.approx(10.0, rel=0.05)
    with pytest.raises(ParameterError):
        S.sensing_noise_vs_drive([0.0])


# --------------------------------------------------------------------------- holding and cooling
def test_holding_voltage_holds_the_angle_and_free_cooling_starts_there():
    v = S.holding_voltage(10.0, tol_V=2e-3)
    assert S._steady_angle(RigParams(), v + 2e-3, 40.0) >= 10.0 >= S._steady_angle(RigParams(), v - 2e-3, 40.0)
    with pytest.raises(ParameterError):
        S.holding_voltage(100.0)
    cool = S.free_cooling(peak_deg=10.0, duration_s=5.0, hold_V=v)
    assert cool.angle_deg[0] == pytest.approx(10.0, abs=0.05)
    assert np.all(np.diff(cool.angle_deg[5:]) < 0)  # at V_min the angle only falls


def _exponential_cooling(tau: float, peak: float = 16.0) -> S.FreeCooling:
    t = np.arange(0, 30.0, 0.001)
    ang = peak * np.exp(-t / tau)
    return S.FreeCooling(t, ang, ang, ang, hold_V=1.0)


def test_cooling_limit_frequency_of_an_exponential_decay():
    # theta = 16 exp(-t/tau) falls at theta/tau; at theta = A = 8 the trajectory demands 2 pi f A
    tau = 2.0
    f = S.cooling_limit_frequency(_exponential_cooling(tau))
    assert f == pytest.approx(1.0 / (2 * math.pi * tau), rel=2e-3)


def test_cooling_shortfall_grows_with_frequency():
    cool = _exponential_cooling(2.0)
    short = [S.cooling_shortfall(cool, f)["max_deg"] for f in (0.02, 0.05, 0.1)]
    assert short[0] < 0.05
    assert short[0] < short[1] < short[2]
    with pytest.raises(ParameterError):
        S.cooling_shortfall(cool, 0.001)  # half a period is longer than the record


def test_demanded_descent_rate_matches_the_trajectory_slope():
    f, A = 0.06, 8.0
    t = np.linspace(5.0, 5.0 + 0.5 / f, 2001)
    th = desired_angle_deg(t, f, A)
    slope = np.abs(np.gradient(th, t))
    np.testing.assert_allclose(S.demanded_descent_rate(th[50:-50], f, A), slope[50:-50], rtol=1e-3, atol=1e-3)
    assert S.demanded_descent_rate(A, f, A) == pytest.approx(2 * math.pi * f * A)


# --------------------------------------------------------------------------- calibration
def test_neighbourhood_of_the_calibrated_point():
    centre = S.calibrated_values(DEFAULT_GRID)
    assert centre == {"chamber_air_speed_m_per_s": RigParams().chamber_air_speed_m_per_s,
                      "R2_ohm": RigParams().bridge.R2_ohm}
    grid = {"x": (1.0, 2.0, 3.0), "y": (10.0, 20.0)}
    pts = S.neighbourhood({"x": 2.0, "y": 10.0}, grid)
    assert pts == [{"x": 2.0, "y": 10.0}, {"x": 1.0, "y": 10.0}, {"x": 3.0, "y": 10.0}, {"x": 2.0, "y": 20.0}]
    with pytest.raises(ParameterError):
        S.neighbourhood({"x": 2.5, "y": 10.0}, grid)


def test_evaluate_points_applies_each_point(monkeypatch):
    seen = []

    def fake(params, seed, run_seed, values):
        seen.append((params.chamber_air_speed_m_per_s, params.bridge.R2_ohm, seed, run_seed))
        return values

    monkeypatch.setattr(S, "evaluate_rig", fake)
    pending = S.BackgroundEvaluation([{"chamber_air_speed_m_per_s": 0.2}, {"R2_ohm": 5.6}], seed=4, run_seed=7)
    assert seen == []  # in-process evaluation waits until results() is asked for
    out = pending.results()
    assert out == [{"chamber_air_speed_m_per_s": 0.2}, {"R2_ohm": 5.6}]
    assert seen == [(0.2, RigParams().bridge.R2_ohm, 4, 7), (RigParams().chamber_air_speed_m_per_s, 5.6, 4, 7)]
    assert pending.results() == out and len(seen) == 2  # idempotent
    assert S.evaluate_points([{"R2_ohm": 6.8}]) == [{"R2_ohm": 6.8}]


def test_calibration_targets_thresholds():
    def point(scale, angle):
        return CalibrationPoint({}, {f: v * scale for f, v in PAPER_FEEDBACK_RMS.items()}, 2.0, angle, 70.0)

    good = S.calibration_targets(point(1.10, 17.0), limit_frequency_Hz=0.07)
    assert [t.met for t in good] == [True] * 5
    assert good[0].relative_error == pytest.approx(0.10)
    bad = S.calibration_targets(point(1.20, 15.0), limit_frequency_Hz=0.2)
    assert [t.met for t in bad] == [False, False, False, True, False]


# --------------------------------------------------------------------------- chapter 5
def _result(thermal: ThermalModel, angle: AngleModel, r_o: float) -> IdentificationResult:
    return IdentificationResult(thermal=thermal, angle=angle, fit=FitQuality(0.0, 0.0, 0.0), method="test",
                                R_o_ohm=r_o, trials=())


def test_table_ii_recovers_the_physical_quantities():
    C, G, R_o, R2, dt = 0.0155, 0.007, 0.79, 6.2, 0.01
    v_o = 0.1 * R2 / (R_o + R2)
    thermal = thermal_model_from_physics(C, G, power_partials(R_o, v_o, R2), dt)
    angle = AngleModel(c=7e-7, b=3e-5, k_s=1e-4)
    rows = {r.name: r for r in S.table_ii(thermal, angle, R_o, R2)}
    assert rows["implied C_v"].value == pytest.approx(C, rel=1e-9)
    assert rows["implied alpha S_c"].value == pytest.approx(G, rel=1e-9)
    # backward difference: b1 = C/(C + G dt), so -dt/ln(b1) is close to, not equal to, C/G
    assert rows["thermal time constant"].value == pytest.approx(-dt / math.log(C / (C + G * dt)))
    assert rows["thermal time constant"].value == pytest.approx(C / G, rel=0.01)
    assert rows["static gain c/k_s"].value == pytest.approx(math.degrees(7e-3))
    assert rows["angle time constant b/k_s"].value == pytest.approx(0.3)


def test_rig_angle_model_is_the_pair():
    p = RigParams()
    m = S.rig_angle_model(p)
    assert m.k_s == pytest.approx(2 * p.active.torsion_stiffness_Nm_per_rad)
    assert m.b == pytest.approx(2 * p.active.viscosity_Nms_per_rad)
    assert m.c == p.active.torque_coefficient_Nm_per_K


def test_physical_thermal_model_uses_both_heat_capacities():
    model, C, G = S.physical_thermal_model()
    fib = FibreParams()
    assert C == pytest.approx(fib.wire_heat_capacity_J_per_K + fib.fibre_heat_capacity_J_per_K)
    assert model.b1 == pytest.approx(C / (C + G * 0.01))
    assert model.b4 == 0.0  # f = V^2 R / R2^2 is linear in R


def test_one_step_rmse_is_zero_on_noise_free_model_data(physics_models):
    thermal, _ = physics_models
    trials = [_synthetic_trial(thermal, "a", 9.0), _synthetic_trial(thermal, "b", 4.0, seed=1)]
    assert S.one_step_rmse(thermal, trials) < 1e-10
    other = thermal.replace(b1=thermal.b1 - 1e-3)
    assert S.one_step_rmse(other, trials) > 1e-3


def test_equation_error_is_biased_by_output_noise_and_output_error_is_not(physics_models):
    thermal, _ = physics_models
    trials = [_synthetic_trial(thermal, "a", 9.0), _synthetic_trial(thermal, "b", 4.0, seed=1)]
    clean, noisy = S.equation_error_bias(thermal, trials, [0.0, 0.3], seed=5)
    assert clean.equation_error.b1 == pytest.approx(thermal.b1, abs=1e-8)
    assert clean.output_error.b1 == pytest.approx(thermal.b1, abs=1e-6)
    ee_gap = abs(noisy.equation_error.b1 - thermal.b1)
    oe_gap = abs(noisy.output_error.b1 - thermal.b1)
    assert ee_gap > 10 * oe_gap
    assert noisy.equation_error_sim_rmse_K > noisy.output_error_sim_rmse_K


def test_scale_invariance(physics_models):
    _, angle = physics_models
    dT = np.concatenate([np.zeros(50), np.linspace(0, 30, 300), 30 * np.ones(300)])
    pts = S.scale_invariance(angle, dT, 0.01, factors=(0.01, 1.0, 100.0))
    assert all(p.max_angle_difference_deg < 1e-9 for p in pts)
    for p in pts:
        assert (p.a1, p.a2, p.a3) == pytest.approx((pts[1].a1, pts[1].a2, pts[1].a3), rel=1e-12)
    assert pts[2].model.k_s == pytest.approx(100 * angle.k_s)
    with pytest.raises(ParameterError):
        S.scale_invariance(angle, dT, 0.01, factors=(0.0,))


def test_one_node_vs_two_node_carries_the_truth(physics_models):
    thermal, angle = physics_models
    nc = S.one_node_vs_two_node(_result(thermal, angle, 0.79), v_ref=3.0, seed=11)
    assert nc.fibre_K[0] == 0.0 and nc.wire_K[0] == 0.0
    heating = (nc.time_s > 6.0) & (nc.time_s < 40.0)
    assert np.all(nc.wire_K[heating] > nc.fibre_K[heating])  # the winding leads the fibre
    assert nc.rms("wire_K", "wire_K") == 0.0
    assert len(nc.estimate_K) == len(nc.time_s) == len(nc.angle_model_deg)


# --------------------------------------------------------------------------- chapter 6
def test_tracking_runs_are_the_library_runs(physics_models):
    thermal, angle = physics_models
    runs = S.tracking_runs(thermal, angle, seed=2, frequencies=(0.06,), periods=1, scored_periods=1)
    assert set(runs) == {("feedback", 0.06), ("proposed", 0.06)}
    direct = tracking_run("proposed", 0.06, thermal, angle, seed=2, periods=1, scored_periods=1)
    assert runs[("proposed", 0.06)].rms() == direct.rms()


@pytest.mark.parametrize("f", [0.03, 0.06])
@pytest.mark.parametrize("tau", [0.2, 0.7])
def test_lowpass_floor_matches_the_discrete_ideal_plant(physics_models, f, tau):
    _, angle = physics_models
    assert S.ideal_tracking_rms(angle, f, tau_s=tau) == pytest.approx(S.lowpass_floor_rms(f, tau), rel=0.01)


def test_lowpass_floor_small_lag_limit():
    # omega tau << 1: the filter is a delay tau, error ~ A omega tau / sqrt(2)
    assert S.lowpass_floor_rms(0.001, 0.7) == pytest.approx(8 * 2 * math.pi * 0.001 * 0.7 / math.sqrt(2), rel=1e-4)


def test_phase_split_and_fold(physics_models):
    thermal, angle = physics_models
    res = tracking_run("proposed", 0.06, thermal, angle, seed=1, periods=2, scored_periods=1)
    split = S.phase_split_rms(res)
    m = res.scored_mask(None)
    slope = np.gradient(res.theta_d_deg)
    n_up, n_down = int((m & (slope > 0)).sum()), int((m & (slope < 0)).sum())
    pooled = (split["heating"] ** 2 * n_up + split["cooling"] ** 2 * n_down) / (n_up + n_down)
    assert math.sqrt(pooled) == pytest.approx(split["all"], rel=1e-3)
    assert 0.0 <= split["heating_at_vmax"] <= 1.0 and 0.0 <= split["cooling_at_vmin"] <= 1.0
    fe = S.fold_period(res, bins=100)
    expected = 8.0 - 8.0 * np.cos(2 * np.pi * fe.phase)
    np.testing.assert_allclose(fe.theta_d_deg, expected, atol=0.26)  # within half a bin's change
    np.testing.assert_allclose(fe.error_deg, fe.angle_deg - fe.theta_d_deg, atol=1e-12)


def test_ambiguity_study_rows(physics_models):
    thermal, angle = physics_models
    rows = S.ambiguity_study(thermal, angle, r_o_ohm=0.79, frequencies=(0.06,),
                             alternatives=S.AMBIGUITIES[:2] + S.AMBIGUITIES[3:4])
    assert [r.option for r in rows] == [S.AMBIGUITIES[0][1], "estimated", "given"]
    assert math.isnan(rows[1].rms[("feedback", 0.06)])
    assert rows[0].rms[("proposed", 0.06)] == tracking_run("proposed", 0.06, thermal, angle, seed=1).rms()
    assert all(r.rms[("proposed", 0.06)] > 0 for r in rows)


def test_seed_spread_and_tau_study_shapes(physics_models):
    thermal, angle = physics_models
    spread = S.seed_spread(thermal, angle, [3, 3], frequencies=(0.06,), controllers=("proposed",),
                           periods=1, scored_periods=1)
    assert spread[("proposed", 0.06)][0] == spread[("proposed", 0.06)][1]  # same seed, same run
    taus = S.tau_study(thermal, angle, [0.2, 1.0], frequencies=(0.06,), controllers=("proposed",))
    assert taus[("proposed", 0.06)].shape == (2,)
    assert taus[("proposed", 0.06)][1] > taus[("proposed", 0.06)][0]  # a slower filter lags more


def test_true_temperature_estimator_reports_the_truth(physics_models):
    from tpf.control.pi import EstimatedTemperatureController
    from tpf.control.estimate import ModelEstimator
    from tpf.rig.virtual import VirtualRig

    thermal, angle = physics_models
    rig = VirtualRig(seed=1, camera=False)
    est = S.TrueTemperatureEstimator(ModelEstimator(thermal, rig.bridge, 0.1, 0.01), rig)
    ctrl = EstimatedTemperatureController(thermal, angle, rig.bridge, estimator=est)
    res = tracking_run(ctrl, 0.06, rig=rig, periods=1, scored_periods=1)
    np.testing.assert_allclose(res.dT_est_K, res.dT_true_K, atol=1e-12)
    with pytest.raises(ParameterError):
        S.TrueTemperatureEstimator(est.inner, rig, node="air")


def test_error_budget_first_row_is_the_plain_run(physics_models):
    thermal, angle = physics_models
    rows = S.error_budget(thermal, angle, 0.06, seed=2)
    assert len(rows) == 4
    assert rows[0].rms_deg == tracking_run("proposed", 0.06, thermal, angle, seed=2).rms()
    # measured (physics models, seed 2): 25.7 % of the run at V_max; none with V_max = 8 V, and the
    # error falls from 2.05 to 1.93 deg
    assert rows[0].saturated_fraction > 0.1
    assert rows[1].saturated_fraction == 0.0
    assert rows[1].rms_deg < rows[0].rms_deg - 0.05
    assert rows[3].rms_deg < rows[2].rms_deg - 0.05


def test_html_table_escapes_and_formats():
    text = S.html_table(["a", "b"], [["x<y", 1.23456], ["z", float("nan")]], floatfmt=".2f", code_columns=(0,),
                        wide_column=1)
    assert "<thead><tr><th>a</th><th>b</th></tr></thead>" in text
    assert '<td><code>x&lt;y</code></td><td style="min-width:16em">1.23</td>' in text
    assert '<td><code>z</code></td><td style="min-width:16em">-</td>' in text
    assert text.count("<tr>") == 3


def test_table_iii_seeds_batched_runs_equal_single_runs(physics_models):
    thermal, angle = physics_models
    tab = S.table_iii_seeds(thermal, angle, [1, 2, 3], frequencies=(0.06,), controllers=("feedback", "proposed"))
    assert tab.seeds == (1, 2, 3) and tab.controllers == ("feedback", "proposed") and tab.frequencies == (0.06,)
    for k in tab.controllers:
        single = [tracking_run(k, 0.06, thermal, angle, seed=s).rms() for s in tab.seeds]
        np.testing.assert_allclose(tab.rms[(k, 0.06)], single, atol=1e-3)   # TOLERANCES["rms_deg"]
    assert tab.printed("proposed", 0.06) == tab.rms[("proposed", 0.06)][0]
    np.testing.assert_array_equal(tab.others("proposed", 0.06), tab.rms[("proposed", 0.06)][1:])
    assert tab.seed_label() == "seeds 2-3"
    text = tab.text({"0.06": {"feedback": 2.787, "proposed": 1.262}})
    lines = text.splitlines()
    assert "seed 1" in lines[1] and "seeds 2-3" in lines[1]
    o = tab.others("feedback", 0.06)
    assert f"{o.mean():.2f} ± {o.std(ddof=1):.2f}" in lines[2] and "2.787" in lines[2]


def test_table_iii_seeds_needs_a_design_for_the_kalman_filter_and_another_seed(physics_models):
    thermal, angle = physics_models
    with pytest.raises(ParameterError, match="kalman_design"):
        S.table_iii_seeds(thermal, angle, [1, 2], controllers=("kalman",))
    with pytest.raises(ParameterError, match="at least one other"):
        S.table_iii_seeds(thermal, angle, [1], controllers=("proposed",))

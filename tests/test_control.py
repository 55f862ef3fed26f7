"""Controllers on the virtual rig: the paper's claim, safety, repeatability, the interface."""

from __future__ import annotations

import numpy as np
import pytest

from tpf.control import (FAULT_CALIBRATING, FAULT_NONE, FAULT_OVERTEMPERATURE, FAULT_READING, Controller,
                         EstimatedTemperatureController)
from tpf.errors import ParameterError
from tpf.control.estimate import EstimatorOptions, ModelEstimator
from tpf.loop import tracking_run
from tpf.params import ControllerConfig
from tpf.rig import Reading, VirtualRig


@pytest.fixture(scope="module")
def runs(identified):
    return {(k, f): tracking_run(k, f, identified.thermal, identified.angle, seed=1)
            for k in ("feedback", "proposed") for f in (0.03, 0.06)}


@pytest.mark.parametrize("f", [0.03, 0.06])
def test_proposed_beats_feedback(runs, f):
    assert runs[("proposed", f)].rms() < runs[("feedback", f)].rms()


@pytest.mark.parametrize("f", [0.03, 0.06])
def test_feedback_row_is_within_15_percent_of_the_paper(runs, f):
    """The rig is calibrated to the paper's feedback-only row (1.955, 2.787 deg)."""
    paper = {0.03: 1.955, 0.06: 2.787}[f]
    assert abs(runs[("feedback", f)].rms() / paper - 1.0) < 0.15


def test_commands_stay_within_limits_and_fibre_stays_safe(runs):
    for res in runs.values():
        assert res.v_in_V.max() <= 4.0 + 1e-12
        assert res.v_in_V.min() >= 0.1 - 1e-12
        assert res.max_fibre_temperature_C < 150.0
        # held at V_min while R_o is calibrated (first 4 s)
        assert np.all(res.v_in_V[res.time_s < 3.9] == 0.1)
        assert np.all(res.fault[res.time_s < 3.9] == FAULT_CALIBRATING)
        assert np.all(res.fault[res.time_s > 4.5] == FAULT_NONE)


def test_runs_repeat_exactly_with_a_seed(identified):
    a = tracking_run("proposed", 0.06, identified.thermal, identified.angle, seed=4, periods=1, scored_periods=1)
    b = tracking_run("proposed", 0.06, identified.thermal, identified.angle, seed=4, periods=1, scored_periods=1)
    c = tracking_run("proposed", 0.06, identified.thermal, identified.angle, seed=5, periods=1, scored_periods=1)
    assert np.array_equal(a.angle_deg, b.angle_deg) and np.array_equal(a.v_in_V, b.v_in_V)
    assert not np.array_equal(a.v_in_V, c.v_in_V)


def test_result_object(runs):
    res = runs[("proposed", 0.03)]
    t0, t1 = res.rms_window_s
    assert t0 == pytest.approx(5 + 1 / 0.03) and t1 == pytest.approx(5 + 3 / 0.03 - 0.01)
    assert res.rms() == pytest.approx(np.sqrt(np.mean((res.angle_deg - res.theta_d_deg)[
        (res.time_s >= t0 - 1e-9) & (res.time_s <= t1 + 1e-9)] ** 2)))
    s = res.summary()
    assert set(s) == {"rms_deg", "max_fibre_temperature_C", "saturated_fraction", "clipped_samples", "over_ceiling"}
    assert 0.0 <= s["saturated_fraction"] <= 1.0
    assert s["clipped_samples"] == 0 and s["over_ceiling"] is False  # the paper's controller stays in range
    assert res.phase_lag_s() < runs[("feedback", 0.03)].phase_lag_s()
    fig = res.plot()
    assert len(fig.axes) == 3


@pytest.mark.parametrize("option", [
    {"ff_previous": "estimated"},
    {"estimator_options": EstimatorOptions(r_o_method="first_sample")},
    {"estimator_options": EstimatorOptions(input_alignment="lagged")},
])
def test_documented_alternatives_run_and_stay_safe(identified, option):
    res = tracking_run("proposed", 0.06, identified.thermal, identified.angle, seed=1, **option)
    assert res.v_in_V.max() <= 4.0 and np.isfinite(res.rms())


def test_controller_interface_and_absurd_reading_falls_back(identified):
    rig = VirtualRig(seed=0, camera=False)
    ctrl = EstimatedTemperatureController(identified.thermal, identified.angle, rig.bridge,
                                          estimator=ModelEstimator(identified.thermal, rig.bridge, 0.1,
                                                                   options=EstimatorOptions(r_o_method="first_sample")))
    assert isinstance(ctrl, Controller)
    r = rig.reset()
    ctrl.reset(r)
    for _ in range(50):
        v, _ = ctrl.command(r, 10.0)
        r = rig.step(v)
    assert v > 0.1 and ctrl.fault == FAULT_NONE
    for bad in (float("nan"), 9.9, -9.9):
        v, _ = ctrl.command(Reading(bad, 0.0, 0.0, float("nan")), 10.0)
        assert v == 0.1 and ctrl.fault == FAULT_READING
    r = rig.step(v)                   # good readings again (excited by the V_min just sent): recovers
    v, _ = ctrl.command(r, 10.0)
    assert ctrl.fault == FAULT_NONE and v > 0.1


def test_feedforward_is_bounded_when_eq8_is_singular(identified):
    th = identified.thermal.replace(b3=1e-12, b5=0.0)
    rig = VirtualRig(seed=0, camera=False)
    ctrl = EstimatedTemperatureController(th, identified.angle, rig.bridge)
    r = rig.reset()
    ctrl.reset(r)
    for _ in range(600):
        v, _ = ctrl.command(r, 12.0)
        r = rig.step(v)
        assert v <= 4.0
    assert np.max(np.abs(ctrl.trace()["u_ff"])) <= ctrl.u_ff_limit


def test_bad_controller_parameters_are_refused(identified):
    with pytest.raises(ParameterError):
        ControllerConfig(v_min_V=5.0, v_max_V=4.0)
    with pytest.raises(ParameterError):
        ControllerConfig(tau_s=0.0)
    with pytest.raises(ParameterError):
        EstimatedTemperatureController(identified.thermal, identified.angle, VirtualRig().bridge, ff_previous="future")
    with pytest.raises(ParameterError):
        tracking_run("pid", 0.03, identified.thermal, identified.angle)


def test_a_reading_at_the_ad_rail_is_absurd(identified):
    """Above ~5.2 V of drive the bridge amplifier clips at +/-10 V: the estimate must not trust it."""
    rig = VirtualRig(seed=0, camera=False)
    est = ModelEstimator(identified.thermal, rig.bridge, 0.1, options=EstimatorOptions(r_o_method="first_sample"))
    r = rig.reset()
    est.start(r.v_out, 0.1)
    r = rig.step(8.0)
    assert r.v_out >= 9.99              # the rig's AD board clipped
    est.update(r.v_out, 8.0)
    assert not est.valid
    r = rig.step(4.0)
    est.update(r.v_out, 4.0)
    assert est.valid


class _Uncompiled(EstimatedTemperatureController):
    """The same controller through its Python path (a subclass that does not declare the compiled sample)."""

    whole_sample_compiled = False


def _faults(ctrl, rig, n=900):
    r = rig.reset()
    ctrl.reset(r)
    out = set()
    for _ in range(n):                # past the rest that measures R_o, with a drive the angle asks for
        v, _ = ctrl.command(r, 10.0)
        out.add(ctrl.fault)
        r = rig.step(v)
    return out


@pytest.mark.parametrize("cls", [EstimatedTemperatureController, _Uncompiled], ids=["compiled", "python"])
def test_a_setting_changed_after_construction_reaches_the_sample(identified, cls):
    """The interlock and the plausibility band read their settings where the compiled sample reads them."""
    make = lambda rig: cls(identified.thermal, identified.angle, rig.bridge)  # noqa: E731
    rig = VirtualRig(seed=0, camera=False)
    ctrl = make(rig)
    assert (cls is _Uncompiled) == (ctrl.compiled() is None)
    assert FAULT_OVERTEMPERATURE not in _faults(ctrl, rig) and FAULT_READING not in _faults(make(rig), rig)
    ctrl = make(rig)
    ctrl.max_rise_K = 1e-6            # any rise trips the interlock now
    assert ctrl.max_rise_K == 1e-6 and FAULT_OVERTEMPERATURE in _faults(ctrl, rig)
    ctrl = make(rig)
    ctrl.estimator.plausible_dR = 1e-9  # every reading is absurd once R_o is measured
    assert ctrl.estimator.plausible_dR == 1e-9 and FAULT_READING in _faults(ctrl, rig)
    with pytest.raises(ParameterError):
        ctrl.max_rise_K = 0.0
    with pytest.raises(AttributeError):
        ctrl.config = ControllerConfig()   # fixed at construction: build a new controller

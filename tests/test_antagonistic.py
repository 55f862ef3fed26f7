"""The antagonistic controller: both drives within [V_min, V_max], fibres below the ceiling, and what it buys."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tpfbook.sweep import crossing_frequency
from tpf.control.antagonistic import (AntagonisticConfig, AntagonisticController, make_antagonistic_controller,
                                      master_rise)
from tpf.control import FAULT_CALIBRATING, FAULT_OVERTEMPERATURE, Controller
from tpf.errors import ParameterError
from tpf.loop import tracking_run
from tpf.params import ControllerConfig, RigParams
from tpf.rig.virtual import VirtualRig


def _run(identified, f, params=None, seed=1, **kw):
    rig = VirtualRig(params, seed=seed, camera=False)
    ctrl = make_antagonistic_controller(identified.thermal, identified.angle, rig, **kw)
    return tracking_run(ctrl, f, rig=rig)


@pytest.fixture(scope="module")
def runs(identified):
    return {f: _run(identified, f) for f in (0.03, 0.06, 0.12)}


def test_both_drives_stay_within_vmin_vmax(runs):
    for res in runs.values():
        for v in (res.v_in_V, res.v_in_opposing_V):
            assert v.min() >= 0.1 - 1e-12 and v.max() <= 4.0 + 1e-12
        # the rig applied them (DA quantisation: within one count of 1.07 mV)
        assert res.v_applied_V.max() <= 4.0 + 1.1e-3
        assert res.extra["v_applied_opposing_V"].max() <= 4.0 + 1.1e-3
        # and the opposing fibre really is driven, to V_max at times
        assert res.v_in_opposing_V.max() == pytest.approx(4.0)
        # both bridges excited from the first command on (V_min while R_o is calibrated)
        early = res.time_s < 3.9
        assert np.all(res.v_in_V[early] == 0.1) and np.all(res.v_in_opposing_V[early] == 0.1)
        assert np.all(res.fault[early] == FAULT_CALIBRATING)


def test_both_fibres_stay_below_the_ceiling(runs):
    ceiling = RigParams().safe_ceiling_C
    for res in runs.values():
        for name in ("fibre_opposing_C", "wire_opposing_C"):
            assert res.extra[name].max() < ceiling
        assert res.max_fibre_temperature_C < ceiling and res.wire_true_C.max() < ceiling


def test_interlock_keeps_each_fibre_below_a_low_ceiling(identified):
    """A 55 degC ceiling, an interlock set 5 K under it, and a common mode (36 K) that would pass it."""
    params = RigParams(safe_ceiling_C=55.0)
    max_rise = params.safe_ceiling_C - params.ambient_C - 5.0
    res = _run(identified, 0.06, params=params, max_rise_K=max_rise)
    assert np.any(res.fault == FAULT_OVERTEMPERATURE)  # the interlock acted
    for temps in (res.fibre_true_C, res.wire_true_C, res.extra["fibre_opposing_C"], res.extra["wire_opposing_C"]):
        assert temps.max() < params.safe_ceiling_C


def test_each_fibre_is_estimated_from_its_own_bridge(runs):
    res = runs[0.06]
    m = res.time_s > 5.0
    true_b = res.extra["fibre_opposing_C"] - res.extra["fibre_opposing_C"][0]
    err_b = res.extra["dT_est_opposing"][m] - true_b[m]
    assert np.sqrt(np.mean(err_b**2)) < 1.5
    assert res.estimation_rms() < 1.5
    # the opposing fibre swings by tens of kelvin, so this is not trivially small
    assert np.ptp(true_b[m]) > 20.0


def test_beats_the_single_fibre_proposed_controller_at_0_06_hz(identified, runs):
    anta = runs[0.06].rms()
    paper = tracking_run("proposed", 0.06, identified.thermal, identified.angle, seed=1).rms()
    same_tau = tracking_run("proposed", 0.06, identified.thermal, identified.angle, seed=1,
                            config=ControllerConfig(tau_s=0.1)).rms()
    assert anta < same_tau < paper


def test_with_the_papers_tau_it_still_beats_the_proposed_controller_at_0_06_hz(identified):
    anta = _run(identified, 0.06, config=ControllerConfig()).rms()
    paper = tracking_run("proposed", 0.06, identified.thermal, identified.angle, seed=1).rms()
    assert anta < paper


def test_runs_repeat_with_a_seed(identified):
    a = _run(identified, 0.1, seed=3)
    b = _run(identified, 0.1, seed=3)
    c = _run(identified, 0.1, seed=4)
    assert np.array_equal(a.v_in_opposing_V, b.v_in_opposing_V) and np.array_equal(a.angle_deg, b.angle_deg)
    assert not np.array_equal(a.v_in_opposing_V, c.v_in_opposing_V)


def test_interface_and_configuration(identified):
    rig = VirtualRig(camera=False)
    ctrl = make_antagonistic_controller(identified.thermal, identified.angle, rig, bias_K=30.0)
    assert isinstance(ctrl, Controller) and isinstance(ctrl, AntagonisticController)
    assert ctrl.antagonistic.bias_K == 30.0 and ctrl.config.tau_s == pytest.approx(0.1)
    with pytest.raises(ParameterError):
        AntagonisticConfig(bias_K=0.5, floor_K=1.0)
    with pytest.raises(ParameterError):
        AntagonisticConfig(compensation_tau_s=-1.0)
    with pytest.raises(ParameterError):
        make_antagonistic_controller(identified.thermal, identified.angle, rig, bias_K=30.0,
                                     antagonistic=AntagonisticConfig())
    assert master_rise(10.0, 36.0, 1.0) == 36.0 and master_rise(38.0, 36.0, 1.0) == 39.0


def test_crossing_frequency():
    f = [0.05, 0.1, 0.15]
    assert crossing_frequency(f, [1.0, 1.5, 2.5]) == pytest.approx(0.125)
    assert math.isnan(crossing_frequency(f, [1.0, 1.5, 1.9]))
    assert crossing_frequency(f, [2.1, 3.0, 4.0]) == 0.05
    with pytest.raises(ParameterError):
        crossing_frequency(f, [1.0])

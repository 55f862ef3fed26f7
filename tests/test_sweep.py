"""Frequency sweep, the 2-deg crossing, and the discussion's studies (V_max, windup)."""

from __future__ import annotations

import functools
import json
import math

import numpy as np
import pytest

from tpf.batch import ControllerSpec
from tpfbook.discussion import fit_line, fit_power_law, rise_time_s, vmax_study, windup_study
from tpf.errors import ParameterError
from tpf.control.factory import build_controller
from tpf.loop import tracking_run
from tpf.params import ControllerConfig
from tpfbook.reproducibility import TOLERANCES
from tpf.rig.virtual import VirtualRig
from tpfbook.sweep import SWEEP_FREQUENCIES, crossing_frequency, stored_bounds, sweep
from tpf.control.variants import VariantController

FREQS = (0.08, 0.11, 0.14)


def _proposed_factory(thermal, angle, rig):
    """A single-run controller given as a factory (as the Kalman and antagonistic ones are)."""
    return build_controller("proposed", thermal, angle, rig)


@pytest.fixture(scope="module")
def small_sweep(identified):
    th, an = identified.thermal, identified.angle
    controllers = {"feedback": "feedback", "proposed": "proposed",
                   "proposed+conditional": ControllerSpec.of("proposed", th, an, anti_windup="conditional"),
                   "proposed (factory)": _proposed_factory}
    return sweep(th, an, frequencies=FREQS, controllers=controllers, progress=False, bounds=False)


def test_default_sweep_has_at_least_15_frequencies_from_0_01_to_0_15():
    assert len(SWEEP_FREQUENCIES) >= 15
    assert min(SWEEP_FREQUENCIES) == pytest.approx(0.01) and max(SWEEP_FREQUENCIES) == pytest.approx(0.15)


def test_sweep_shape_and_json(small_sweep):
    out = json.loads(json.dumps(small_sweep.to_json(), default=lambda x: None))
    assert out["frequency_Hz"] == list(FREQS)
    assert set(out["rms_deg"]) == {"feedback", "proposed", "proposed+conditional", "proposed (factory)"}
    for name, values in out["rms_deg"].items():
        assert len(values) == len(FREQS) and all(v > 0 for v in values), name
        assert len(out["phase_lag_s"][name]) == len(FREQS)
    assert set(out["crossing_2deg_Hz"]) >= set(out["rms_deg"])
    assert "| f [Hz] |" in small_sweep.table()


def test_sweep_factory_and_batch_agree(small_sweep):
    """The batched 'proposed' and the single-run factory of the same controller agree (two code paths)."""
    np.testing.assert_allclose(small_sweep.rms_deg["proposed"], small_sweep.rms_deg["proposed (factory)"], rtol=0,
                               atol=TOLERANCES["rms_deg"].value)
    np.testing.assert_allclose(small_sweep.phase_lag_s["proposed"], small_sweep.phase_lag_s["proposed (factory)"],
                               rtol=0, atol=TOLERANCES["phase_lag_s"].value)


def test_sweep_matches_tracking_run(identified, small_sweep):
    r = tracking_run("feedback", FREQS[1], identified.thermal, identified.angle, seed=1)
    assert abs(small_sweep.rms_deg["feedback"][1, 0] - r.rms()) <= TOLERANCES["rms_deg"].value
    assert abs(small_sweep.phase_lag_s["feedback"][1, 0] - r.phase_lag_s()) <= TOLERANCES["phase_lag_s"].value


def test_error_grows_with_frequency_and_feedforward_helps(small_sweep):
    for name in ("feedback", "proposed"):
        assert np.all(np.diff(small_sweep.mean_rms(name)) > 0), name
    assert np.all(small_sweep.mean_rms("proposed") < small_sweep.mean_rms("feedback"))


def test_crossing_frequency_interpolates():
    assert crossing_frequency([0.01, 0.02, 0.03], [1.0, 1.5, 2.5]) == pytest.approx(0.025)
    assert crossing_frequency([0.03, 0.01, 0.02], [2.5, 1.0, 1.5]) == pytest.approx(0.025)   # unsorted input
    assert math.isnan(crossing_frequency([0.01, 0.02], [1.0, 1.9]))                          # never crosses
    assert crossing_frequency([0.01, 0.02], [2.2, 3.0]) == pytest.approx(0.01)               # above already
    assert crossing_frequency([0.01, 0.02, 0.03], [1.0, 2.0, 3.0]) == pytest.approx(0.02)    # exactly at a point
    with pytest.raises(ParameterError):
        crossing_frequency([0.01], [1.0, 2.0])


def test_stored_bounds_are_aligned_or_absent():
    b = stored_bounds([0.03, 0.06])
    for v in b.values():
        assert v.shape == (2,)


def test_anti_windup_variant_stays_within_the_limits(identified):
    th, an = identified.thermal, identified.angle
    cfg = ControllerConfig(ki=1.4)
    iterms = {}
    for aw in ("none", "conditional", "back_calculation"):
        rig = VirtualRig(seed=1, camera=False)
        ctrl = VariantController(th, an, rig.bridge, config=cfg, anti_windup=aw)
        r = tracking_run(ctrl, 0.1, rig=rig)
        assert r.v_in_V.max() <= cfg.v_max_V and r.v_in_V.min() >= cfg.v_min_V
        assert (r.v_in_opposing_V == 0).all()
        iterms[aw] = r.u_fb - cfg.kp * (r.dT_d_K - r.dT_est_K)
    # the integral winds far into the V_min saturation without anti-windup, and is held with it
    assert iterms["none"].min() < 2.0 * iterms["conditional"].min() - 1.0
    assert iterms["none"].min() < 2.0 * iterms["back_calculation"].min() - 1.0
    with pytest.raises(ParameterError):
        VariantController(th, an, rig.bridge, anti_windup="magic")


def test_windup_study_small(identified):
    w = windup_study(identified.thermal, identified.angle, ki=(0.14, 1.4), controllers=("proposed",),
                     frequencies=(0.1,))
    lo, hi = w.v_in_range_V
    assert lo >= 0.1 and hi <= 4.0
    none, cond = w.integral_min_V2[("proposed", "none")], w.integral_min_V2[("proposed", "conditional")]
    assert none[1, 0] < cond[1, 0]                 # 10x K_i without anti-windup winds up further
    assert w.rms_deg[("proposed", "none")].shape == (2, 1)
    assert w.run("proposed", "conditional", 1.4, 0.1).rms() == w.rms_deg[("proposed", "conditional")][1, 0]


def test_vmax_study_heating_rate_scales_with_v_max_squared(identified):
    v = vmax_study(identified.thermal, identified.angle, v_max=(3.5, 4.0, 4.5), open_duration_s=15.0,
                   step_duration_s=12.0, frequencies=(0.12,), controllers=("proposed",))
    # Joule heating P = V^2 R/(R + R2)^2: the initial heating rate goes as V_max^2 (R barely changes in 0.5 s)
    assert v.fits["heating_rate"].n == pytest.approx(2.0, abs=0.1)
    assert np.all(np.diff(v.steady_angle_deg) > 0)
    assert v.tracking_rms_deg["proposed@0.12 Hz"].shape == (3,)


def test_fits_recover_known_laws():
    x = np.array([1.0, 2.0, 3.0, 4.0])
    f = fit_power_law(x, 3.0 * x**1.7)
    assert f.n == pytest.approx(1.7) and f.a == pytest.approx(3.0) and f.r2 == pytest.approx(1.0)
    line = fit_line(x, 2.0 * x - 4.0)
    assert line.slope == pytest.approx(2.0) and line.x0 == pytest.approx(2.0)
    t = np.arange(0, 10, 0.01)
    y = np.clip(t - 2.0, 0.0, 5.0)   # a ramp from 2 s to 7 s
    t10, t90, r = rise_time_s(t, y, 1.0, 5.0)
    assert t10 == pytest.approx(2.5) and t90 == pytest.approx(6.5) and r == pytest.approx(4.0)


def test_sweep_rejects_bad_input(identified):
    with pytest.raises(ParameterError):
        sweep(identified.thermal, identified.angle, frequencies=[-0.1], controllers=("feedback",), progress=False)
    with pytest.raises(ParameterError):
        sweep(identified.thermal, identified.angle, frequencies=[0.1], controllers=("nonsense",), progress=False)


def test_partial_factories_work_in_worker_processes(identified):
    fac = functools.partial(build_controller, "feedback")
    res = sweep(identified.thermal, identified.angle, frequencies=(0.14, 0.15), controllers={"fb": fac},
                progress=False, workers=2, bounds=False)
    r = tracking_run("feedback", 0.15, identified.thermal, identified.angle, seed=1)
    assert res.rms_deg["fb"][1, 0] == r.rms()

"""What a student meets: the virtual rig's protection, the runner's boundary, the public blocks, plots and records.

The rig behaves like hardware (its amplifier clips and counts, the fibre has a
ceiling and a damage temperature), a command that is not a number of volts is
refused naming the sample, models in the wrong place or unit are refused naming
what was expected, and several runs share one figure.
"""

from __future__ import annotations

import math
import warnings

import matplotlib
import numpy as np
import pytest

import tpf
from tpf.errors import FibreDamageError, OverheatWarning, OverwriteError, ParameterError
from tpf.params import RigParams

matplotlib.use("Agg")


@pytest.fixture(scope="module")
def ident():
    return tpf.identify(tpf.data_dir())


class Constant:
    """A student's controller that holds one command (no config, so no V_max of its own)."""

    def __init__(self, v, trace=None):
        self.v, self._trace, self.name = v, {} if trace is None else trace, "constant"

    def reset(self, first):
        pass

    def command(self, reading, theta_d_deg):
        return self.v, 0.0

    def trace(self):
        return self._trace


def _rest(t):
    return 0.0 * t


def _quiet(fn):
    """Run ``fn`` and return its value and the OverheatWarnings it raised."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = fn()
    return out, [w for w in caught if issubclass(w.category, OverheatWarning)]


# --------------------------------------------------------------------------- commands that are not volts
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, np.float64("nan"), "4 V", None])
def test_a_non_finite_command_is_refused_by_the_rig_naming_the_sample_and_changes_nothing(bad):
    rig = tpf.VirtualRig(seed=1, camera=False)
    for _ in range(12):
        rig.step(1.0)
    before = rig.snapshot()
    with pytest.raises(ParameterError, match=r"v_in = .* for sample 12 \(t = 0\.12 s\)"):
        rig.step(bad)
    assert rig.snapshot() == before and rig.time_s == pytest.approx(0.12)
    reading = rig.step(1.0)
    assert all(math.isfinite(x) for x in reading[:3])


def test_a_non_finite_opposing_command_is_refused_too():
    rig = tpf.VirtualRig(seed=1, camera=False)
    with pytest.raises(ParameterError, match=r"v_in_opposing = inf for sample 0"):
        rig.step(1.0, math.inf)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_controller_commanding_nan_or_inf_stops_the_run_naming_the_sample(bad):
    class Late(Constant):
        def command(self, reading, theta_d_deg):
            self.k = getattr(self, "k", -1) + 1
            return (bad if self.k == 250 else 1.0), 0.0

    with pytest.raises(ParameterError, match=r"controller 'constant': v_in = .* for sample 250 \(t = 2\.50 s\)"):
        tpf.run(tpf.VirtualRig(seed=1, camera=False), Late(1.0), _rest, 5.0)


@pytest.mark.parametrize("huge", [1.7e308, 2**64, 10**400], ids=["1.7e308", "2**64", "10**400"])
def test_a_huge_finite_command_is_clipped_and_counted_not_corrupting_the_rig(huge):
    """Issue 23, defect 6: one such command made the DA quantiser produce nan."""
    rig = tpf.VirtualRig(seed=1, camera=False)
    rig.step(huge)
    readings = [rig.step(0.1) for _ in range(100)]
    assert all(math.isfinite(x) for r in readings for x in r[:3])
    full = tpf.VirtualRig(seed=1, camera=False)   # the same, with the amplifier's full 35 V commanded
    full.step(35.0)
    assert readings == [full.step(0.1) for _ in range(100)] and rig.snapshot() == full.snapshot()
    p = rig.protection
    assert p.clipped_samples == 1 and p.max_clip_V > 1e18 and not p.damaged


def test_a_2_64_command_gives_float_arrays_and_is_counted():
    res = tpf.run(tpf.VirtualRig(seed=1, camera=False), Constant(2**64), _rest, 0.05)
    assert res.v_in_V.dtype == np.float64 and res.v_in_opposing_V.dtype == np.float64
    assert res.clipped_samples == 5 and res.max_clip_V == pytest.approx(2.0**64, rel=1e-9)


def test_a_negative_command_is_clipped_to_zero_and_counted_how_far():
    res = tpf.run(tpf.VirtualRig(seed=1, camera=False), Constant(-3.0), _rest, 2.0)
    assert np.all(res.v_applied_V == 0.0)
    assert res.clipped_samples == 200 and res.max_clip_V == pytest.approx(3.0)
    assert res.summary()["clipped_samples"] == 200


def test_commands_within_the_supply_range_are_not_counted():
    res = tpf.run(tpf.VirtualRig(seed=1, camera=False), Constant(4.0), _rest, 2.0)
    assert res.clipped_samples == 0 and res.max_clip_V == 0.0


# --------------------------------------------------------------------------- the fibre's ceiling and damage
def test_12_V_warns_at_the_ceiling_and_stops_at_the_damage_temperature():
    params = RigParams()
    assert params.safe_ceiling_C < params.damage_C < 265.0   # below nylon 6,6's melting point
    with pytest.warns(OverheatWarning, match="safe ceiling of 150 degC"):
        with pytest.raises(FibreDamageError, match=r"active fibre reached 18\d degC .* damage temperature") as info:
            tpf.tracking_run(Constant(12.0), 0.06)
    res = info.value.result
    assert res.over_ceiling and res.over_ceiling_s < res.time_s[-1] < 2.0
    assert res.max_fibre_temperature_C >= params.damage_C > res.fibre_true_C[-2]
    assert res.meta["stopped_by_damage_at_s"] == res.time_s[-1]
    assert len(res.v_in_V) == len(res.time_s) and math.isnan(res.v_in_V[-1])   # no command at the last state


def test_a_damaged_rig_refuses_to_go_on_until_reset():
    rig = tpf.VirtualRig(seed=1, camera=False)
    with pytest.warns(OverheatWarning), pytest.raises(FibreDamageError):
        for _ in range(1000):
            rig.step(12.0)
    assert rig.protection.damaged
    with pytest.raises(FibreDamageError, match="reset"):
        rig.step(0.1)
    rig.reset()
    assert not rig.protection.damaged and rig.protection.over_ceiling_s is None
    rig.step(0.1)


def test_a_rig_with_the_camera_protects_the_fibre_the_same_way():
    """The rig's second code path (camera fitted, or an ambient function)."""
    rig = tpf.VirtualRig(seed=1, camera=True, ambient=lambda t: 25.0)
    with pytest.warns(OverheatWarning), pytest.raises(FibreDamageError):
        for _ in range(1000):
            rig.step(12.0)
    rig.reset()
    rig.step(-1.0)
    assert rig.protection.clipped_samples == 1


def test_the_damage_temperature_lies_above_the_ceiling():
    with pytest.raises(ParameterError, match="damage_C"):
        RigParams(safe_ceiling_C=200.0)


@pytest.mark.parametrize("kind", ["feedback", "proposed"])
@pytest.mark.parametrize("frequency", [0.03, 0.06, 0.2])
def test_the_paper_controllers_never_trip_the_protection(ident, kind, frequency):
    res, hot = _quiet(lambda: tpf.tracking_run(kind, frequency, ident.thermal, ident.angle, seed=3))
    assert not hot and not res.over_ceiling and res.clipped_samples == 0
    assert res.max_fibre_temperature_C < RigParams().safe_ceiling_C


# --------------------------------------------------------------------------- the result object
def test_v_max_and_saturation_come_from_the_controller_never_from_the_commands():
    """Issue 23, defect 12: V_max was the largest command, so any constant command was '100 % saturated'."""
    res = tpf.run(tpf.VirtualRig(seed=1, camera=False), Constant(1.0), _rest, 8.0)
    assert math.isnan(res.v_max_V) and math.isnan(res.saturated_fraction)
    res = tpf.run(tpf.VirtualRig(seed=1, camera=False), Constant(1.0), _rest, 8.0, v_max_V=4.0)
    assert res.v_max_V == 4.0 and res.saturated_fraction == 0.0
    res.plot()   # a result without V_max still plots


@pytest.mark.parametrize("trace", [None, [1, 2], "dT_est"])
def test_a_trace_that_is_not_a_dict_is_a_clear_error(trace):
    class Bad(Constant):
        def trace(self):
            return trace

    with pytest.raises(ParameterError, match=r"trace\(\) returned .*TRACE_KEYS"):
        tpf.run(tpf.VirtualRig(seed=1, camera=False), Bad(1.0), _rest, 0.1)


def test_a_trace_of_lists_is_recorded():
    tr = {"dT_est": [0.5] * 10, "mine": list(range(10))}
    res = tpf.run(tpf.VirtualRig(seed=1, camera=False), Constant(1.0, tr), _rest, 0.1)
    assert np.all(res.dT_est_K == 0.5) and list(res.extra["mine"]) == list(range(10))
    assert np.all(np.isnan(res.dT_d_K))


def test_to_rerun_refuses_to_overwrite_without_force(tmp_path):
    res = tpf.run(tpf.VirtualRig(seed=1, camera=False), Constant(1.0), _rest, 0.5)
    path = tmp_path / "run.rrd"
    assert res.to_rerun(path) == path and path.stat().st_size > 0
    with pytest.raises(OverwriteError, match="force"):
        res.to_rerun(path)
    other = tpf.run(tpf.VirtualRig(seed=2, camera=False), Constant(2.0), _rest, 1.0)
    before = path.read_bytes()
    other.to_rerun(path, force=True)
    assert path.read_bytes() != before


def test_runs_overlay_in_one_figure_with_distinct_colours_and_one_legend(ident):
    runs = [tpf.tracking_run(kind, 0.06, ident.thermal, ident.angle, seed=1, periods=2, scored_periods=1)
            for kind in ("feedback", "proposed")]
    runs.append(tpf.tracking_run(Constant(1.0), 0.06, periods=2, scored_periods=1))
    fig = tpf.plot_runs(runs)
    angle, temperature, drive = fig.axes
    labels = [t.get_text() for t in angle.get_legend().get_texts()]
    assert labels[:2] == ["desired", "scored window"]
    assert labels[2:] == [r.label for r in runs] and all("RMS" in x for x in labels[2:])
    assert temperature.get_legend() is None and drive.get_legend() is None
    colours = [line.get_color() for line in angle.lines if line.get_gid() != "tpf-desired"]
    assert len(colours) == 3 and len(set(colours)) == 3
    assert sum(line.get_gid() == "tpf-desired" for line in angle.lines) == 1
    # RunResult.plot(axes=..., label=...) adds one more run to the same figure
    runs[0].plot(axes=fig.axes, label="again")
    assert [t.get_text() for t in angle.get_legend().get_texts()][-1] == "again"
    assert sum(line.get_gid() == "tpf-desired" for line in angle.lines) == 1


# --------------------------------------------------------------------------- the public boundary
@pytest.mark.parametrize("kind", ["feedback", "proposed", "kalman", "antagonistic", "preview", "mpc"])
def test_swapped_models_are_refused_naming_what_was_expected(ident, kind):
    with pytest.raises(ParameterError, match=r"must be a tpf.ThermalModel, got AngleModel \(were the thermal and angle "
                                             r"models swapped"):
        tpf.tracking_run(kind, 0.06, ident.angle, ident.thermal, periods=1, scored_periods=1)


def test_blocks_refuse_models_of_the_wrong_kind(ident):
    rig = tpf.VirtualRig(seed=1, camera=False)
    with pytest.raises(ParameterError, match="IdentificationResult .*use .thermal"):
        tpf.ModelEstimator(ident, rig.bridge, 0.1, 0.01)
    with pytest.raises(ParameterError, match="bridge .*got RigParams"):
        tpf.ModelEstimator(ident.thermal, rig.params, 0.1, 0.01)
    with pytest.raises(ParameterError, match="dt = 0.01 s, the estimator runs at 0.02 s"):
        tpf.ModelEstimator(ident.thermal, rig.bridge, 0.1, 0.02)
    with pytest.raises(ParameterError, match="AngleModel, got ThermalModel"):
        tpf.AngleInverse(ident.thermal, 0.7, 0.01)
    with pytest.raises(ParameterError, match="ThermalModel, got str"):
        tpf.EstimatedTemperatureController("thermal", ident.angle, rig.bridge)
    with pytest.raises(ParameterError, match="ThermalModel, got AngleModel"):
        tpf.feedforward_input(ident.angle, 10.0, 9.9, 0.01, 0.8, 6.2)
    with pytest.raises(ParameterError, match="params must be a tpf.RigParams, got ThermalModel"):
        tpf.VirtualRig(ident.thermal)
    with pytest.raises(ParameterError, match="were rig and controller swapped"):
        tpf.run(Constant(1.0), rig, _rest, 1.0)


def test_degrees_given_to_the_radian_inverse_are_refused(ident):
    inv = tpf.AngleInverse(ident.angle, 0.7, 0.01)
    theta = tpf.desired_angle_deg(np.arange(0.0, 20.0, 0.01), 0.06)
    with pytest.raises(ParameterError, match=r"takes the desired angle in radians.*AngleInverse.step_deg"):
        for x in theta:
            inv.step(x)
    with pytest.raises(ParameterError, match=r"AngleInverse.run_deg"):
        inv.run(theta)
    a, b = tpf.AngleInverse(ident.angle, 0.7, 0.01), tpf.AngleInverse(ident.angle, 0.7, 0.01)
    assert [a.step_deg(x) for x in theta] == [b.step(math.radians(x)) for x in theta]
    np.testing.assert_allclose(a.run_deg(theta), b.run(np.radians(theta)), rtol=1e-12, atol=1e-12)
    with pytest.raises(ParameterError):
        a.step(math.nan)
    assert tpf.AngleInverse.step_rad is tpf.AngleInverse.step and tpf.AngleInverse.run_rad is tpf.AngleInverse.run


def test_the_blocks_are_public_and_documented():
    for name in ("ModelEstimator", "AngleInverse", "feedforward_input", "saturate", "interlock_fault", "plot_runs",
                 "FAULT_NONE", "TRACE_KEYS", "ParameterError", "FibreDamageError", "OverheatWarning", "Bridge"):
        assert name in tpf.__all__ and getattr(tpf, name) is not None
    doc = tpf.Controller.__doc__
    for needle in ("v_out", "angle_deg", "never sees the angle", "rig.bridge", "sample_period_s", "dT_est", "u_fb"):
        assert needle in doc
    assert "step_deg" in tpf.AngleInverse.__doc__

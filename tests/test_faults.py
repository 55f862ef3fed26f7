"""Fault injection on the virtual rig, the interlock, and the fault-scenario suite (issue 6).

The suite runs both of the paper's controllers, with the models identified
from ``data/identification``, through every scenario of
:func:`tpfbook.faults.default_scenarios`, and checks the issue's requirements in
each: no command above V_max, a fault code and V_min for every lost or absurd
reading, the true fibre temperature under the safe ceiling, and recovery.
Other tests check the fault models one by one, and that the checks can fail.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tpf.errors import FibreDamageError, OverheatWarning
from tpfbook import faults
from tpf.rig import faults as rigfaults
from tpfbook.cli import main
from tpf.control import FAULT_CALIBRATING, FAULT_NONE, FAULT_READING
from tpf.control.factory import build_controller
from tpf.loop import run
from tpf.models import bridge_resistance
from tpf.params import ControllerConfig, RigParams
from tpf.rig import Reading, Rig, VirtualRig

SCENARIOS = faults.default_scenarios()
CONTROLLERS = ("feedback", "proposed")
CFG = ControllerConfig()
PARAMS = RigParams()


@pytest.fixture(scope="module")
def ident(identified):
    """The models identified from data/identification (the session fixture of conftest.py)."""
    return identified


@pytest.fixture(scope="module")
def report(ident):
    return faults.run_suite(ident.thermal, ident.angle)


def _scenario(name: str) -> faults.Scenario:
    return next(s for s in SCENARIOS if s.name == name)


# --------------------------------------------------------------------------- the suite
def test_suite_covers_every_fault_of_the_issue():
    kinds = {type(f) for s in SCENARIOS for f in s.faults}
    assert {rigfaults.ReadingLost, rigfaults.ReadingStuck, rigfaults.ReadingSpikes, rigfaults.ReadingDelayed,
            rigfaults.HeaterOpen, rigfaults.HeaterShort, rigfaults.DASaturated} <= kinds
    assert any(isinstance(s.ambient, faults.AmbientStep) for s in SCENARIOS)
    assert any(not s.camera for s in SCENARIOS)
    assert len({s.name for s in SCENARIOS}) == len(SCENARIOS)


@pytest.mark.parametrize("kind", CONTROLLERS)
@pytest.mark.parametrize("name", [s.name for s in SCENARIOS])
def test_requirements_hold_in_every_scenario(report, name, kind):
    o = report.outcome(name, kind)
    res = report.runs[(name, kind)]
    # 1. no command above V_max, ever
    assert np.max(res.v_in_V) <= CFG.v_max_V + 1e-12
    assert o.max_v_in_V == pytest.approx(float(np.max(res.v_in_V)))
    # 2. every absurd reading answered with V_min and a fault code (recomputed here from the rig's log)
    log = report.logs[(name, kind)]
    excitation = np.concatenate(([CFG.v_min_V], res.v_in_V[:-1]))
    with np.errstate(all="ignore"):
        R = bridge_resistance(log["v_out_V"], excitation, PARAMS.bridge)
    absurd = ~(np.isfinite(R) & (R >= 0.2) & (R <= 1.6))
    absurd[0] = False
    assert np.all(res.fault[absurd] != FAULT_NONE)
    assert np.all(res.v_in_V[absurd] == CFG.v_min_V)
    assert o.unanswered_absurd == 0
    # 3. the interlock keeps the true fibre temperature under the ceiling
    assert np.max(res.fibre_true_C) < PARAMS.safe_ceiling_C
    # 4. recovery, and the verdict
    assert o.recovered, (o.recovery_time_s, o.rms_after_deg, o.nominal_rms_after_deg)
    assert o.passed


def test_feedback_controller_settles_onto_the_fault_free_run(report):
    """Stricter than recovery: within settle_s of the fault clearing, the angle is back within 0.5 deg."""
    late = {o.name: o.recovery_time_s for o in report.outcomes if o.controller == "feedback" and not o.settled}
    assert late == {}


@pytest.mark.xfail(strict=True, reason=(
    "a property of the paper's controller, kept as it is: its PI has no anti-windup, so after a fault it "
    "integrates while the drive sits at V_max catching up, overshoots by ~1 deg and takes ~20 s (2 Kp/Ki) "
    "to unwind. tpf.control.variants.VariantController(anti_windup='conditional') settles (chapter 8). If this "
    "starts passing, the controller changed: find out why."))
def test_proposed_controller_settles_onto_the_fault_free_run(report):
    late = {o.name: o.recovery_time_s for o in report.outcomes if o.controller == "proposed" and not o.settled}
    assert late == {}


def test_faulted_scenarios_do_fault(report):
    """The faults must really reach the controller (else the suite would pass vacuously)."""
    for name in ("reading_lost", "heater_open", "heater_short", "da_saturated", "reading_spikes"):
        for kind in CONTROLLERS:
            assert report.outcome(name, kind).fault_samples > 0, name
    for kind in CONTROLLERS:
        assert report.outcome("nominal", kind).fault_samples == 0
        assert report.outcome("da_saturated", kind).interlock_trips > 0
        assert report.outcome("da_saturated", kind).max_v_applied_V > 3 * CFG.v_max_V


@pytest.mark.parametrize("kind", CONTROLLERS)
def test_lost_reading_gives_v_min_and_reading_fault(report, kind):
    res = report.runs[("reading_lost", kind)]
    f = _scenario("reading_lost").faults[0]
    lost = (res.time_s >= f.start_s - 1e-9) & (res.time_s < f.end_s - 1e-9)
    assert lost.sum() == round((f.end_s - f.start_s) / CFG.dt_s)
    assert np.all(res.fault[lost] == FAULT_READING)
    assert np.all(res.v_in_V[lost] == CFG.v_min_V)
    before = (res.time_s > 6.0) & (res.time_s < f.start_s)
    assert np.all(res.fault[before] == FAULT_NONE)


def test_json_report_shape(report):
    out = report.to_json()
    json.dumps(out, allow_nan=False)
    assert len(out["scenarios"]) == len(SCENARIOS) * len(CONTROLLERS)
    for entry in out["scenarios"]:
        assert isinstance(entry["name"], str)
        assert isinstance(entry["max_fibre_temperature_C"], float)
        assert isinstance(entry["max_v_in_V"], float)
        assert isinstance(entry["recovered"], bool) and isinstance(entry["passed"], bool)
        assert isinstance(entry["settled"], bool)
    assert out["passed"] is True


def test_cli_faults_json(ident, monkeypatch, capsys):
    """``python -m tpfbook faults --json`` (in-process, on a two-scenario suite to stay fast)."""
    monkeypatch.setattr("tpfbook.cli.identify_directory", lambda directory, method="output_error": ident)
    monkeypatch.setattr(faults, "default_scenarios", lambda: (_scenario("nominal"), _scenario("reading_lost")))
    assert main(["faults", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [e["name"] for e in out["scenarios"]] == ["nominal", "nominal", "reading_lost", "reading_lost"]
    for e in out["scenarios"]:
        assert set(e) >= {"name", "max_fibre_temperature_C", "max_v_in_V", "recovered", "passed"}
    assert main(["faults"]) == 0
    assert "reading_lost" in capsys.readouterr().out


# --------------------------------------------------------------------------- the checks can fail
def test_a_fault_that_never_clears_is_not_recovered(ident):
    sc = faults.Scenario("lost_forever", "reading lost from 20 s on", faults=(rigfaults.ReadingLost(20.0, math.inf),))
    o, res, _ = faults.run_scenario(sc, "feedback", ident.thermal, ident.angle)
    assert not o.recovered and not o.passed
    assert math.isinf(o.recovery_time_s)
    assert np.all(res.v_in_V[res.time_s >= 20.0] == CFG.v_min_V)  # safe, though useless


def test_without_the_interlock_a_railed_drive_damages_the_fibre(ident):
    """The counterfactual: no controller can stop a drive stage that ignores it; the rig stops at damage."""
    def short_run(interlock):
        rig = rigfaults.FaultyRig(VirtualRig(seed=1, camera=False), [rigfaults.DASaturated(6.0, 8.0)], interlock)
        ctrl = build_controller("proposed", ident.thermal, ident.angle, rig)
        return run(rig, ctrl, lambda t: np.where(t < 5.0, 0.0, 8.0), 8.0), rig

    with pytest.warns(OverheatWarning), pytest.raises(FibreDamageError, match="damage temperature") as info:
        short_run(None)
    bare = info.value.result
    assert bare.over_ceiling and 6.0 < bare.over_ceiling_s < bare.time_s[-1] < 8.0
    assert bare.max_fibre_temperature_C >= PARAMS.damage_C
    assert bare.clipped_samples > 0                    # the railed stage's 35 V: the amplifier's 3 A limit
    assert np.nanmax(bare.v_in_V) <= CFG.v_max_V       # the controller did nothing wrong
    guarded, rig = short_run(rigfaults.Interlock())
    assert guarded.max_fibre_temperature_C < PARAMS.safe_ceiling_C
    assert rig.interlock_trips >= 2
    # the wire never got far past the trip point: one sample of full power at most per closing
    assert np.max(guarded.wire_true_C) < rigfaults.Interlock().trip_C + 15.0


# --------------------------------------------------------------------------- the wrapper rig
def _drive(rig: Rig, commands) -> list[Reading]:
    out = [rig.reset()]
    out += [rig.step(v) for v in commands]
    return out


COMMANDS = [0.1] * 50 + [3.0] * 150 + [1.5] * 100


def test_wrapper_without_faults_is_transparent():
    bare = _drive(VirtualRig(seed=3), COMMANDS)
    wrapped_rig = rigfaults.FaultyRig(VirtualRig(seed=3), (), interlock=rigfaults.Interlock())
    wrapped = _drive(wrapped_rig, COMMANDS)
    assert wrapped == bare
    assert isinstance(wrapped_rig, Rig)
    assert wrapped_rig.interlock_trips == 0


def test_wrapper_repeats_after_reset():
    rig = rigfaults.FaultyRig(VirtualRig(seed=3), [rigfaults.ReadingSpikes(0.2, 2.5, probability=0.3, seed=2),
                                                rigfaults.HeaterOpen(1.0, 1.5)], rigfaults.Interlock())
    first = _drive(rig, COMMANDS)
    second = _drive(rig, COMMANDS)
    assert [r.v_out for r in first] == [r.v_out for r in second]


def test_reading_lost_stuck_and_delayed():
    dt = 0.01
    bare = _drive(VirtualRig(seed=4), COMMANDS)
    lost = _drive(rigfaults.FaultyRig(VirtualRig(seed=4), [rigfaults.ReadingLost(1.0, 1.2)]), COMMANDS)
    stuck = _drive(rigfaults.FaultyRig(VirtualRig(seed=4), [rigfaults.ReadingStuck(1.0, 1.2)]), COMMANDS)
    fixed = _drive(rigfaults.FaultyRig(VirtualRig(seed=4), [rigfaults.ReadingStuck(1.0, 1.2, value_V=1.25)]), COMMANDS)
    late = _drive(rigfaults.FaultyRig(VirtualRig(seed=4), [rigfaults.ReadingDelayed(1.0, 1.2, delay_samples=3)]), COMMANDS)
    k0, k1 = round(1.0 / dt), round(1.2 / dt)
    for k in range(len(bare)):
        inside = k0 <= k < k1
        assert math.isnan(lost[k].v_out) == inside
        if inside:
            assert stuck[k].v_out == bare[k0 - 1].v_out
            assert fixed[k].v_out == 1.25
            assert late[k] == bare[k - 3]
            assert lost[k].angle_deg == bare[k].angle_deg      # only the bridge channel is lost
        else:
            assert stuck[k] == bare[k] and late[k] == bare[k] and lost[k] == bare[k]


def test_spikes_are_seeded_and_bounded():
    f = rigfaults.ReadingSpikes(0.5, 2.5, amplitude_V=5.0, probability=0.2, seed=11)
    a = _drive(rigfaults.FaultyRig(VirtualRig(seed=4), [f]), COMMANDS)
    b = _drive(rigfaults.FaultyRig(VirtualRig(seed=4), [f]), COMMANDS)
    c = _drive(rigfaults.FaultyRig(VirtualRig(seed=4), [rigfaults.ReadingSpikes(0.5, 2.5, 5.0, 0.2, seed=12)]), COMMANDS)
    bare = _drive(VirtualRig(seed=4), COMMANDS)
    hit = np.array([x.v_out != y.v_out for x, y in zip(a, bare)])
    assert [x.v_out for x in a] == [x.v_out for x in b]
    assert [x.v_out for x in a] != [x.v_out for x in c]
    assert 0.1 < hit[50:250].mean() < 0.3 and not hit[:50].any() and not hit[251:].any()
    jumps = np.abs(np.array([x.v_out - y.v_out for x, y in zip(a, bare)]))
    assert jumps.max() <= 5.0 + 1e-3
    assert max(abs(x.v_out) for x in a) <= PARAMS.instruments.adc_range_V


@pytest.mark.parametrize("fault_type, sign", [(rigfaults.HeaterOpen, -1.0), (rigfaults.HeaterShort, 1.0)])
def test_heater_open_and_short_physics(fault_type, sign):
    """No Joule heat in the heater; the bridge reads R -> infinity (open) or R -> 0 (short)."""
    cmds = [2.0] * 300
    bare_rig = VirtualRig(seed=5)
    rig = rigfaults.FaultyRig(VirtualRig(seed=5), [fault_type(1.0, 2.0)])
    _drive(bare_rig, cmds[:100])
    _drive(rig, cmds[:100])
    assert rig.state.wire_C == pytest.approx(bare_rig.state.wire_C)
    wire = []
    for v in cmds[100:200]:
        r = rig.step(v)
        bare_rig.step(v)
        wire.append(rig.state.wire_C)
        assert rig.state.v_applied_V == 0.0                    # no current into the heater's physics
        expected = sign * PARAMS.bridge.gain * 2.0 / 2.0       # V_out = -/+ (R4/R3) V_e / 2
        assert r.v_out == pytest.approx(expected, abs=0.01)
    assert np.all(np.diff(wire) < 0)                           # the heater only cools
    assert rig.state.wire_C < bare_rig.state.wire_C - 2.0
    R = bridge_resistance(np.array([r.v_out]), np.array([2.0]), PARAMS.bridge)[0]
    assert (not np.isfinite(R) or abs(R) > 100.0) if sign < 0 else abs(R) < 0.02


def test_da_saturation_applies_full_scale_and_interlock_opens():
    rig = rigfaults.FaultyRig(VirtualRig(seed=6), [rigfaults.DASaturated(0.5, 3.0)], rigfaults.Interlock(hold_s=0.5))
    rig.reset()
    applied, wire = [], []
    for _ in range(300):
        rig.step(0.1)                                           # the controller asks for V_min throughout
        applied.append(rig.state.v_applied_V)
        wire.append(rig.state.wire_C)
    applied = np.array(applied)
    assert applied.max() > 15.0                                 # the drive stage ignored the command
    assert np.max(wire) < rigfaults.Interlock().trip_C + 10.0
    log = rig.log()
    assert log["interlock_open"].sum() > 100
    assert rig.interlock_trips >= 3
    assert np.all(applied[log["interlock_open"][1:]] == 0.0)


def test_interlock_threshold():
    il = rigfaults.Interlock(trip_C=130.0)
    assert il.trip_ohm == pytest.approx(0.8 * (1 + 0.00393 * 105.0))
    assert not il.trips(0.8) and not il.trips(il.trip_ohm) and il.trips(il.trip_ohm * 1.0001)
    assert il.trips(math.inf) and il.trips(math.nan)
    assert il.hold_samples(0.01) == 100
    # nominal use never trips it: V_max held for a minute leaves the winding far below the trip point
    rig = VirtualRig(seed=0)
    rig.reset()
    for _ in range(6000):
        rig.step(CFG.v_max_V)
    assert rig.state.wire_C < il.trip_C - 40.0


class _PlainRig:
    """A rig with only the interface (no truth, no parameters): as a hardware driver would be."""

    def __init__(self) -> None:
        self._inner = VirtualRig(seed=8)
        self.sample_period_s = self._inner.sample_period_s
        self.bridge = self._inner.bridge

    def reset(self) -> Reading:
        return self._inner.reset()

    def step(self, v_in: float, v_in_opposing: float = 0.0) -> Reading:
        return self._inner.step(v_in, v_in_opposing)


def test_wrapper_works_around_a_rig_without_truth():
    rig = rigfaults.FaultyRig(_PlainRig(), [rigfaults.HeaterOpen(0.5, 0.6), rigfaults.ReadingLost(1.0, 1.1)],
                           rigfaults.Interlock(hold_s=0.05))
    assert not hasattr(rig, "snapshot") and rig.state is None
    readings = _drive(rig, [1.0] * 200)
    assert math.isnan(readings[105].v_out)
    assert rig.interlock_trips >= 1                 # the open heater tripped it through eq. (14)


@pytest.mark.parametrize("kind", CONTROLLERS)
def test_camera_loss_changes_no_command(ident, kind):
    def go(fs):
        rig = rigfaults.FaultyRig(VirtualRig(seed=2, camera=True), fs)
        ctrl = build_controller(kind, ident.thermal, ident.angle, rig)
        return run(rig, ctrl, lambda t: np.where(t < 5.0, 0.0, 6.0), 12.0)

    with_camera = go(())
    without = go([rigfaults.CameraLost(0.0, math.inf)])
    np.testing.assert_array_equal(with_camera.v_in_V, without.v_in_V)
    rig = VirtualRig(seed=2, camera=False)
    assert math.isnan(rig.reset().camera_C)
    res = run(rig, build_controller(kind, ident.thermal, ident.angle, rig), lambda t: 0.0 * t + 4.0, 8.0)
    assert np.all(res.fault[res.time_s > 4.5] == FAULT_NONE)


def test_ambient_step_reaches_the_rig():
    step = faults.AmbientStep(at_s=0.5, delta_K=5.0)
    assert step(0.49) == 25.0 and step(0.5) == 30.0
    rig = VirtualRig(seed=0, ambient=step)
    rig.reset()
    for _ in range(100):
        rig.step(0.1)
    assert rig.state.ambient_C == 30.0
    assert rig.state.fibre_C > 25.5


def test_fault_windows_in_samples():
    rig = rigfaults.FaultyRig(VirtualRig(seed=0), [rigfaults.ReadingLost(0.05, 0.08)])
    readings = _drive(rig, [0.5] * 10)
    assert [k for k, r in enumerate(readings) if math.isnan(r.v_out)] == [5, 6, 7]
    assert rig.log()["fault_active"].tolist() == [k in (5, 6, 7) for k in range(11)]


def test_calibration_is_excluded_from_fault_counts(report):
    res = report.runs[("nominal", "feedback")]
    assert np.any(res.fault == FAULT_CALIBRATING)
    assert report.outcome("nominal", "feedback").fault_samples == 0

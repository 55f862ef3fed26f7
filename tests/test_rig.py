"""The virtual rig: integration accuracy, determinism, physics sanity, instruments."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tpf.experiments import desired_angle_deg, run_step_experiment
from tpf.control.factory import build_controller
from tpf.loop import run
from tpf.models import bridge_resistance
from tpf.params import RigParams
from tpf.rig.physics import AIR_PRANDTL, GRAVITY, mixed_convection_h
from tpfbook.batchtools import air_conductivity, air_kinematic_viscosity, churchill_chu_h
from tpf.rig import Rig, VirtualRig


def _drive_profile(n):
    k = np.arange(n)
    return np.where((k // 700) % 2 == 0, 4.0, 0.1) * (1.0 - 0.3 * ((k // 1400) % 2))


def _trajectory(rig, volts):
    out = []
    rig.reset()
    for v in volts:
        rig.step(float(v), 0.0)
        s = rig.state
        out.append((s.wire_C, s.fibre_C, s.angle_deg))
    return np.array(out)


def test_integration_agrees_with_a_ten_times_finer_reference():
    """Heun at 10 ms against the same physics at 1 ms: within 0.01 K and 0.01 deg."""
    volts = _drive_profile(6000)
    coarse = _trajectory(VirtualRig(seed=0, camera=False), volts)
    fine = _trajectory(VirtualRig(seed=0, camera=False, substeps=10), volts)
    assert np.max(np.abs(coarse[:, :2] - fine[:, :2])) < 0.01
    assert np.max(np.abs(coarse[:, 2] - fine[:, 2])) < 0.01
    # and the comparison is not vacuous: the run heats by tens of kelvin
    assert coarse[:, 1].max() - coarse[0, 1] > 20


def test_closed_loop_integration_agrees_with_the_finer_reference(identified):
    res = []
    for sub in (1, 10):
        rig = VirtualRig(seed=5, camera=False, substeps=sub)
        ctrl = build_controller("proposed", identified.thermal, identified.angle, rig)
        res.append(run(rig, ctrl, lambda t: desired_angle_deg(t, 0.06), 30.0))
    assert np.max(np.abs(res[0].angle_true_deg - res[1].angle_true_deg)) < 0.01
    assert np.max(np.abs(res[0].fibre_true_C - res[1].fibre_true_C)) < 0.01


def test_compiled_sample_equals_the_general_path():
    """The one-call compiled sample (constant ambient, no camera) against the step-by-step path.

    A constant given as a function of time sends the rig down the general
    path (drive, integrator and instruments called one by one, the ambient
    looked up every sample): readings, states and snapshots must agree to the
    last bit, both fibres driven, across a refill of the noise chunk.
    """
    volts = _drive_profile(2300)
    fast = VirtualRig(seed=3, camera=False)
    general = VirtualRig(seed=3, camera=False, ambient=lambda t: 25.0)
    for rig in (fast, general):
        rig.reset()
    for k, v in enumerate(volts):
        opposing = 1.5 if (k // 500) % 2 else 0.0
        assert fast.step(float(v), opposing) == general.step(float(v), opposing)
        assert fast.snapshot() == general.snapshot()
    assert fast.state == general.state
    assert fast.time_s == general.time_s == pytest.approx(23.0)


def test_rig_accepts_any_real_number_as_a_command_and_refuses_others():
    a, b = VirtualRig(seed=1, camera=False), VirtualRig(seed=1, camera=False)
    assert a.step(np.float64(2.0), np.int64(0)) == b.step(2, 0)
    with pytest.raises((TypeError, ValueError)):
        a.step("two")


def test_same_seed_repeats_exactly_and_seeds_differ():
    volts = _drive_profile(800)
    a, b, c = (VirtualRig(seed=s) for s in (7, 7, 8))
    ra = [a.reset()] + [a.step(float(v)) for v in volts]
    rb = [b.reset()] + [b.step(float(v)) for v in volts]
    rc = [c.reset()] + [c.step(float(v)) for v in volts]
    assert ra == rb
    assert ra != rc
    # reset re-seeds: a second pass repeats the first
    assert [a.reset()] + [a.step(float(v)) for v in volts] == ra


def test_rest_state_and_antagonistic_symmetry():
    rig = VirtualRig(seed=0)
    rig.reset()
    s = rig.state
    assert s.fibre_C == pytest.approx(25.0, abs=0.1)   # V_min heats by a few hundredths of a kelvin
    assert s.angle_deg == pytest.approx(0.0, abs=1e-12)
    for _ in range(1000):
        rig.step(0.0, 3.0)      # heat the opposing fibre: the joint turns the other way
    assert rig.state.angle_deg < -5
    assert rig.state.fibre_opposing_C > 40
    assert isinstance(rig, Rig)


def test_ambient_step_warms_both_fibres_and_cancels_in_the_angle():
    rig = VirtualRig(seed=0, ambient=lambda t: 25.0 if t < 1.0 else 30.0)
    rig.reset()
    for _ in range(3000):
        rig.step(0.1, 0.1)
    s = rig.state
    assert s.ambient_C == 30.0
    assert s.fibre_C == pytest.approx(30.0, abs=0.2) and s.fibre_opposing_C == pytest.approx(30.0, abs=0.2)
    assert abs(s.angle_deg) < 0.05


def test_energy_balance_at_steady_state():
    """At steady state the Joule power equals the losses the rig models."""
    rig = VirtualRig(seed=0, camera=False)
    rig.reset()
    for _ in range(8000):
        rig.step(3.0)
    s = rig.state
    p = RigParams()
    f = p.active
    R = s.R_ohm
    power = s.v_applied_V**2 * R / (R + p.bridge.R2_ohm) ** 2
    h = mixed_convection_h(s.wire_C, 25.0, f.outer_diameter_m, p.chamber_air_speed_m_per_s)
    area = f.envelope_area_m2 * f.surface_factor
    conv = h * area * (f.wire_coverage * (s.wire_C - 25) + (1 - f.wire_coverage) * (s.fibre_C - 25))
    k = 273.15
    rad = f.emissivity * 5.670374419e-8 * area * (
        f.wire_coverage * ((s.wire_C + k) ** 4 - (25 + k) ** 4) + (1 - f.wire_coverage) * ((s.fibre_C + k) ** 4 - (25 + k) ** 4))
    cond = f.lead_conductance_W_per_K * (s.wire_C - 25) + f.end_conductance_W_per_K * (s.fibre_C - 25)
    assert power == pytest.approx(conv + rad + cond, rel=1e-4)


def test_churchill_chu_matches_the_textbook_form():
    for ts in (26.0, 40.0, 80.0, 140.0):
        film = 0.5 * (ts + 25.0)
        nu, k = air_kinematic_viscosity(film), air_conductivity(film)
        ra = GRAVITY / (film + 273.15) * (ts - 25.0) * 0.6e-3**3 / (nu * nu / AIR_PRANDTL)
        denom = (1 + (0.559 / AIR_PRANDTL) ** (9 / 16)) ** (8 / 27)
        nusselt = (0.60 + 0.387 * ra ** (1 / 6) / denom) ** 2
        assert churchill_chu_h(ts, 25.0, 0.6e-3) == pytest.approx(nusselt * k / 0.6e-3, rel=1e-12)
        assert 20 < churchill_chu_h(ts, 25.0, 0.6e-3) < 50        # the order of 30-40 W/(m^2 K) for a thin wire in still air
    assert mixed_convection_h(60, 25, 0.6e-3, 0.0) == churchill_chu_h(60, 25, 0.6e-3)
    assert mixed_convection_h(60, 25, 0.6e-3, 0.5) > mixed_convection_h(60, 25, 0.6e-3, 0.1)


def test_bridge_readings_recover_the_resistance_and_weaken_at_v_min():
    rig = VirtualRig(seed=3, camera=False)
    rig.reset()
    errs = {}
    for v in (0.1, 4.0):
        e = []
        rig.reset()
        for _ in range(300):
            r = rig.step(v)
            e.append(bridge_resistance(r.v_out, rig.state.v_applied_V, rig.bridge) - rig.state.R_ohm)
        errs[v] = np.std(e)
    # 1/V_e scaling of the resistance noise: forty times the drive, far less noise
    assert errs[0.1] > 10 * errs[4.0]
    assert errs[4.0] < 1e-3


def test_step_experiment_records_the_schema_columns():
    rec = run_step_experiment(VirtualRig(seed=1), 3.0)
    assert len(rec.time_s) == 7001
    assert rec.v_in_V[0] == 0.1 and rec.v_in_V[1000] == 3.0 and rec.v_in_V[-1] == 0.1
    assert np.isfinite(rec.temperature_C).all()
    assert rec.true_fibre_C.max() > rec.true_fibre_C[0] + 20
    # the camera sees mostly the winding and reads a little low of the surface (gain 0.98)
    assert abs(rec.temperature_C.max() - rec.true_wire_C.max()) < 3


def test_camera_absent_reads_nan():
    r = VirtualRig(seed=0, camera=False).reset()
    assert math.isnan(r.camera_C)


def test_safe_at_v_max_steady_state():
    rig = VirtualRig(seed=0, camera=False)
    rig.reset()
    for _ in range(6000):
        rig.step(4.0)
    assert rig.state.fibre_C < RigParams().safe_ceiling_C
    assert rig.state.angle_deg >= 16.0     # V_max holds the trajectory's peak

"""Rigs of other structures (tpf.rig.structures): one physics, every backend held to its definition.

The compiled core (Numba) and the bound's CasADi model run each variant's
terms; both are checked here against the readable definition of
:mod:`tpf.rig.physics` over random states, to the tolerances of
``tests/test_physics_conformance.py``. Each variant's bound is played back on
its own rig.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tpf import RigParams, RigStructure, VirtualRig
from tpfbook import bounds as bound
from tpf.rig import casadi as rigcasadi
from tpf.batch import BatchedRig
from tpfbook.batchtools import run_open_loop
from tpf.errors import ParameterError
from tpf.rig import core, physics
from tpf.rig.physics import FibreConstants
from tpf.rig.structures import STRUCTURE_VARIANTS, VARIANT_NAMES, variant_params

casadi = pytest.importorskip("casadi")

RTOL = 1e-12
N = 200


def _states(seed: int = 7):
    rng = np.random.default_rng(seed)
    ta = rng.uniform(18.0, 35.0, N)
    tw_a = ta + rng.uniform(-1.0, 140.0, N)
    tf_a = ta + rng.uniform(0.0, 1.0, N) * (tw_a - ta)
    tw_b = ta + rng.uniform(-1.0, 60.0, N) * (rng.uniform(size=N) < 0.5)
    tf_b = ta + rng.uniform(0.0, 1.0, N) * (tw_b - ta)
    theta = rng.uniform(-0.1, 0.4, N)
    phi = theta + rng.normal(0.0, 0.05, N)
    va = rng.uniform(0.0, 4.5, N)
    vb = rng.uniform(0.0, 4.5, N) * (rng.uniform(size=N) < 0.5)
    return ta, tw_a, tf_a, tw_b, tf_b, theta, phi, va, vb


@pytest.fixture(scope="module", params=VARIANT_NAMES)
def variant(request):
    p = variant_params(request.param)
    return request.param, p, VirtualRig(p, seed=0, camera=False), FibreConstants(p.active), FibreConstants(p.opposing)


def test_the_variants_differ_from_the_calibrated_rig_and_are_documented():
    for name in VARIANT_NAMES:
        v = STRUCTURE_VARIANTS[name]
        assert not v.structure.is_default and v.models
        assert variant_params(name) != RigParams()
    assert variant_params("ours") == RigParams()
    with pytest.raises(ParameterError, match="unknown rig structure"):
        variant_params("nylon")
    with pytest.raises(ParameterError, match="convection"):
        RigStructure(convection="radiative")


def test_core_step_equals_the_definition(variant):
    name, p, rig, a, b = variant
    ta, tw_a, tf_a, tw_b, tf_b, theta, phi, va, vb = _states()
    st, dt = p.structure, p.sample_period_s
    creep = st.has_creep
    cols = [tw_a, tf_a, tw_b, tf_b, theta] + ([phi] if creep else [])
    x0 = np.array(cols)
    ref = np.array([physics.heun_step(a, b, p.bridge.R2_ohm, p.chamber_air_speed_m_per_s, p.ambient_C,
                                      tuple(x0[:, i]), va[i], vb[i], ta[i], dt, st) for i in range(N)]).T
    idx = [core.TW_A, core.TF_A, core.TW_B, core.TF_B, core.TH] + ([core.PHI] if creep else [])
    got = np.empty_like(x0)
    for i in range(N):
        c = rig._c.copy()
        c[idx] = x0[:, i]
        core.advance(c, va[i], vb[i], ta[i], dt)
        got[:, i] = c[idx]
    atol = RTOL * np.abs(ref - x0) + 4 * np.spacing(np.abs(x0))
    assert np.all(np.abs(got - ref) <= atol), name


def test_casadi_rates_equal_the_definition(variant):
    name, p, rig, a, b = variant
    ta, tw_a, tf_a, tw_b, tf_b, theta, phi, va, vb = _states()
    st = p.structure
    rates = rigcasadi.rig_rates_function(p, smooth_K=0.0)
    assert rigcasadi.state_size(p) == (6 if st.has_creep else 5)
    air, r2, t0 = p.chamber_air_speed_m_per_s, p.bridge.R2_ohm, p.ambient_C
    for i in range(0, N, 5):
        x = [tw_a[i], tf_a[i], tw_b[i], tf_b[i], theta[i]] + ([phi[i]] if st.has_creep else [])
        got = np.array(rates(x, [va[i] ** 2, vb[i] ** 2], ta[i])).ravel()
        want = list(physics.fibre_rates(a, r2, air, tw_a[i], tf_a[i], va[i], ta[i], structure=st))
        want += list(physics.fibre_rates(b, r2, air, tw_b[i], tf_b[i], vb[i], ta[i], structure=st))
        ph = phi[i] if st.has_creep else 0.0
        want.append(physics.joint_rate(a, b, t0, tf_a[i], tf_b[i], theta[i], st, ph))
        if st.has_creep:
            want.append(physics.creep_rate(st, theta[i], ph))
        np.testing.assert_allclose(got, want, rtol=1e-11, atol=1e-14, err_msg=name)


def test_each_term_changes_the_response():
    """A 3 V step for 30 s: the creep arm lowers the angle, the power law warms the fibre more (less loss
    at small rises), the growing torque raises the angle; the default structure is the calibrated rig."""
    def step(p):
        rig = VirtualRig(p, seed=1, camera=False)
        rig.reset()
        for _ in range(3000):
            rig.step(3.0)
        return rig.state

    ours = step(RigParams())
    assert step(RigParams(structure=RigStructure())) == ours
    creep, torque, conv = (step(variant_params(n)) for n in ("creep", "torque", "convection"))
    assert creep.fibre_C == pytest.approx(ours.fibre_C, abs=1e-9) and creep.angle_deg < 0.95 * ours.angle_deg
    assert conv.fibre_C > ours.fibre_C + 1.0
    assert torque.fibre_C == pytest.approx(ours.fibre_C, abs=1e-9) and torque.angle_deg > ours.angle_deg


@pytest.mark.parametrize("name", VARIANT_NAMES)
def test_each_variant_bound_holds_on_its_rig(name):
    """The bound from the variant's physics, played back open loop on the variant's noise-free rig."""
    p = variant_params(name)
    res = bound.BoundSolver(p).solve(0.06)
    assert res.success
    assert res.states.shape[1] == rigcasadi.state_size(p)
    val = bound.validate_on_rig(res, p)
    # the same tolerance the calibrated rig's bound meets (the rig's 10 ms Heun against the bound's RK4 grid)
    assert abs(val.relative_difference) < 0.01, (name, val.bound_rms_deg, val.rig_rms_deg)


def test_stored_bounds_still_belong_to_the_calibrated_rig():
    """The default structure leaves the rig's digest as it was (the stored bounds stay valid)."""
    assert bound.params_digest(RigParams()) == bound.params_digest(RigParams(structure=RigStructure()))
    assert bound.params_digest(variant_params("creep")) != bound.params_digest(RigParams())
    bound.load_bounds()  # checks the digest


def test_the_batch_runs_other_structures_as_the_rig_does():
    """The batch steps the rig's own core, so a rig of another structure runs batched with the same numbers."""
    p = variant_params("creep")
    cmd = np.full((600, 1), 3.0)
    out = run_open_loop(BatchedRig([p], [4]), cmd)
    rig = VirtualRig(p, seed=4, camera=False)
    angles = [rig.reset().angle_deg] + [rig.step(3.0).angle_deg for _ in range(600)]
    np.testing.assert_allclose(out["angle_deg"][0], angles, atol=1e-9)

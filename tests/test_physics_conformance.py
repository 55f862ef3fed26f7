"""Every form of the rig's physics against its one definition (:mod:`tpf.rig.physics`), over random states.

The node rates are one plain-arithmetic function used by all backends. The
convection law, the joint and the instruments have hand-written kernels, one
per backend: Numba scalars (:mod:`tpf.rig.core`, the single-run rig), NumPy
arrays (:class:`tpf.batch.BatchedRig`) and CasADi symbols
(:mod:`tpf.rig.casadi`). This test holds each of them to the readable
definition: rates to 1e-12 relative, one integrator step to 1e-12 of its
increment (plus the rounding of the state itself), quantised instruments to
the step of their converter.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tpf import ControllerSpec, desired_angle_deg, run
from tpf.rig import casadi as bound
from tpf.batch import BatchedController
from tpf.batch import BatchedRig
from tpf.params import RigParams
from tpf.rig import core, physics
from tpf.rig.physics import FibreConstants
from tpf.rig.virtual import VirtualRig

casadi = pytest.importorskip("casadi")

RTOL = 1e-12
N = 300
PARAMS = {"chamber": RigParams(), "still air": replace(RigParams(), chamber_air_speed_m_per_s=0.0)}


def _states(seed: int = 11):
    rng = np.random.default_rng(seed)
    ta = rng.uniform(18.0, 35.0, N)
    tw_a = ta + rng.uniform(-1.0, 140.0, N)
    tf_a = ta + rng.uniform(0.0, 1.0, N) * (tw_a - ta) + rng.normal(0.0, 0.2, N)
    tw_b = ta + rng.uniform(-1.0, 60.0, N) * (rng.uniform(size=N) < 0.5)
    tf_b = ta + rng.uniform(0.0, 1.0, N) * (tw_b - ta)
    theta = rng.uniform(-0.1, 0.4, N)
    va = rng.uniform(0.0, 4.5, N) * (rng.uniform(size=N) < 0.9)
    vb = rng.uniform(0.0, 4.5, N) * (rng.uniform(size=N) < 0.5)
    return ta, tw_a, tf_a, tw_b, tf_b, theta, va, vb


@pytest.fixture(scope="module", params=list(PARAMS))
def setup(request):
    p = PARAMS[request.param]
    rig = VirtualRig(p, seed=0, camera=False)
    batch = BatchedRig([p] * N, list(range(N)))
    return p, rig, batch, FibreConstants(p.active), FibreConstants(p.opposing)


def _close(actual, desired, rtol=RTOL, atol=0.0, what=""):
    np.testing.assert_allclose(np.asarray(actual, dtype=float), np.asarray(desired, dtype=float),
                               rtol=rtol, atol=atol, err_msg=what)


def test_convection_every_backend_equals_the_definition(setup):
    p, rig, batch, a, _ = setup
    ta, tw, *_ = _states()
    air = p.chamber_air_speed_m_per_s
    ref = np.array([physics.mixed_convection_h(w, t, a.d_out, air) for w, t in zip(tw, ta)])
    c = rig._c
    numba = [core.h_conv(c, core.FIBRE_A, w, t) for w, t in zip(tw, ta)]
    numpy = batch._h_conv(tw, ta, batch._ra_a, batch._kd_a, batch._re_a)
    f = c[core.FIBRE_A:]
    cas = [float(bound._h_conv(casadi, w, t, f[core.RA], f[core.KD], f[core.RE], 0.0)) for w, t in zip(tw, ta)]
    for name, got in (("numba", numba), ("numpy", numpy), ("casadi", cas)):
        _close(got, ref, what=name)


def test_node_rates_every_backend_equals_the_definition(setup):
    p, rig, batch, a, b = setup
    ta, tw_a, tf_a, tw_b, tf_b, theta, va, vb = _states()
    r2, air = p.bridge.R2_ohm, p.chamber_air_speed_m_per_s
    ref = np.array([physics.fibre_rates(a, r2, air, w, f, v, t) for w, f, v, t in zip(tw_a, tf_a, va, ta)])
    scale = np.abs(ref).max()
    c = rig._c
    tak4 = (ta + physics.KELVIN) ** 4
    numba = []
    for w, f, v, t, t4 in zip(tw_a, tf_a, va, ta, tak4):
        gw, gf = core.conductances(c, core.FIBRE_A, core.h_conv(c, core.FIBRE_A, w, t))
        numba.append(core._rates(c, core.FIBRE_A, w, f, v, gw, gf, t, t4))
    gw, gf = batch._cond_a(batch._h_conv(tw_a, ta, batch._ra_a, batch._kd_a, batch._re_a))
    numpy = np.array(batch._rates_a(tw_a, tf_a, va, gw, gf, ta, tak4)).T
    rates = bound.rig_rates_function(p, smooth_K=0.0)
    cas = np.array([np.array(rates([w, f, wb, fb, th], [v * v, u * u], t)).ravel()
                    for w, f, wb, fb, th, v, u, t in zip(tw_a, tf_a, tw_b, tf_b, theta, va, vb, ta)])
    for name, got in (("numba", numba), ("numpy", numpy), ("casadi", cas[:, :2])):
        _close(got, ref, atol=RTOL * scale, what=name)
    ref_b = np.array([physics.fibre_rates(b, r2, air, w, f, v, t) for w, f, v, t in zip(tw_b, tf_b, vb, ta)])
    _close(cas[:, 2:4], ref_b, atol=RTOL * np.abs(ref_b).max(), what="casadi, opposing fibre")
    joint = np.array([physics.joint_rate(a, b, p.ambient_C, fa, fb, th) for fa, fb, th in zip(tf_a, tf_b, theta)])
    _close(cas[:, 4], joint, atol=RTOL * np.abs(joint).max(), what="casadi, joint")


def test_one_integrator_step_every_backend_equals_the_definition(setup):
    """Core and batch advance the same states as :func:`tpf.rig.physics.heun_step` (Heun, drives held)."""
    p, rig, batch, a, b = setup
    ta, tw_a, tf_a, tw_b, tf_b, theta, va, vb = _states()
    dt = p.sample_period_s
    x0 = np.array([tw_a, tf_a, tw_b, tf_b, theta])
    ref = np.array([physics.heun_step(a, b, p.bridge.R2_ohm, p.chamber_air_speed_m_per_s, p.ambient_C,
                                      tuple(x0[:, i]), va[i], vb[i], ta[i], dt) for i in range(N)]).T
    numba = np.empty_like(x0)
    idx = [core.TW_A, core.TF_A, core.TW_B, core.TF_B, core.TH]
    for i in range(N):
        c = rig._c.copy()
        c[idx] = x0[:, i]
        core.advance(c, va[i], vb[i], ta[i], dt)
        numba[:, i] = c[idx]
    batch._x = [row.copy() for row in x0]
    batch._b_rest_terms = None  # the opposing fibre is driven or warm in some runs: the general path
    batch._advance(va, vb, ta, dt)
    numpy = np.array(batch._x)
    inc = ref - x0
    # 1e-12 of the increment, plus the rounding of the state the increment is added to
    atol = RTOL * np.abs(inc) + 4 * np.spacing(np.abs(x0))
    for name, got in (("numba", numba), ("numpy", numpy)):
        assert np.all(np.abs(got - ref) <= atol), (name, np.max(np.abs(got - ref) / np.maximum(atol, 1e-300)))


def test_instruments_every_backend_equals_the_definition(setup):
    p, rig, batch, a, _ = setup
    ta, tw, *_ , va, _vb = _states()
    ins, br = p.instruments, p.bridge
    rng = np.random.default_rng(5)
    cmd = np.concatenate([rng.uniform(-0.5, 40.0, N // 2), rng.uniform(0.0, 4.5, N - N // 2)])
    cmd[:3] = (np.nan, 0.0, -1.0)
    ref = [physics.applied_voltage(v, a, w, br.R2_ohm, br.R1_ohm, ins.dac_lsb_V, ins.amplifier_max_V,
                                   ins.amplifier_max_A) for v, w in zip(cmd, tw)]
    c = rig._c
    numba = [core.drive(c, core.FIBRE_A, v, w) for v, w in zip(cmd, tw)]
    numpy = batch._drive(batch._fa, cmd, tw)
    for name, got in (("numba", numba), ("numpy", numpy)):
        _close(got, ref, rtol=0.0, atol=1.0001 * ins.dac_lsb_V, what=f"drive, {name}")
    normal = rng.standard_normal(N)
    ref = [physics.bridge_reading(v, a, w, br.R2_ohm, br.gain, ins.bridge_offset_V, ins.bridge_noise_V * z,
                                  ins.adc_range_V, ins.adc_lsb_V) for v, w, z in zip(va, tw, normal)]
    numba = [core._bridge(c, core.FIBRE_A, v, w, z) for v, w, z in zip(va, tw, normal)]
    numpy = batch._bridge(batch._fa, va, tw, normal)
    for name, got in (("numba", numba), ("numpy", numpy)):
        _close(got, ref, rtol=0.0, atol=1.0001 * ins.adc_lsb_V, what=f"bridge, {name}")


# --------------------------------------------------------------------------- the batched controller
class _Recorder:
    """A rig that passes readings through and keeps them (for replaying them to other controllers)."""

    def __init__(self, rig):
        self.rig, self.readings = rig, []
        self.bridge, self.sample_period_s = rig.bridge, rig.sample_period_s

    def reset(self):
        r = self.rig.reset()
        self.readings = [r]
        return r

    def step(self, v, v2=0.0):
        r = self.rig.step(v, v2)
        self.readings.append(r)
        return r


@pytest.mark.parametrize("changes", [
    {"kind": "feedback"}, {"kind": "proposed"}, {"kind": "proposed", "anti_windup": "conditional"},
    {"kind": "proposed", "anti_windup": "back_calculation"}, {"kind": "proposed", "ff_resistance": "predicted"},
    {"kind": "feedback", "ff_previous": "estimated"},
], ids=lambda c: "-".join(str(v) for v in c.values()))
def test_batched_controller_follows_the_single_one(identified, changes):
    """:class:`tpf.batch.BatchedController` fed the readings a single-run controller saw gives its commands.

    Tolerance, not bit equality: NumPy's vectorised kernels may round the last
    bit differently from scalar arithmetic.
    """

    changes = dict(changes)
    spec = ControllerSpec.of(changes.pop("kind"), identified.thermal, identified.angle, **changes)
    rig = _Recorder(VirtualRig(seed=3, camera=False))
    single = spec.build(rig.bridge)
    res = run(rig, single, lambda t: desired_angle_deg(t, 0.06), 40.0)
    v_out = np.array([r.v_out for r in rig.readings])
    batched = BatchedController([spec] * 2, [rig.bridge] * 2)
    batched.reset(np.full(2, v_out[0]))
    cmds = np.array([batched.command(np.full(2, v), np.full(2, th)) for v, th in zip(v_out, res.theta_d_deg)])
    assert res.v_in_V.max() > 3.0  # the run saturates somewhere, so the branches are exercised
    np.testing.assert_allclose(cmds[:, 0], res.v_in_V, rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(cmds[:, 0], cmds[:, 1])

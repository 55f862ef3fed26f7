"""The achievable limit (tpfbook.bounds): its physics is the rig's, its stored values recompute, no controller beats it."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

try:
    import casadi  # noqa: F401
except ImportError:  # pragma: no cover - only where casadi is missing
    if os.environ.get("CI"):
        raise
    pytest.skip("casadi is not installed (pip install casadi==3.8.2)", allow_module_level=True)

from tpf.control.antagonistic import make_antagonistic_controller
from tpfbook.bounds import (SWEEP_FREQUENCIES, BoundSolver, InputSequence, load_bounds, noise_free_params, params_digest,
                            solve_bound, validate_on_rig)
from tpf.rig.casadi import rig_rates_function
from tpf.control import Controller
from tpf.loop import tracking_run
from tpf.params import RigParams
from tpf.rig import core as rigcore
from tpf.rig.virtual import VirtualRig


@pytest.fixture(scope="module")
def table():
    return load_bounds()


def _random_states(rng, n, heated_b=True):
    states = []
    for _ in range(n):
        tw_a = 25.0 + rng.uniform(1.0, 60.0)
        tw_b = 25.0 + rng.uniform(1.0, 40.0) if heated_b else 25.0
        states.append(([tw_a, tw_a - rng.uniform(-2.0, 3.0), tw_b, tw_b - rng.uniform(-2.0, 3.0) if heated_b else 25.0,
                        rng.uniform(-0.2, 0.4)], rng.uniform(0.1, 4.0), rng.uniform(0.1, 4.0) if heated_b else 0.0))
    return states


def _heun_derivative(advance, x, va, vb, ta, h=1e-3):
    """The rig's rates from its own step: central differences of the Heun step, Richardson-extrapolated (O(h^4))."""
    def central(hh):
        xp, xm = list(x), list(x)
        advance(xp, va, vb, ta, hh)
        advance(xm, va, vb, ta, -hh)
        return (np.array(xp) - np.array(xm)) / (2.0 * hh)

    return (4.0 * central(h) - central(2.0 * h)) / 3.0


@pytest.mark.parametrize("heated_b", [True, False])
def test_casadi_dynamics_equal_the_rigs_step(heated_b):
    """All five rates (both fibres' nodes and the joint) against the rig's integrator, to 1e-9 relative."""
    rig = VirtualRig(camera=False)
    f = rig_rates_function(rig.params, smooth_K=0.0)
    rng = np.random.default_rng(7)
    for x, va, vb in _random_states(rng, 12, heated_b):
        ref = _heun_derivative(rig._advance, x, va, vb, 25.0)
        got = np.asarray(f(x, [va * va, vb * vb], 25.0)).ravel()
        if heated_b:
            np.testing.assert_allclose(got, ref, rtol=1e-9, atol=0.0)
        else:  # the undriven fibre at ambient: exactly at rest in both
            np.testing.assert_allclose(got[[0, 1, 4]], ref[[0, 1, 4]], rtol=1e-9, atol=0.0)
            assert got[2] == 0.0 and got[3] == 0.0 and ref[2] == 0.0 and ref[3] == 0.0


def test_casadi_thermal_rates_equal_the_rigs_core():
    """Fibre A's node rates against the rig's own compiled ``h_conv`` and rates (no differencing)."""
    rig = VirtualRig(camera=False)
    c, a = rig._c, rigcore.FIBRE_A
    f = rig_rates_function(rig.params, smooth_K=0.0)
    rng = np.random.default_rng(3)
    ta = 25.0
    tak4 = (ta + 273.15) ** 4
    for x, va, vb in _random_states(rng, 20):
        gw, gf = rigcore.conductances(c, a, rigcore.h_conv(c, a, x[0], ta))
        ref = rigcore._rates(c, a, x[0], x[1], va, gw, gf, ta, tak4)
        got = np.asarray(f(x, [va * va, vb * vb], ta)).ravel()[:2]
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=0.0)


def test_smoothing_of_the_convection_term_is_negligible():
    params = RigParams()
    exact, smooth = rig_rates_function(params, smooth_K=0.0), rig_rates_function(params)
    rng = np.random.default_rng(11)
    for x, va, vb in _random_states(rng, 10):
        np.testing.assert_allclose(np.asarray(smooth(x, [va * va, vb * vb], 25.0)),
                                   np.asarray(exact(x, [va * va, vb * vb], 25.0)), rtol=1e-12)


def test_stored_table_is_for_this_rig_and_covers_the_sweep(table):
    assert table.meta["rig_params_sha256_16"] == params_digest(RigParams())
    assert "python -m tpf.bound" in table.meta["command"]
    f = table.frequency_Hz
    assert len([x for x in f if 0.01 - 1e-12 <= x <= 0.15 + 1e-12]) >= 15
    for x in SWEEP_FREQUENCIES:
        assert table.result(x).success and table.result(x, antagonistic=True).success
    # harder at higher frequency, and a second fibre never hurts
    assert np.all(np.diff(table.rms_deg) > 0)
    assert np.all(table.antagonistic_rms_deg <= table.rms_deg + 1e-6)


# The cold solves at 0.06 Hz against the stored table: tests/test_reproducibility.py
# (test_one_stored_frequency_recomputes), which shares them with the reproducibility measurement.


@pytest.mark.parametrize("antagonistic", [False, True])
def test_optimal_input_gives_the_bound_on_the_rig(table, antagonistic):
    """Played back open loop on the noise-free VirtualRig, the optimal input reaches the bound's RMS."""
    val = validate_on_rig(table.result(0.06, antagonistic))
    assert val.relative_difference < 0.01
    assert isinstance(InputSequence([0.1], [0.0]), Controller)
    # the playback never leaves [V_min, V_max]
    assert val.run.v_in_V.min() >= 0.1 - 1e-9 and val.run.v_in_V.max() <= 4.0 + 1e-9


def test_no_controller_beats_the_bound(table, identified):
    """At every stored sweep frequency: feedback and proposed above the bound, antagonistic above its own."""
    for f in SWEEP_FREQUENCIES:
        bound = table.result(f).rms_deg
        anta_bound = table.result(f, antagonistic=True).rms_deg
        for kind in ("feedback", "proposed"):
            rms = tracking_run(kind, f, identified.thermal, identified.angle, seed=1).rms()
            assert rms > bound, (kind, f, rms, bound)
        rig = VirtualRig(seed=1, camera=False)
        ctrl = make_antagonistic_controller(identified.thermal, identified.angle, rig)
        rms = tracking_run(ctrl, f, rig=rig).rms()
        assert rms > anta_bound, ("antagonistic", f, rms, anta_bound)


def test_sample_commands_deliver_the_optimal_heat(table):
    r = table.result(0.07)
    dt = 0.01
    t = np.arange(0.0, 3 * r.period_s, dt)
    va, _ = r.sample_commands(t, dt)
    # three periods of samples deliver three periods of the optimal V^2 (up to the partial last sample)
    heat = np.sum(va[: int(len(t) - 1)] ** 2) * dt
    want = 3 * np.sum(r.v2 * np.diff(r.time_s))
    assert heat == pytest.approx(want, rel=2e-3)
    assert va.min() >= 0.1 - 1e-9 and va.max() <= 4.0 + 1e-9


def test_noise_free_rig_is_noise_free():
    p = noise_free_params()
    a = VirtualRig(p, seed=1, camera=False)
    b = VirtualRig(p, seed=2, camera=False)
    ra = [a.step(2.0, 1.0) for _ in range(50)]
    rb = [b.step(2.0, 1.0) for _ in range(50)]
    assert ra == rb


def test_solver_rejects_bad_frequency():
    with pytest.raises(Exception):
        BoundSolver().solve(0.0)
    assert math.isfinite(BoundSolver().grid(0.1)[-1])

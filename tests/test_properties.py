"""Property-based tests (hypothesis) of the paper's equations in :mod:`tpf.models` (issue 6).

For all valid inputs in physical ranges:

* eq. (8) inverts eq. (7), both ways, and agrees with its vectorised form;
* eq. (7) made from physics is the backward-difference discretisation of eq. (5);
* eq. (14) inverts the forward bridge model, both ways;
* the saturation eq. (13) is monotone, bounded, and exactly ``sqrt(clip(V_d^2))``;
* the controllers apply eq. (13) exactly as :func:`tpf.models.saturate` does.

Every test is deterministic (``derandomize=True``, no example database), so a
CI run repeats; deadlines are off (the machine may be busy).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from tpf.control.pi import EstimatedTemperatureController
from tpf.errors import ParameterError
from tpf.models import (bridge_output, bridge_resistance, power_partials, saturate, thermal_inverse,
                        thermal_model_from_physics, thermal_step)
from tpf.params import AngleModel, Bridge, ControllerConfig, ThermalModel
from tpf.rig import Reading

SETTINGS = settings(derandomize=True, deadline=None, max_examples=200, database=None)


def floats(lo: float, hi: float):
    return st.floats(min_value=lo, max_value=hi, allow_nan=False, allow_infinity=False)


# Ranges around the identified model (b1 0.9955, b2 0.0022, b3 0.013, b4 -0.19, b5 0.016), widely.
thermal_models = st.builds(
    ThermalModel, b1=floats(0.0, 0.9999), b2=floats(-0.1, 0.1), b3=floats(1e-3, 0.1),
    b4=floats(-1.0, 1.0), b5=floats(-0.05, 0.05))
dRs = floats(-0.5, 0.5)            # ohm: -0.5 .. +0.5 of a 0.8 ohm heater is -160 .. +160 K of copper
dV2s = floats(-0.01, 16.0)         # V^2 across R2: V_min^2 - V_o^2 .. (4 V)^2
dTs = floats(-20.0, 150.0)         # K


def _scale(m: ThermalModel, prev: float, dR: float, dT: float) -> float:
    return 1.0 + abs(m.b1 * prev) + abs(m.b2 * dR) + abs(m.b4 * dR * dR) + abs(dT)


# --------------------------------------------------------------------------- eqs. (7) and (8)
@SETTINGS
@given(m=thermal_models, prev=dTs, dR=dRs, dV2=dV2s)
def test_eq8_inverts_eq7(m, prev, dR, dV2):
    den = m.b3 + m.b5 * dR
    assume(den > 1e-4)
    dT = thermal_step(m, prev, dR, dV2)
    back = thermal_inverse(m, dT, prev, dR)
    tol = 1e-13 * _scale(m, prev, dR, dT) / den + 1e-12 * abs(dV2)
    assert back == pytest.approx(dV2, abs=tol)


@SETTINGS
@given(m=thermal_models, prev=dTs, dR=dRs, target=dTs)
def test_eq7_reaches_what_eq8_asks(m, prev, dR, target):
    assume(m.b3 + m.b5 * dR > 1e-4)
    dV2 = thermal_inverse(m, target, prev, dR)
    assert thermal_step(m, prev, dR, dV2) == pytest.approx(target, abs=1e-12 * _scale(m, prev, dR, target))


@SETTINGS
@given(m=thermal_models, prev=dTs, dR=dRs, lo=dTs, hi=dTs)
def test_eq8_is_increasing_in_the_target(m, prev, dR, lo, hi):
    assume(m.b3 + m.b5 * dR > 1e-4 and hi - lo > 1e-9 * _scale(m, prev, dR, hi))
    assert thermal_inverse(m, lo, prev, dR) < thermal_inverse(m, hi, prev, dR)


@SETTINGS
@given(m=thermal_models, prev=st.lists(dTs, min_size=1, max_size=8), data=st.data())
def test_eq8_vectorised_agrees_with_scalar(m, prev, data):
    n = len(prev)
    dR = np.array(data.draw(st.lists(dRs, min_size=n, max_size=n)))
    target = np.array(data.draw(st.lists(dTs, min_size=n, max_size=n)))
    out = thermal_inverse(m, target, np.array(prev), dR)
    for k in range(n):
        if m.b3 + m.b5 * dR[k] > 0:
            assert out[k] == pytest.approx(thermal_inverse(m, target[k], prev[k], dR[k]), rel=1e-12, abs=1e-12)
        else:
            assert np.isnan(out[k])
            with pytest.raises(ParameterError):
                thermal_inverse(m, target[k], prev[k], dR[k])


physical = st.fixed_dictionaries({
    "C": floats(1e-3, 0.1),        # J/K: 0.016 for the real fibre
    "G": floats(1e-4, 0.05),       # W/K: a few mW/K
    "dt": floats(1e-3, 0.1),       # s
    "R_o": floats(0.3, 3.0),       # ohm
    "V_o": floats(0.0, 1.0),       # V across R2 at rest
    "R2": floats(1.0, 20.0),       # ohm
})


@SETTINGS
@given(p=physical, prev=dTs, dR=dRs, dV2=dV2s)
def test_eq7_from_physics_is_backward_euler_of_eq5(p, prev, dR, dV2):
    """``C (dT_k - dT_{k-1})/dt = P_k - alpha S_c dT_k`` with P from eq. (6), which is exact here."""
    partials = power_partials(p["R_o"], p["V_o"], p["R2"])
    m = thermal_model_from_physics(p["C"], p["G"], partials, p["dt"])
    assert 0.0 < m.b1 < 1.0 and m.b3 > 0.0 and m.b4 == 0.0
    dT = thermal_step(m, prev, dR, dV2)
    d_r, d_v2, _, d_rv2 = partials
    power = d_r * dR + d_v2 * dV2 + d_rv2 * dR * dV2          # eq. (6) less its constant term
    lhs = p["C"] * (dT - prev) / p["dt"]
    rhs = power - p["G"] * dT
    scale = p["C"] * (abs(dT) + abs(prev)) / p["dt"] + abs(power) + p["G"] * abs(dT) + 1e-12
    assert lhs == pytest.approx(rhs, abs=1e-11 * scale)
    # and eq. (6) is the exact Joule power V^2 R / R2^2, relative to its rest value
    V2 = p["V_o"] ** 2 + dV2
    R = p["R_o"] + dR
    exact = (V2 * R - p["V_o"] ** 2 * p["R_o"]) / p["R2"] ** 2
    assert power == pytest.approx(exact, abs=1e-12 * (1 + abs(V2 * R)) / p["R2"] ** 2)


# --------------------------------------------------------------------------- eq. (14)
bridges = st.builds(Bridge, R1_ohm=floats(10.0, 1e4), R2_ohm=floats(0.5, 50.0), R3_ohm=floats(100.0, 1e4),
                    R4_ohm=floats(100.0, 1e5))
resistances = floats(0.01, 100.0)
drives = floats(0.01, 35.0)


@SETTINGS
@given(br=bridges, R=resistances, v_e=drives)
def test_eq14_inverts_the_bridge(br, R, v_e):
    v_out = bridge_output(R, v_e, br)
    assert bridge_resistance(v_out, v_e, br) == pytest.approx(R, rel=1e-9)


@SETTINGS
@given(br=bridges, x=floats(1e-3, 1.0 - 1e-3), v_e=drives)
def test_bridge_reproduces_any_reachable_reading(br, x, v_e):
    """Every output the circuit can give (``R2/(R + R2) = x`` in (0, 1)) maps to one ``R > 0`` and back."""
    v_out = br.gain * v_e * (x - 0.5)
    R = bridge_resistance(v_out, v_e, br)
    assert R > 0
    assert R == pytest.approx(br.R2_ohm * (1.0 - x) / x, rel=1e-9)
    assert bridge_output(R, v_e, br) == pytest.approx(v_out, rel=1e-9, abs=1e-12 * br.gain * v_e)


@SETTINGS
@given(br=bridges, R1=resistances, R2=resistances, v_e=drives)
def test_bridge_output_falls_as_resistance_rises(br, R1, R2, v_e):
    assume(R1 < R2)
    assert bridge_output(R1, v_e, br) > bridge_output(R2, v_e, br)


@SETTINGS
@given(br=bridges, R=st.lists(resistances, min_size=1, max_size=8), v_e=drives)
def test_eq14_vectorised_agrees_with_scalar(br, R, v_e):
    R = np.array(R)
    v_out = bridge_output(R, v_e, br)
    arr = bridge_resistance(v_out, np.full_like(R, v_e), br)
    np.testing.assert_allclose(arr, [bridge_resistance(float(v), v_e, br) for v in v_out], rtol=1e-12)
    undriven = bridge_resistance(np.zeros(3), np.zeros(3), br)
    assert np.isnan(undriven).all()
    with pytest.raises(ParameterError):
        bridge_resistance(0.0, 0.0, br)


# --------------------------------------------------------------------------- eq. (13)
limits = st.tuples(floats(0.0, 2.0), floats(1e-3, 40.0)).map(lambda t: (t[0], t[0] + t[1]))
demands = st.one_of(floats(-1e6, 1e6), st.sampled_from([-math.inf, math.inf]))


@SETTINGS
@given(lim=limits, a=demands, b=demands)
def test_saturation_is_monotone_and_bounded(lim, a, b):
    v_min, v_max = lim
    lo, hi = sorted((a, b))
    s_lo, s_hi = saturate(lo, v_min, v_max), saturate(hi, v_min, v_max)
    assert v_min <= s_lo <= s_hi <= v_max


@SETTINGS
@given(lim=limits, vd2=demands)
def test_saturation_is_the_clipped_square_root(lim, vd2):
    v_min, v_max = lim
    out = saturate(vd2, v_min, v_max)
    assert out * out == pytest.approx(min(max(vd2, v_min * v_min), v_max * v_max), rel=1e-12, abs=1e-300)
    assert saturate(out * out, v_min, v_max) == pytest.approx(out, rel=1e-12)        # idempotent


@SETTINGS
@given(lim=limits, vd2=st.lists(st.one_of(demands, st.just(math.nan)), min_size=1, max_size=10))
def test_saturation_vectorised_agrees_with_scalar(lim, vd2):
    v_min, v_max = lim
    arr = saturate(np.array(vd2), v_min, v_max)
    expected = [saturate(x, v_min, v_max) for x in vd2]
    np.testing.assert_allclose(arr, expected, rtol=1e-12)
    assert saturate(math.nan, v_min, v_max) == v_min             # a lost demand gives the safe side
    assert saturate(v_max * v_max, v_min, v_max) == pytest.approx(v_max)
    assert saturate(v_min * v_min, v_min, v_max) == pytest.approx(v_min)


class _FixedEstimator:
    """Reports a fixed estimate and resistance (a stand-in for the bridge)."""

    def __init__(self, estimate: float, dR: float) -> None:
        self.estimate, self.dR, self.R = estimate, dR, 0.8 + dR
        self.ready = self.valid = True

    def start(self, v_out: float, v_e: float) -> None:
        pass

    def update(self, v_out: float, v_e: float) -> float:
        return self.estimate


@settings(derandomize=True, deadline=None, max_examples=100, database=None)
@given(feedforward=st.booleans(), estimate=floats(-10.0, 100.0), dR=floats(-0.2, 0.3),
       theta=st.lists(floats(-5.0, 20.0), min_size=1, max_size=30))
def test_controller_applies_eq13_as_saturate_does(feedforward, estimate, dR, theta):
    th = ThermalModel(b1=0.9955, b2=0.0022, b3=0.013, b4=-0.19, b5=0.016)
    an = AngleModel(c=7.6e-7, b=4.8e-5, k_s=1.04e-4)
    cfg = ControllerConfig()
    ctrl = EstimatedTemperatureController(th, an, Bridge(), config=cfg, feedforward=feedforward,
                                          estimator=_FixedEstimator(estimate, dR))
    reading = Reading(1.0, 0.0, 0.0, math.nan)
    ctrl.reset(reading)
    v = np.array([ctrl.command(reading, t)[0] for t in theta])
    tr = ctrl.trace()
    ok = tr["fault"] == 0
    expected = saturate(tr["u_ff"] + tr["u_fb"], cfg.v_min_V, cfg.v_max_V)
    np.testing.assert_allclose(v[ok], expected[ok], rtol=1e-12)
    assert np.all(v[~ok] == cfg.v_min_V)
    assert np.all(v <= cfg.v_max_V)

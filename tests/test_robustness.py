"""Robustness studies: drifted rigs, the ambient sweep, the feed-forward-resistance variants."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tpf.batch import ControllerSpec, RunSpec, tracking_batch
from tpf.errors import ParameterError
from tpf.params import RigParams
from tpfbook.montecarlo import (DRIFTABLE, ambient_study, angle_gain_factor, distribution_summary, drift_params,
                            drifted_rigs, monte_carlo, robustness_controllers)


def _value(params: RigParams, d):
    holder = params if d.target == "rig" else getattr(params, d.target)
    return getattr(holder, d.name)


def test_drifted_parameters_stay_within_20_percent():
    base = RigParams()
    rigs, factors = drifted_rigs(50, np.random.default_rng(3), 0.2, base)
    assert factors.shape == (50, len(DRIFTABLE))
    assert (factors >= 0.8 - 1e-12).all() and (factors <= 1.2 + 1e-12).all()
    for p, f in zip(rigs, factors):
        for d, k in zip(DRIFTABLE, f):
            assert _value(p, d) == pytest.approx(_value(base, d) * k)
        assert p.active.emissivity <= 1.0 and p.opposing.emissivity <= 1.0
        # what is not drifted stays as calibrated
        assert p.bridge == base.bridge and p.instruments == base.instruments
        assert p.active.fibre_diameter_m == base.active.fibre_diameter_m
    # the draws really spread over the range
    assert factors.min() < 0.83 and factors.max() > 1.17


def test_drift_is_deterministic_with_a_seed():
    a, fa = drift_params(RigParams(), np.random.default_rng(11))
    b, fb = drift_params(RigParams(), np.random.default_rng(11))
    c, _ = drift_params(RigParams(), np.random.default_rng(12))
    assert a == b and np.array_equal(fa, fb) and a != c
    p0, f0 = drift_params(RigParams(), np.random.default_rng(1), max_rel=0.0)
    assert p0 == RigParams() and np.all(f0 == 1.0)
    with pytest.raises(ParameterError):
        drift_params(RigParams(), np.random.default_rng(1), max_rel=1.5)


def test_angle_gain_factor():
    base = RigParams()
    assert angle_gain_factor(base) == pytest.approx(1.0)
    softer = dataclasses.replace(base, active=base.active.replace(shear_modulus_Pa=0.25e9),
                                 opposing=base.opposing.replace(shear_modulus_Pa=0.25e9))
    assert angle_gain_factor(softer) == pytest.approx(2.0)


def test_small_monte_carlo_is_deterministic(identified):
    kw = dict(n_rigs=4, frequencies=(0.12,), max_rel=0.2)
    a = monte_carlo(identified.thermal, identified.angle, rng=np.random.default_rng(5), **kw)
    b = monte_carlo(identified.thermal, identified.angle, rng=np.random.default_rng(5), **kw)
    assert set(a.rms_deg) == {"feedback", "proposed"}
    for n in a.rms_deg:
        assert a.rms_deg[n].shape == (4, 1)
        np.testing.assert_array_equal(a.rms_deg[n], b.rms_deg[n])
        assert np.isfinite(a.rms_deg[n]).all()
    np.testing.assert_array_equal(a.factors, b.factors)
    s = a.summary()["proposed"]["0.12"]
    assert s["q25"] <= s["median"] <= s["q75"]
    assert 0.0 <= a.paired()["0.12"] <= 1.0
    # the calibrated rig's entry is the ordinary seed-1 run
    ref = tracking_batch([RunSpec(ControllerSpec.of("proposed", identified.thermal, identified.angle), 0.12)],
                         record="score").rms()[0]
    assert a.nominal_rms_deg["proposed"][0] == ref


def test_monte_carlo_rigs_differ_from_each_other(identified):
    mc = monte_carlo(identified.thermal, identified.angle, n_rigs=3, frequencies=(0.14,),
                     rng=np.random.default_rng(2))
    assert len(set(mc.rms_deg["proposed"][:, 0].tolist())) == 3
    assert len(set(mc.seeds.tolist())) == 3


def test_small_ambient_study(identified):
    ctrls = robustness_controllers(identified.thermal, identified.angle, r_o_ohm=identified.R_o_ohm)
    assert set(ctrls) == {"feedback", "proposed", "proposed (dR = 0)", "proposed (dR predicted)",
                          "proposed (R_o fixed)"}
    st = ambient_study(identified.thermal, identified.angle, ambients=(20.0, 25.0, 33.0), controllers=ctrls,
                       frequencies=(0.12,), seeds=(1,))
    for n in ctrls:
        assert st.rms_deg[n].shape == (3, 1, 1)
    # at the identification's ambient the fixed R_o is close to the rest mean: nearly the same estimate;
    # 8 K warmer, the rest-mean R_o hides the warmer (higher-resistance, more strongly heated) winding
    # from eq. (7), while the fixed R_o keeps it in dR: the estimate stays closer to the truth
    est = {n: st.estimation_rms_K[n][:, 0, 0] for n in ("proposed", "proposed (R_o fixed)")}
    assert abs(est["proposed (R_o fixed)"][1] - est["proposed"][1]) < 0.05
    assert est["proposed (R_o fixed)"][2] < est["proposed"][2] - 0.1
    assert est["proposed"][2] > est["proposed"][1]
    # the variants really change the feed-forward
    assert st.mean_rms("proposed (dR = 0)")[1, 0] != st.mean_rms("proposed")[1, 0]
    sens = st.sensitivity()["proposed"]["0.12"]
    assert sens["min"] <= sens["at_identification"] <= sens["max"]


def test_distribution_summary():
    s = distribution_summary(np.array([1.0, 2.0, 3.0, 4.0, np.nan]), threshold=2.5)
    assert s["median"] == pytest.approx(2.5) and s["frac_below"] == pytest.approx(0.5)
    assert s["iqr"] == pytest.approx(s["q75"] - s["q25"])


def test_studies_merge_over_the_same_rigs(identified):
    th, an = identified.thermal, identified.angle
    kw = dict(n_rigs=2, max_rel=0.2)
    a = monte_carlo(th, an, rng=np.random.default_rng(4), frequencies=(0.13,),
                    controllers={"feedback": ControllerSpec.of("feedback", th, an)}, **kw)
    b = monte_carlo(th, an, rng=np.random.default_rng(4), frequencies=(0.15,),
                    controllers={"proposed": ControllerSpec.of("proposed", th, an)}, **kw)
    m = a.merged(b)
    assert m.frequencies == (0.13, 0.15)
    assert np.isnan(m.rms_deg["feedback"][:, 1]).all() and np.isfinite(m.rms_deg["feedback"][:, 0]).all()
    assert set(m.summary()["proposed"]) == {"0.15"}
    c = monte_carlo(th, an, rng=np.random.default_rng(5), frequencies=(0.15,),
                    controllers={"proposed": ControllerSpec.of("proposed", th, an)}, **kw)
    with pytest.raises(ParameterError):
        a.merged(c)


# The stored Monte Carlo of the single-run controllers, two rigs recomputed: tests/test_reproducibility.py
# (test_stored_monte_carlo_of_the_single_run_controllers_recomputes), shared with the reproducibility measurement.

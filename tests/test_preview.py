"""Tests of tpf.control.preview: the exact inverse of eq. (1) on the known trajectory (issue 13)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tpf.control.factory import CONTROLLERS, build_controller
from tpf.control.preview import (DEFAULT_LEAD_S, PreviewInverse, SampledReference, SinusoidReference, as_reference)
from tpf.errors import ParameterError
from tpf.experiments import desired_angle_deg
from tpf.loop import run, tracking_run
from tpf.params import AngleModel
from tpf.rig.virtual import VirtualRig


def test_sinusoid_reference_is_the_papers_trajectory_and_its_rate():
    ref = SinusoidReference(0.06)
    t = np.linspace(0.0, 40.0, 4001)
    assert np.array_equal(ref(t), desired_angle_deg(t, 0.06))
    num = np.gradient(ref(t), t)
    assert np.max(np.abs(num[1:-1] - ref.rate_deg_s(t)[1:-1])) < 1e-3 * np.max(np.abs(num))


def test_preview_inverse_solves_eq1_exactly_ahead():
    m = AngleModel(c=2.0, b=0.5, k_s=3.0)
    inv = PreviewInverse(m, 0.01, lead_s=0.2)
    ref = SinusoidReference(0.1)
    inv.set_reference(ref)
    inv.reset()
    got = np.array([inv.step(0.0) for _ in range(3000)])
    t = np.arange(3000) * 0.01 + 0.2
    th, dth = np.radians(ref(t)), np.radians(ref.rate_deg_s(t))
    # eq. (1): c dT = b dtheta/dt + k_s theta
    assert np.allclose(m.c * got, m.b * dth + m.k_s * th, rtol=1e-12, atol=1e-14)


def test_preview_inverse_solves_the_softened_eq1():
    """With a softening spring: c dT = b dtheta/dt + k_s (1 - beta dT) theta, and the preview controller keeps it."""
    m = AngleModel(c=2.0, b=0.5, k_s=3.0, softening_per_K=0.003)
    inv = PreviewInverse(m, 0.01, lead_s=0.0)
    ref = SinusoidReference(0.1)
    inv.set_reference(ref)
    t = np.arange(3000) * 0.01
    got = inv.desired_rise_K(t)
    th, dth = np.radians(ref(t)), np.radians(ref.rate_deg_s(t))
    assert np.allclose(m.c * got, m.b * dth + m.k_s * (1 - m.softening_per_K * got) * th, rtol=1e-12, atol=1e-14)
    assert np.max(got) < np.max((m.b * dth + m.k_s * th) / m.c)  # a softening spring needs less rise


def test_sampled_and_function_references_agree_with_the_analytic_one():
    ref = SinusoidReference(0.05)
    t = np.arange(0, 60.0, 0.01)
    for other in (SampledReference(ref(t), 0.01), as_reference(lambda x: desired_angle_deg(x, 0.05), 0.01)):
        assert np.allclose(other.angle_deg(t[:-1]), ref(t[:-1]))
        # a finite difference is off by at most ~A w^2 dt where the curvature jumps (the trajectory's start)
        bound = 8.0 * (2 * np.pi * 0.05) ** 2 * 0.01
        err = np.abs(other.rate_deg_s(t[2:-2]) - ref.rate_deg_s(t[2:-2]))
        assert np.max(err) < bound and np.median(err) < 1e-3 * bound


def test_preview_needs_the_trajectory(identified):
    rig = VirtualRig(seed=1, camera=False)
    ctrl = build_controller("preview", identified.thermal, identified.angle, rig)
    with pytest.raises(ParameterError, match="trajectory in advance"):
        ctrl.reset(rig.reset())
    with pytest.raises(ParameterError):
        PreviewInverse(identified.angle, 0.01, lead_s=-1.0)


def test_preview_is_registered_and_beats_the_proposed_controller(identified):
    assert "preview" in CONTROLLERS
    th, an = identified.thermal, identified.angle
    rig = VirtualRig(seed=3, camera=False)
    pv = tracking_run(build_controller("preview", th, an, rig), 0.06, rig=rig, seed=3)
    pr = tracking_run("proposed", 0.06, th, an, seed=3)
    assert pv.controller == "preview"
    assert pv.rms() < 0.6 * pr.rms()
    assert np.all(pv.v_in_V <= 0.0 + max(pv.v_in_V.max(), 0)) and pv.v_in_V.max() <= pv.v_max_V + 1e-12
    assert pv.v_in_V.min() >= 0.1 - 1e-12
    assert DEFAULT_LEAD_S >= 0


class _NoEncoder:
    """A rig wrapper that hides the encoder and camera from the controller (nan)."""

    def __init__(self, rig):
        self.rig = rig
        self.sample_period_s = rig.sample_period_s
        self.bridge = rig.bridge

    def reset(self):
        return self.rig.reset()._replace(angle_deg=math.nan, camera_C=math.nan)

    def step(self, a, b):
        return self.rig.step(a, b)._replace(angle_deg=math.nan, camera_C=math.nan)


@pytest.mark.parametrize("kind", ["preview", "mpc"])
def test_feeds_back_only_the_bridge(identified, kind):
    th, an = identified.thermal, identified.angle
    ref = SinusoidReference(0.1)
    out = []
    for wrap in (False, True):
        rig = VirtualRig(seed=5, camera=False)
        r = _NoEncoder(rig) if wrap else rig
        out.append(run(r, build_controller(kind, th, an, rig), ref, 20.0).v_in_V)
    assert np.array_equal(out[0], out[1])

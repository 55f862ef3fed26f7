"""The batch gives the single run's numbers, run for run.

Both paths run the same compiled kernels (the rig core, the controller's sample), so as they stand they agree
to the bit; the test does not demand it. It starts the single run's rig one ulp warmer as well: that moves
the continuous states by about 1e-14 K (measured: at most 1.4e-14 K of fibre temperature over 65 s runs of
feedback, proposed and the variants), never enough to cross a quantiser step, so readings, commands and
scores agree exactly and states to :data:`STATE_RTOL`.
"""

from __future__ import annotations

import numpy as np
import pytest
from tpfbook.bench import bench_batched
from tpfbook.reproducibility import compare_runs

from tpf.batch import RECORDABLE, BatchedRig, ControllerSpec, RunSpec, tracking_batch
from tpfbook.batchtools import parallel_batch, run_open_loop
from tpf.errors import ParameterError
from tpf.control.estimate import EstimatorOptions
from tpf.experiments import step_voltage
from tpf.loop import run, tracking_run
from tpf.params import ControllerConfig, RigParams
from tpf.rig.virtual import VirtualRig

STATE_RTOL = 1e-12  # continuous states, relative (measured: ~2e-16 for a one-ulp nudge)
QUANTISED = ("theta_d_deg", "angle_deg", "dT_d_K", "dT_est_K", "v_in_V", "v_applied_V", "u_ff", "u_fb", "R_ohm",
             "fault")
CONTINUOUS = ("angle_true_deg", "dT_true_K", "fibre_true_C", "wire_true_C")
# signals compared between the two paths (RunResult attribute names)
SIGNALS = ("theta_d_deg", "angle_deg", "angle_true_deg", "dT_d_K", "dT_est_K", "dT_true_K", "fibre_true_C",
           "wire_true_C", "v_in_V", "v_applied_V", "u_ff", "u_fb", "R_ohm", "fault")


def _single(spec: RunSpec, nudge: bool = False):
    """The same run through tpf.loop, on its own VirtualRig (``nudge``: its initial state one ulp warmer)."""
    params = spec.rig_params if spec.rig_params is not None else RigParams()
    ambient = spec.ambient_C if spec.ambient_C is not None else params.ambient_C
    if nudge:
        ambient = float(np.nextafter(ambient, np.inf))
    rig = VirtualRig(spec.rig_params, seed=spec.seed, ambient=ambient, camera=False)
    ctrl = spec.controller.build(rig.bridge)
    if spec.duration_s is None and spec.trajectory_deg is None:
        return tracking_run(ctrl, spec.frequency_Hz, rig=rig, seed=spec.seed)
    n, window = spec.timing(rig.sample_period_s)
    return run(rig, ctrl, spec.trajectory(n, rig.sample_period_s), n * rig.sample_period_s, rms_window_s=window,
               frequency_Hz=spec.frequency_Hz)


@pytest.fixture(scope="module")
def specs(identified):
    th, an = identified.thermal, identified.angle
    cfg = ControllerConfig()
    return [
        # the paper's two controllers, different seeds and frequencies (full tracking runs)
        RunSpec(ControllerSpec.of("proposed", th, an), 0.12, seed=1),
        RunSpec(ControllerSpec.of("feedback", th, an), 0.15, seed=7),
        # another rig, another ambient, a larger V_max
        RunSpec(ControllerSpec.of("proposed", th, an, config=cfg.replace(v_max_V=4.6)), 0.09, seed=3,
                rig_params=RigParams(chamber_air_speed_m_per_s=0.3), ambient_C=31.0, duration_s=22.0),
        # the variants of tpf.control.variants
        RunSpec(ControllerSpec.of("feedback", th, an, config=cfg.replace(ki=1.4), anti_windup="conditional"),
                0.07, seed=4, duration_s=20.0),
        RunSpec(ControllerSpec.of("proposed", th, an, config=cfg.replace(ki=1.4), anti_windup="back_calculation"),
                0.07, seed=5, duration_s=20.0),
        RunSpec(ControllerSpec.of("proposed", th, an, ff_resistance="zero"), 0.08, seed=6, duration_s=18.0),
        RunSpec(ControllerSpec.of("proposed", th, an, ff_resistance="predicted"), 0.08, seed=6, duration_s=18.0),
        # the fault fallbacks: the interlock trips at 8 K; a plausibility bound of 1 % of R_o rejects readings
        RunSpec(ControllerSpec.of("proposed", th, an, max_rise_K=8.0), 0.1, seed=8, duration_s=16.0),
        RunSpec(ControllerSpec.of("proposed", th, an, plausible_dR=0.01), 0.1, seed=9, duration_s=16.0),
        # the estimator's other options, and eq. (8) from the estimate
        RunSpec(ControllerSpec.of("proposed", th, an, ff_previous="estimated",
                                  estimator_options=EstimatorOptions(r_o_method="first_sample",
                                                                     input_alignment="lagged")),
                0.1, seed=10, duration_s=16.0),
        RunSpec(ControllerSpec.of("feedback", th, an,
                                  estimator_options=EstimatorOptions(r_o_method="given", r_o_ohm=identified.R_o_ohm)),
                0.1, seed=11, duration_s=16.0),
        # a trajectory of its own (a step)
        RunSpec(ControllerSpec.of("proposed", th, an), 0.0, seed=12, duration_s=15.0,
                trajectory_deg=lambda t: np.where(t < 5.0, 0.0, 8.0)),
    ]


@pytest.fixture(scope="module")
def batch(specs):
    return tracking_batch(specs, record="all")


@pytest.mark.parametrize("nudge", [False, True], ids=["as is", "single run one ulp warmer"])
def test_batched_agrees_with_single_run(specs, batch, nudge):
    """Readings and commands agree throughout, true states to 1e-12, scores to the closed-loop tolerance.

    The nudged variant starts the single run's rig one ulp warmer: every
    machine then sees the ulp-level state differences that NumPy's AVX-512
    kernels cause, so a test that relied on bit equality fails everywhere.
    """
    for i, spec in enumerate(specs):
        single = _single(spec, nudge=nudge)
        mine = batch.run_result(i)
        assert mine.controller == single.controller
        assert mine.rms_window_s == pytest.approx(single.rms_window_s)
        for name in SIGNALS:
            assert getattr(single, name).shape == getattr(mine, name).shape, (i, name)
        label = f"run {i} ({spec.controller.label})"
        for name in QUANTISED:
            np.testing.assert_array_equal(getattr(mine, name), getattr(single, name), err_msg=label)
        for name in CONTINUOUS:
            np.testing.assert_allclose(getattr(mine, name), getattr(single, name), rtol=STATE_RTOL,
                                       atol=STATE_RTOL, err_msg=label)
        assert batch.rms()[i] == single.rms() and batch.phase_lag_s()[i] == single.phase_lag_s()


def test_a_diverging_loop_is_told_apart(identified):
    """compare_runs can fail: a one-ulp change of the controller's model sends the loop down another path."""

    th, an = identified.thermal, identified.angle
    a = tracking_run("proposed", 0.06, th, an, seed=1)
    b = tracking_run("proposed", 0.06, th.replace(b1=float(np.nextafter(th.b1, 2.0))), an, seed=1)
    same = compare_runs(a, a)
    assert same.first_divergence is None and same.max_state_rel == 0.0 and same.agrees()
    other = compare_runs(a, b)
    assert other.first_divergence is not None
    assert other.max_signal_diff["v_in_V"] > 1e-3        # really another path: whole DA steps apart
    assert other.agrees()                                # but the scores are within the measured tolerance
    c = tracking_run("proposed", 0.06, th, an, seed=2)   # another noise seed: readings differ from the start
    assert compare_runs(a, c).first_divergence <= 1
    d = tracking_run("feedback", 0.06, th, an, seed=1)   # another controller: scores far outside the tolerance
    assert not compare_runs(a, d).agrees()


def test_the_fault_paths_were_exercised(batch):
    faults = [set(np.unique(batch.signal("fault", i)).astype(int)) for i in range(batch.n_runs)]
    assert 3 in faults[7]          # interlock
    assert 2 in faults[8]          # implausible readings
    assert faults[0] == {0, 1}     # calibration, then running
    assert 1 not in faults[9]      # first_sample: ready at once


def test_identical_runs_give_identical_rows(identified):
    spec = RunSpec(ControllerSpec.of("proposed", identified.thermal, identified.angle), 0.1, seed=5, duration_s=12.0)
    other = RunSpec(ControllerSpec.of("feedback", identified.thermal, identified.angle), 0.1, seed=6, duration_s=12.0)
    res = tracking_batch([spec, other, spec, spec], record=("angle_deg", "v_in_V", "dT_est_K"))
    for name in ("angle_deg", "v_in_V", "dT_est_K"):
        a = res.signals[name]
        np.testing.assert_array_equal(a[0], a[2])
        np.testing.assert_array_equal(a[0], a[3])
        assert not np.array_equal(a[0], a[1])


def test_open_loop_equals_virtual_rig_across_noise_refills():
    """5000 samples cross the 4096-normal chunk boundary twice; the opposing fibre is driven in one run."""
    params = [RigParams(), RigParams(chamber_air_speed_m_per_s=0.2)]
    n = 5000
    t = np.arange(n) * 0.01
    cmd = np.stack([step_voltage(t, 4.0, t_off=30.0), step_voltage(t, 2.4)], axis=1)
    opp = np.zeros_like(cmd)
    opp[1500:2500, 1] = 3.0
    for nudge in (False, True):
        ambients = [25.0, 28.0]
        out = run_open_loop(BatchedRig(params, [21, 22], ambients), cmd, opp)
        for j in range(2):
            ambient = float(np.nextafter(ambients[j], np.inf)) if nudge else ambients[j]
            rig = VirtualRig(params[j], seed=21 + j, ambient=ambient, camera=False)
            readings = [rig.reset()]
            snaps = [rig.snapshot()]
            for k in range(n):
                readings.append(rig.step(cmd[k, j], opp[k, j]))
                snaps.append(rig.snapshot())
            # quantised readings: equal (an ulp of the state crosses an AD or encoder step ~1e-13 of the time)
            np.testing.assert_array_equal(out["v_out_V"][j], [r.v_out for r in readings])
            np.testing.assert_array_equal(out["v_out_opposing_V"][j], [r.v_out_opposing for r in readings])
            np.testing.assert_array_equal(out["angle_deg"][j], [r.angle_deg for r in readings])
            # continuous states: to the ulp, not accumulated
            snaps = np.array(snaps)
            tol = STATE_RTOL
            np.testing.assert_allclose(out["fibre_C"][j], snaps[:, 1], rtol=tol)
            np.testing.assert_allclose(out["fibre_opposing_C"][j], snaps[:, 3], rtol=tol)
            np.testing.assert_allclose(out["angle_true_deg"][j], np.degrees(snaps[:, 4]), rtol=tol, atol=tol)


def test_workers_do_not_change_the_result(identified):
    th, an = identified.thermal, identified.angle
    runs = [RunSpec(ControllerSpec.of(k, th, an), f, seed=s, duration_s=8.0)
            for k in ("feedback", "proposed") for f, s in ((0.1, 1), (0.12, 2))]
    one = tracking_batch(runs, record="score")
    two = parallel_batch(runs, record="score", workers=2)
    np.testing.assert_array_equal(one.signals["angle_deg"], two.signals["angle_deg"])
    assert one.labels == two.labels


def test_runs_of_different_lengths_are_cut_at_their_own_end(identified):
    th, an = identified.thermal, identified.angle
    res = tracking_batch([RunSpec(ControllerSpec.of("proposed", th, an), f) for f in (0.15, 0.12)], record="score")
    assert list(res.n_samples) == [int(round((5 + 3 / f) / 0.01)) for f in (0.15, 0.12)]
    assert np.isnan(res.signals["angle_deg"][0, res.n_samples[0]:]).all()
    assert len(res.run_result(0).time_s) == res.n_samples[0]


def test_bad_batches_are_refused(identified):
    th, an = identified.thermal, identified.angle
    with pytest.raises(ParameterError):
        tracking_batch([])
    with pytest.raises(ParameterError):
        tracking_batch([RunSpec(ControllerSpec.of("proposed", th, an), 0.1)], record=("no_such_signal",))
    with pytest.raises(ParameterError):
        RunSpec(ControllerSpec.of("proposed", th, an), 0.1, trajectory_deg=lambda t: t)  # needs duration_s
    with pytest.raises(ParameterError):
        ControllerSpec.of("kalman", th, an)
    with pytest.raises(ParameterError):
        ControllerSpec.of("proposed", th, an, anti_windup="magic")
    assert set(RECORDABLE) >= {"angle_deg", "v_in_V", "fault"}


def test_bench_batched_reports_its_contract(identified):
    out = bench_batched(n_runs=3, duration_s=2.0, repeats=1, thermal=identified.thermal, angle=identified.angle,
                        workers=1)
    assert out["batched_1000x100s_median_s"] > 0
    assert out["batched_runs"] == 3 and out["batched_duration_s"] == 2.0
    assert out["batched_cpu_median_s"] >= 0


class _Bang:
    """A user's controller, not from tpf: full drive below the desired angle, V_min above."""

    name = "bang-bang"

    def __init__(self, rig):
        self.rig = rig

    def reset(self, first):
        self.log = []

    def command(self, reading, theta_d_deg):
        v = 3.0 if reading.angle_deg < theta_d_deg else 0.1
        self.log.append(v)
        return v, 0.0

    def trace(self):
        return {}


def test_a_users_controller_runs_through_the_batch(identified):
    """Any callable that builds a Controller for a rig runs (run by run, through tpf.loop.run) beside compiled ones."""
    th, an = identified.thermal, identified.angle
    runs = [RunSpec(_Bang, 0.1, seed=3, duration_s=12.0),
            RunSpec(ControllerSpec.of("proposed", th, an), 0.1, seed=3, duration_s=12.0)]
    for workers in (1, 2):
        res = parallel_batch(runs + runs, workers=workers)
        assert res.labels[:2] == ("bang-bang", "proposed")
        mine = res.run_result(0)
        single = run(VirtualRig(seed=3, camera=False), _Bang(None), runs[0].trajectory(1200, 0.01), 12.0,
                     rms_window_s=runs[0].timing(0.01)[1])
        np.testing.assert_array_equal(mine.v_in_V, single.v_in_V)
        np.testing.assert_array_equal(res.signal("angle_deg", 0), single.angle_deg)
        assert res.rms()[0] == pytest.approx(single.rms())
        assert np.isfinite(res.signal("angle_deg", 1)).all() and res.rms()[1] < res.rms()[0]

"""The two-node filter's fibre band is honest (issue 14): process noise on the fibre node."""

from dataclasses import replace

import pytest

from tpf.data import read_directory
from tpf.analysis.estimation import two_sigma_coverage
from tpf.control.kalman import design_kalman
from tpf.loop import tracking_run


@pytest.fixture(scope="module")
def design_and_run(identified, data_dir):
    design = design_kalman(identified.thermal, data_dir, trials=identified.trials)
    run = tracking_run("proposed", 0.06, identified.thermal, identified.angle, seed=1)
    return design, run, read_directory(data_dir).rig


def test_fibre_process_noise_is_sized(design_and_run):
    design, _, _ = design_and_run
    # measured: 2.9e-3 K^2 per step (two orders above the winding's B B^T q_P)
    assert 1e-3 < design.q_fibre_K2 < 1e-2


def test_two_sigma_band_covers_the_truth(design_and_run):
    design, run, rig = design_and_run
    with_noise = two_sigma_coverage(design, [run], rig.bridge, rig.v_min_V)
    without = two_sigma_coverage(replace(design, q_fibre_K2=0.0), [run], rig.bridge, rig.v_min_V)
    # measured at 0.06 Hz, seed 1: coverage 0.12 -> ~0.95, NEES ~280 -> ~1, RMS 0.20 -> 0.14 K
    assert without["coverage"] < 0.3
    assert 0.85 <= with_noise["coverage"] <= 0.995
    assert 0.5 < with_noise["nees"] < 2.0
    assert with_noise["rms_K"] < without["rms_K"]
    assert 0.85 < with_noise["nis"] < 1.1

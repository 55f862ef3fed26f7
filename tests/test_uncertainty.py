"""Uncertainty of the identified coefficients (tpf.uncertainty)."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

import tpf
from bad_input_catalogue import make_valid_directory   # the catalogue's small two-voltage directory
from tpf.identify import fit_angle, fit_thermal_output_error
from tpf import uncertainty as U
from tpfbook import identification as B


def test_standard_errors_cover_the_truth_on_synthetic_data(identified):
    """Eq. (7) and eq. (1) with known coefficients plus white noise: |error| < 2 SE most of the time."""
    truth_T, truth_A = identified.thermal, identified.angle
    xt = np.array([truth_T.b1, truth_T.b2, truth_T.b3, truth_T.b4, truth_T.b5])
    at = np.array([truth_A.gain_rad_per_K, truth_A.time_constant_s])
    z = []
    for seed in range(8):
        trials = B.synthetic_trials(identified.trials, truth_T, truth_A, camera_noise_K=0.12,
                                    encoder_noise_deg=0.02, seed=seed)
        th = fit_thermal_output_error(trials)
        an = fit_angle(trials, k_s=truth_A.k_s)
        unc = U.identification_uncertainty(th, an, trials)
        z.extend((unc["thermal"].values - xt) / unc["thermal"].robust_std_error)
        z.extend((unc["angle"].values - at) / unc["angle"].robust_std_error)
    z = np.abs(np.array(z))
    # 56 normalised errors: a consistent estimate has ~95 % inside 2 SE and an RMS near 1
    assert np.mean(z < 2.0) >= 0.8
    assert 0.6 < np.sqrt(np.mean(z**2)) < 1.6


def test_reported_standard_errors_cover_the_truth_on_synthetic_data(identified):
    """The reported errors (jackknife over the five voltages): on eq. (7) and eq. (1) with known coefficients and
    white noise, every true coefficient lies within 4 of them (for t with 4 degrees of freedom, 4 reported SE is
    a 98 % interval), on each of three noise seeds."""
    truth_T, truth_A = identified.thermal, identified.angle
    truth = np.array([truth_T.b1, truth_T.b2, truth_T.b3, truth_T.b4, truth_T.b5,
                      truth_A.gain_rad_per_K, truth_A.time_constant_s])
    for seed in (11, 12, 13):
        trials = B.synthetic_trials(identified.trials, truth_T, truth_A, camera_noise_K=0.12,
                                    encoder_noise_deg=0.02, seed=seed)
        th = fit_thermal_output_error(trials)
        an = fit_angle(trials, k_s=truth_A.k_s)
        jack = U.voltage_jackknife(th, an, U.leave_one_voltage_out_fits(trials, truth_A.k_s, initial=th))
        assert jack.n_clusters == 5 and jack.t_critical_95 == pytest.approx(2.776, abs=1e-3)
        z = np.abs(jack.values - truth) / jack.std_error
        assert np.all(z < 4.0), (seed, z)


def test_voltage_clusters_give_larger_errors_than_trial_clusters(identified):
    """The three trials of a voltage share one model error: clustered by voltage the errors grow (measured 1.6-1.9 x)."""
    by_trial = U.identification_uncertainty(identified.thermal, identified.angle, identified.trials)
    by_v = U.voltage_clustered(identified.thermal, identified.angle, identified.trials)
    ratio = np.array([by_v[n] for n in U.THERMAL_NAMES + U.ANGLE_NAMES]) / np.r_[
        by_trial["thermal"].robust_std_error, by_trial["angle"].robust_std_error]
    assert np.all(ratio > 1.2)


def test_white_standard_errors_are_too_small_for_the_angle_fit(identified):
    """Camera noise enters eq. (1) as an input: its residual is coloured, the white SE undercovers."""
    unc = U.angle_standard_errors(identified.angle, identified.trials)
    assert np.all(unc.robust_std_error > 1.2 * unc.std_error)


def test_profile_b1_has_its_minimum_at_the_fit(identified):
    b1 = identified.thermal.b1
    prof = B.profile_b1(identified.trials, b1 + np.array([-4e-5, 0.0, 4e-5]))
    assert prof["rmse_K"][1] <= prof["rmse_K"].min() + 1e-6
    assert prof["coefficients"][1, 0] == pytest.approx(identified.thermal.b2, rel=1e-3)
    # along the valley b2 moves against b1 (the trade-off)
    assert np.sign(prof["coefficients"][2, 0] - prof["coefficients"][0, 0]) == -1


def test_combinations_are_sorted_and_unit(identified):
    combos = B.combination_errors(U.thermal_standard_errors(identified.thermal, identified.trials))
    errs = [e for _, e in combos]
    assert errs == sorted(errs)
    for d, _ in combos:
        assert np.linalg.norm(d) == pytest.approx(1.0)


def test_identify_json_has_std_error_and_leave_one_voltage_out(data_dir):
    out = subprocess.run([sys.executable, "-m", "tpf", "identify", str(data_dir), "--json"],
                         capture_output=True, text=True, check=True)
    js = json.loads(out.stdout)
    assert set(js["std_error"]) == {"b1", "b2", "b3", "b4", "b5", "c_over_k_s", "b_over_k_s"}
    assert all(v > 0 for v in js["std_error"].values())
    assert set(js["leave_one_voltage_out"]) == {"4.0", "3.6", "3.0", "2.4", "1.8"}
    assert set(js["std_error_trial_clustered"]) == set(js["std_error"]) == set(js["std_error_voltage_clustered"])
    assert js["std_error_method"].startswith("jackknife over 5 voltages") and js["t_critical_95"] > 2.7
    for q in js["leave_one_voltage_out"].values():
        c = q["coefficients"]
        assert set(c) >= {"b1", "b2", "b3", "b4", "b5", "c_over_k_s", "b_over_k_s", "c", "b", "k_s"}
        assert abs(c["b1"] - js["b1"]) < 6 * js["std_error"]["b1"]
        # measured: 0.107-0.141 K and 0.08-0.35 deg; a held-out voltage is predicted almost as well as fitted
        assert 0.05 < q["temperature_rmse_K"] < 0.25
        assert 0.02 < q["angle_rmse_deg"] < 0.6
    assert js["b1"] == pytest.approx(0.9955, abs=5e-4)


def test_two_voltages_report_trial_clustered_errors_and_say_so(tmp_path):
    """Records at two voltages admit no jackknife over voltages: ``std_error`` keeps its keys, holds the
    trial-clustered errors, and ``std_error_method`` says why (identification itself still works)."""
    directory = make_valid_directory(tmp_path / "two")
    js = U.identify_report(tpf.identify(directory))
    assert set(js["std_error"]) == {"b1", "b2", "b3", "b4", "b5", "c_over_k_s", "b_over_k_s"}
    assert js["std_error"] == js["std_error_trial_clustered"]
    assert js["std_error_method"].startswith("trial-clustered sandwich: records at 2 voltages")
    assert math.isfinite(js["t_critical_95"]) and js["t_critical_95"] > 1.96

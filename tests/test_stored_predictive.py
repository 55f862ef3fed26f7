"""Chapter 10's stored studies (book/data/stored): each recomputed in part and compared with the file.

``predictive-choices`` (the lead, horizon, move-weight and move-blocking studies), ``mpc-state`` (the MPC's
state) and ``predictive-sweep`` (every controller from 0.02 to 0.15 Hz) are loaded by the chapter; here
every candidate of each choice study at one run, every state at two frequencies and one frequency of the
sweep are run again and must give the stored RMS errors. ``python -m tpfbook stored NAME --force`` remakes a file that fails.
"""

from __future__ import annotations

import numpy as np
import pytest

from tpf.control import predictive_angle_model
from tpf.control.mpc import DEFAULT_HORIZON_S
from tpfbook import predictive
from tpfbook.sweep import stored_bounds

#: Relative tolerance of a recomputed RMS against the stored one. The recomputation is the same code on
#: the same inputs; what differs across machines is rounding. The closed loop amplifies it through its
#: discrete steps (the ADC's quantisation, the QP's active set): measured, nudging eq. (7)'s b1 and b3 by
#: 1e-9 or 1e-7 (relative) moved the RMS of a horizon-study MPC run by up to 7e-5 and of a preview run by
#: 1.2e-5 (relative). Ten times the largest of those.
RTOL = 1e-3

#: Per choice study, every candidate recomputed at one (frequency [Hz], seed), spread over the study
#: frequencies and both seeds.
CHOICE_PARTS = (("lead", 0.125, 101), ("horizon", 0.085, 102), ("move weight", 0.025, 102),
                ("blocking", 0.045, 101))


@pytest.fixture(scope="module")
def choices(identified):
    return predictive.choice_studies(identified)


@pytest.mark.parametrize("key, frequency, seed", CHOICE_PARTS)
def test_every_candidate_of_each_stored_choice_study_recomputes_at_one_run(identified, choices, key,
                                                                          frequency, seed):
    kept = choices[key]
    part = predictive.compute_choice_studies(identified, keys=(key,), frequencies=(frequency,),
                                             seeds=(seed,))[key]
    j, s = kept.frequency_Hz.index(frequency), kept.seeds.index(seed)
    assert part.values == kept.values
    np.testing.assert_allclose(part.rms_deg[:, 0, 0], kept.rms_deg[:, j, s], rtol=RTOL)


def test_the_stored_choice_studies_are_complete_and_give_the_chapters_choices(choices):
    assert set(choices) == set(predictive.CHOICES)
    for key, (_, _, values, seeds) in predictive.CHOICES.items():
        study = choices[key]
        assert study.values == values and study.seeds == seeds
        assert study.frequency_Hz == predictive.STUDY_FREQUENCIES
        assert study.rms_deg.shape == (len(values), len(predictive.STUDY_FREQUENCIES), len(seeds))
        assert np.isfinite(study.rms_deg).all() and (study.rms_deg > 0).all()
    assert choices["lead"].best == 0.05
    assert DEFAULT_HORIZON_S in choices["horizon"].within() and 4.0 not in choices["horizon"].within()
    blocking = choices["blocking"].score
    assert abs(blocking[1] / blocking[0] - 1.0) < 1e-3      # the chapter's move blocking costs no score


@pytest.mark.parametrize("frequency", (0.125, 0.045))
def test_every_state_of_the_stored_mpc_state_study_recomputes_at_one_frequency(identified, frequency):
    kept = predictive.mpc_state_study(identified)
    part = predictive.compute_mpc_state_study(identified, frequencies=(frequency,))
    assert part.values == kept.values == predictive.MPC_STATES
    j = kept.frequency_Hz.index(frequency)
    np.testing.assert_allclose(part.rms_deg[:, 0, 0], kept.rms_deg[:, j, 0], rtol=RTOL)
    assert kept.best == predictive.MPC_STATES[0]            # the chapter's finding: eq. (7)'s estimate


def test_one_frequency_of_the_stored_sweep_recomputes(identified):
    kept = predictive.predictive_sweep(identified)
    part = predictive.compute_predictive_sweep(identified, frequencies=(0.06,))
    i = int(np.argmin(np.abs(kept.frequency_Hz - 0.06)))
    assert part.controllers == kept.controllers
    # the sweep's predictive controllers get the selected angle model; the chapter passes the softening spring
    assert predictive_angle_model(identified) == identified.angle_softening
    for name in kept.controllers:
        np.testing.assert_allclose(part.rms_deg[name][0], kept.rms_deg[name][i], rtol=RTOL, err_msg=name)
        np.testing.assert_allclose(part.phase_lag_s[name][0], kept.phase_lag_s[name][i], rtol=RTOL, atol=1e-9)
        np.testing.assert_allclose(part.max_fibre_C[name][0], kept.max_fibre_C[name][i], rtol=RTOL)


def test_the_stored_sweep_carries_the_stored_bounds_and_the_json_contract(identified):
    sw = predictive.predictive_sweep(identified)
    assert tuple(sw.frequency_Hz) == predictive.PREDICTIVE_SWEEP_FREQUENCIES and sw.seeds == (1,)
    bounds = stored_bounds(sw.frequency_Hz.tolist())
    assert set(sw.bounds) == set(bounds) and all(np.array_equal(sw.bounds[k], bounds[k]) for k in bounds)
    out = sw.to_json()
    assert {"frequency_Hz", "rms_deg", "phase_lag_s", "crossing_2deg_Hz", "ratio_to_bound"} <= set(out)
    assert not sw.bound_violations(tolerance=0.005)      # within the stored bounds' 0.2 s grid (chapter 10)

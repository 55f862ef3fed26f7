"""The stored studies of chapters 5 and 8 (:mod:`tpfbook.stored_studies`), each recomputed in part.

The chapters load these instead of computing them; here a representative part of each is recomputed
from the library and compared with the stored numbers to the tolerances of
:data:`tpfbook.reproducibility.TOLERANCES` (measured across machines and code paths). A change that
moves a stored number fails here; ``python -m tpfbook stored NAME --force`` remakes the file.
"""

from __future__ import annotations

import numpy as np
import pytest

from tpfbook import stored, stored_studies as S
from tpfbook.reproducibility import TOLERANCES
from tpfbook.sweep import SWEEP_FREQUENCIES, SweepResult


def test_the_stored_bootstrap_is_its_first_resamples_recomputed(identified):
    kept = S.ident_bootstrap(identified)
    assert kept["thermal"].shape == (S.BOOTSTRAP_RESAMPLES, 5) and kept["angle"].shape == (S.BOOTSTRAP_RESAMPLES, 2)
    fresh = S.compute_bootstrap(identified, n_resamples=3)      # one random stream: the same first resamples
    for key in ("thermal", "angle"):
        np.testing.assert_allclose(fresh[key], kept[key][:3], rtol=TOLERANCES["identification"].value, atol=0.0)


def test_the_stored_sweep_is_one_frequency_recomputed(identified):
    kept = S.beyond_sweep(identified)
    assert isinstance(kept, SweepResult) and kept.controllers == S.SWEEP_CONTROLLERS
    np.testing.assert_allclose(kept.frequency_Hz, np.sort(np.asarray(SWEEP_FREQUENCIES, float)))
    assert not kept.bound_violations() and set(kept.crossings()) >= set(S.SWEEP_CONTROLLERS)
    f = 0.06
    i = int(np.argmin(np.abs(kept.frequency_Hz - f)))
    fresh = S.compute_beyond_sweep(identified, frequencies=(f,), workers=1)
    for name in S.SWEEP_CONTROLLERS:
        for field, tol in (("rms_deg", "rms_deg"), ("phase_lag_s", "phase_lag_s"), ("max_fibre_C", "max_fibre_C")):
            got, want = getattr(fresh, field)[name][0], getattr(kept, field)[name][i]
            np.testing.assert_allclose(got, want, rtol=0.0, atol=TOLERANCES[tol].value, err_msg=f"{name} {field}")


@pytest.mark.parametrize("load", [S.ident_bootstrap, S.beyond_sweep])
def test_a_stored_study_refuses_another_identification(identified, load, monkeypatch):
    other = dict(stored.identification_inputs(identified))
    other["R_o_ohm"] *= 1 + 1e-3
    monkeypatch.setattr(stored, "identification_inputs", lambda ident: other)
    with pytest.raises(stored.StaleResultError, match="R_o_ohm differ"):
        load(identified)

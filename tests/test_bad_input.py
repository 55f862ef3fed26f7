"""Bad input (issue 6): malformed files, non-physical parameters, unbounded commands, unsafe writes.

Every case of :func:`bad_input_catalogue.file_cases` (tests/bad_input_catalogue.py) must give its specific
:mod:`tpf.errors` exception in the library and, on the command line
(``python -m tpf identify DIR``), exit status 2 with one line naming the file
and no traceback. Every case of :func:`bad_input_catalogue.parameter_cases` must be
refused when the object is made. Outputs must be written atomically and never
replace a file without ``--force``.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

import tpf.data.schema as tdata
import tpf.experiments as texp
import bad_input_catalogue as catalogue
from tpf.cli import main
from tpf.control.pi import EstimatedTemperatureController
from tpf.data.schema import atomic_write_text, read_directory, read_trial, write_trial
from tpf.errors import OverwriteError, ParameterError, TPFError
from tpf.models import thermal_inverse
from tpf.params import AngleModel, Bridge, ControllerConfig, ThermalModel
from tpf.rig import Reading

FILE_CASES = catalogue.file_cases()
PARAMETER_CASES = catalogue.parameter_cases()
REPO = Path(__file__).absolute().parent.parent


def _target(case: catalogue.BadFileCase, directory: Path, given: Path) -> Path:
    return directory / case.target if case.target else given


def _leftovers(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir() if p.name.startswith(".") or p.suffix == ".tmp")


# --------------------------------------------------------------------------- files
def test_the_valid_directory_is_valid(tmp_path):
    """The base every file case spoils must itself pass, or the cases would prove nothing."""
    from tpf.identify import identify

    catalogue.make_valid_directory(tmp_path)
    data = read_directory(tmp_path)
    assert len(data.trials) == 2
    result = identify(tmp_path)
    assert 0.0 < result.thermal.b1 < 1.0


@pytest.mark.parametrize("case", FILE_CASES, ids=[c.name for c in FILE_CASES])
def test_file_case_raises_its_error(case, tmp_path):
    exc = catalogue.check_file_case(case, tmp_path)
    assert exc is not None, f"{case.name}: accepted"
    assert isinstance(exc, case.error), f"{case.name}: {type(exc).__name__}: {exc}"
    assert isinstance(exc, TPFError)
    message = str(exc)
    assert "\n" not in message
    assert (case.target or str(tmp_path)) in message


@pytest.mark.parametrize("case", FILE_CASES, ids=[c.name for c in FILE_CASES])
def test_file_case_on_the_command_line(case, tmp_path, capsys):
    given = case.apply(catalogue.make_valid_directory(tmp_path))
    status = main(["identify", str(given)])
    out, err = capsys.readouterr()
    assert status == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("tpf: error: ")
    assert "Traceback" not in err
    assert _target(case, tmp_path, given).name in lines[0]


# A few cases in real processes: exit status, one line, no traceback. (All cases run in-process above.)
SUBPROCESS_CASES = ("missing_column", "v_out_in_mV", "nan_value", "empty_file", "time_backwards",
                    "uneven_sampling", "rig_json_missing", "rig_json_malformed", "no_trials", "not_utf8")


def test_file_cases_in_a_real_process(tmp_path):
    cases = [c for c in FILE_CASES if c.name in SUBPROCESS_CASES]
    assert len(cases) == len(SUBPROCESS_CASES)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH", "")) if p))

    def one(case):
        d = tmp_path / case.name
        d.mkdir()
        given = case.apply(catalogue.make_valid_directory(d))
        proc = subprocess.run([sys.executable, "-m", "tpf", "identify", str(given)], capture_output=True,
                              text=True, env=env, cwd=tmp_path, timeout=120)
        return case, d, given, proc

    with ThreadPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(one, cases))
    for case, d, given, proc in results:
        assert proc.returncode == 2, (case.name, proc.stderr)
        assert proc.stdout == ""
        assert "Traceback" not in proc.stderr, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1, (case.name, proc.stderr)
        assert _target(case, d, given).name in lines[0]


def test_byte_order_mark_and_extra_columns_are_accepted(tmp_path):
    """Not over-strict: a spreadsheet's BOM, reordered and extra columns are fine."""
    catalogue.make_valid_directory(tmp_path)
    path = tmp_path / "step_4.0V_trial1.csv"
    reference = read_trial(path, 0.01)
    lines = path.read_text().splitlines()
    cols = lines[0].split(",")
    order = [4, 0, 3, 1, 2]
    out = [",".join([cols[i] for i in order] + ["note"])]
    for line in lines[1:]:
        cells = line.split(",")
        out.append(",".join([cells[i] for i in order] + ["x"]))
    path.write_bytes(b"\xef\xbb\xbf" + ("\r\n".join(out) + "\r\n").encode())
    again = read_trial(path, 0.01)
    np.testing.assert_array_equal(again.v_out_V, reference.v_out_V)
    np.testing.assert_array_equal(again.angle_deg, reference.angle_deg)


# --------------------------------------------------------------------------- parameters
@pytest.mark.parametrize("case", PARAMETER_CASES, ids=[c.name for c in PARAMETER_CASES])
def test_parameter_case_is_refused_when_made(case):
    exc = catalogue.check_parameter_case(case)
    assert exc is not None, f"{case.name}: accepted"
    assert isinstance(exc, case.error), f"{case.name}: {type(exc).__name__}: {exc}"
    if case.error is ParameterError:
        assert isinstance(exc, TPFError)
    assert "\n" not in str(exc) and str(exc)


def test_parameter_cases_are_really_refused_not_crashing():
    """Each refusal is a deliberate check, not an accident (a TypeError or ZeroDivisionError)."""
    for case in PARAMETER_CASES:
        exc = catalogue.check_parameter_case(case)
        assert not isinstance(exc, (TypeError, ZeroDivisionError, AttributeError)), case.name


def test_parameter_cases_are_distinct_and_many():
    names = [c.name for c in PARAMETER_CASES] + [c.name for c in FILE_CASES]
    assert len(set(names)) == len(names)


# --------------------------------------------------------------------------- eq. (8) near a zero denominator
TH_SINGULAR = ThermalModel(b1=0.9955, b2=0.0022, b3=0.013, b4=-0.19, b5=-0.026)  # b3 + b5 dR = 0 at dR = 0.5
ANGLE = AngleModel(c=7.6e-7, b=4.8e-5, k_s=1.04e-4)


class _SetEstimator:
    """A :class:`~tpf.control.estimate.TemperatureEstimator` whose ``dR`` the test sets."""

    def __init__(self, dR: float) -> None:
        self.R_o = 0.8
        self.dR = dR
        self.R = self.R_o + dR
        self.estimate = 0.0
        self.ready = True
        self.valid = True

    def start(self, v_out: float, v_e: float) -> None:
        pass

    def update(self, v_out: float, v_e: float) -> float:
        return self.estimate


def _commands(dR: float, theta_d_deg: float, n: int = 5, **kw):
    ctrl = EstimatedTemperatureController(TH_SINGULAR, ANGLE, Bridge(), feedforward=True,
                                          estimator=_SetEstimator(dR), **kw)
    reading = Reading(0.2, 0.0, 0.0, math.nan)
    ctrl.reset(reading)
    v = [ctrl.command(reading, theta_d_deg)[0] for _ in range(n)]
    return np.array(v), ctrl.trace()["u_ff"], ctrl


ROOT = -TH_SINGULAR.b3 / TH_SINGULAR.b5
NEAR_ROOT = sorted({ROOT, math.nextafter(ROOT, 0.0), math.nextafter(ROOT, 1.0), ROOT - 1e-12, ROOT + 1e-12,
                    ROOT - 1e-9, ROOT + 1e-9, ROOT - 1e-6, ROOT + 1e-6, ROOT - 1e-3, ROOT + 1e-3, ROOT + 0.1})


@pytest.mark.parametrize("dR", NEAR_ROOT)
@pytest.mark.parametrize("theta_d_deg", [-2.0, 0.0, 0.5, 8.0, 16.0])
def test_feedforward_bounded_near_zero_denominator(dR, theta_d_deg):
    v, u_ff, ctrl = _commands(dR, theta_d_deg)
    cfg = ControllerConfig()
    assert np.all(np.isfinite(u_ff))
    assert np.all(np.abs(u_ff) <= ctrl.u_ff_limit + 1e-12)
    assert ctrl.u_ff_limit <= 4.0 * cfg.v_max_V**2
    assert np.all((v >= cfg.v_min_V) & (v <= cfg.v_max_V))


def test_feedforward_bound_is_active_where_eq8_blows_up():
    """Where the unbounded eq. (8) would ask for more than the bound, the bound is what is used."""
    dR = ROOT - 1e-7                          # denominator 2.6e-9 > 0: eq. (8) alone gives ~1e6 V^2
    den = TH_SINGULAR.b3 + TH_SINGULAR.b5 * dR
    assert 0 < den < 1e-8
    raw = thermal_inverse(TH_SINGULAR, 0.5, 0.0, dR)
    assert abs(raw) > 1e4
    _, u_ff, ctrl = _commands(dR, 8.0, u_ff_limit=10.0)
    assert np.max(np.abs(u_ff)) == pytest.approx(10.0)


def test_thermal_inverse_refuses_a_non_positive_denominator():
    with pytest.raises(ParameterError):
        thermal_inverse(TH_SINGULAR, 1.0, 0.0, ROOT)
    with pytest.raises(ParameterError):
        thermal_inverse(TH_SINGULAR, 1.0, 0.0, ROOT + 0.1)
    out = thermal_inverse(TH_SINGULAR, np.ones(3), np.zeros(3), np.array([0.0, ROOT, ROOT + 0.1]))
    assert np.isfinite(out[0]) and np.isnan(out[1]) and np.isnan(out[2])


# --------------------------------------------------------------------------- outputs
def test_atomic_write_refuses_to_overwrite(tmp_path):
    path = tmp_path / "out.txt"
    atomic_write_text(path, "first\n")
    with pytest.raises(OverwriteError, match="out.txt"):
        atomic_write_text(path, "second\n")
    assert path.read_text() == "first\n"
    atomic_write_text(path, "second\n", force=True)
    assert path.read_text() == "second\n"
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize("when", ["rename", "write"])
@pytest.mark.parametrize("error", [KeyboardInterrupt, OSError])
def test_interrupted_write_leaves_nothing(tmp_path, monkeypatch, when, error):
    """An interruption while writing or renaming leaves neither the target nor a temporary file."""
    path = tmp_path / "step_4.0V_trial1.csv"
    if when == "rename":
        def boom(src, dst):
            raise error("interrupted")
        monkeypatch.setattr(tdata.os, "replace", boom)
    else:
        real_fdopen = os.fdopen

        class HalfFile:
            def __init__(self, fh):
                self.fh = fh

            def __enter__(self):
                return self

            def __exit__(self, *exc):
                self.fh.close()
                return False

            def write(self, text):
                self.fh.write(text[: len(text) // 2])
                self.fh.flush()
                raise error("interrupted")

        monkeypatch.setattr(tdata.os, "fdopen", lambda fd, *a, **k: HalfFile(real_fdopen(fd, *a, **k)))
    t = np.arange(5) * 0.01
    with pytest.raises(error):
        write_trial(path, t, t + 0.1, t, t + 25.0, t)
    assert not path.exists()
    assert _leftovers(tmp_path) == []


def test_interrupted_write_keeps_the_old_file(tmp_path, monkeypatch):
    path = tmp_path / "rig.json"
    atomic_write_text(path, '{"old": true}\n')
    monkeypatch.setattr(tdata.os, "replace", lambda s, d: (_ for _ in ()).throw(KeyboardInterrupt()))
    with pytest.raises(KeyboardInterrupt):
        atomic_write_text(path, '{"new": true}\n', force=True)
    assert path.read_text() == '{"old": true}\n'
    assert _leftovers(tmp_path) == []


def test_interrupted_generate_data_leaves_only_whole_files(tmp_path, monkeypatch):
    real = texp.run_step_experiment
    calls = {"n": 0}

    def flaky(rig, v_ref, v_min=0.1, duration_s=texp.STEP_RECORD_S):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(rig, v_ref, v_min, duration_s=6.0)

    monkeypatch.setattr(texp, "run_step_experiment", flaky)
    with pytest.raises(KeyboardInterrupt):
        texp.generate_identification_data(tmp_path, voltages=(4.0, 3.0), trials=2)
    assert sorted(p.name for p in tmp_path.iterdir()) == []   # a data set is written whole or not at all
    calls["n"] = 10
    files = texp.generate_identification_data(tmp_path, voltages=(4.0, 3.0), trials=2)
    assert len(files) == 5 and _leftovers(tmp_path) == []
    for path in files[:-1]:
        assert len(read_trial(path, 0.01)) == 601                        # each one whole
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    with pytest.raises(OverwriteError):
        texp.generate_identification_data(tmp_path, voltages=(4.0, 3.0), trials=2)
    calls["n"] = 0
    with pytest.raises(KeyboardInterrupt):                              # --force, interrupted: the old set stays
        texp.generate_identification_data(tmp_path, seed=1, voltages=(4.0, 3.0), trials=2, force=True)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_cli_generate_data_refuses_to_overwrite(tmp_path, capsys):
    existing = tmp_path / "rig.json"
    existing.write_text("keep me\n")
    assert main(["generate-data", str(tmp_path), "--seed", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "rig.json" in err[0] and "--force" in err[0]
    assert existing.read_text() == "keep me\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rig.json"]


def test_cli_track_refuses_to_overwrite_a_recording(tmp_path, capsys):
    rrd = tmp_path / "run.rrd"
    rrd.write_bytes(b"old")
    assert main(["track", "--frequency", "0.06", "--controller", "feedback", "--rrd", str(rrd)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "run.rrd" in err[0] and "--force" in err[0]
    assert rrd.read_bytes() == b"old"


def test_interrupted_recording_leaves_nothing(tmp_path, monkeypatch):
    from tpf.control.factory import build_controller
    from tpf.loop import run
    from tpf.record import save_rrd
    from tpf.rig.virtual import VirtualRig

    th = ThermalModel(b1=0.9955, b2=0.0022, b3=0.013, b4=-0.19, b5=0.016)
    rig = VirtualRig(seed=0, camera=False)
    res = run(rig, build_controller("feedback", th, ANGLE, rig), lambda t: 0.0 * t, 0.5)
    path = tmp_path / "run.rrd"

    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "fsync", boom)    # interrupted while the recording is being written out
    with pytest.raises(KeyboardInterrupt):
        save_rrd(res, path)
    monkeypatch.undo()
    assert not path.exists() and _leftovers(tmp_path) == []
    path.write_bytes(b"old")
    with pytest.raises(OverwriteError):
        save_rrd(res, path)
    assert path.read_bytes() == b"old"


# --------------------------------------------------------------------------- command-line usage
USAGE_CASES = [
    ["track", "--frequency", "0.03", "--controller", "bang-bang"],
    ["track", "--frequency", "0", "--controller", "feedback"],
    ["track", "--frequency", "-0.03", "--controller", "feedback"],
    ["track", "--frequency", "nan", "--controller", "feedback"],
    ["track", "--frequency", "fast", "--controller", "feedback"],
    ["track", "--frequency", "0.03", "--controller", "feedback", "--periods", "0"],
    ["track", "--frequency", "0.03", "--controller", "feedback", "--seed", "-1"],
    ["track", "--controller", "feedback"],
    ["generate-data", "somewhere", "--seed", "-1"],
    ["generate-data", "somewhere", "--seed", "zero"],
    ["reproduce", "--seed", "-5"],
    ["bench", "--repeats", "0"],
    ["identify"],
    ["identify", "somewhere", "--method", "guess"],
    ["no-such-command"],
    [],
]


@pytest.mark.parametrize("argv", USAGE_CASES, ids=[" ".join(a) or "(none)" for a in USAGE_CASES])
def test_cli_usage_errors(argv, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in err

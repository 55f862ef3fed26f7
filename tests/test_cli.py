"""The command line: JSON contracts, exit codes, one-line errors."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).absolute().parent.parent
#: The book's package from this checkout, whatever else is installed.
BOOK_ENV = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (str(REPO), str(REPO / "book"),
                                                                    os.environ.get("PYTHONPATH", "")) if p))

PAPER = {"0.03": {"feedback": 1.955, "proposed": 1.286}, "0.06": {"feedback": 2.787, "proposed": 1.262}}


def tpf(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "tpf", *map(str, args)], capture_output=True, text=True, cwd=cwd,
                          timeout=600)


def tpfbook(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "tpfbook", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, env=BOOK_ENV, timeout=600)


def _json(proc):
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_identify_json_shape(data_dir):
    out = _json(tpf("identify", data_dir, "--json"))
    for key in ("b1", "b2", "b3", "b4", "b5", "c", "b", "k_s"):
        assert isinstance(out[key], float)
    assert set(out["fit"]) >= {"temperature_rmse_K", "angle_rmse_deg"}


def test_reproduce_json_shape():
    out = _json(tpf("reproduce", "--json"))
    assert out["paper_rms_deg"] == PAPER
    for f in ("0.03", "0.06"):
        assert set(out["rms_deg"][f]) >= {"feedback", "proposed", "kalman"}
        assert out["rms_deg"][f]["proposed"] < out["rms_deg"][f]["feedback"]
    est = out["estimation_rms_K"]
    assert set(est) >= {"model", "kalman"} and all(v > 0 for v in est.values())
    assert set(out["parameters"]) >= {"b1", "b2", "b3", "b4", "b5", "c", "b", "k_s", "fit"}
    # the seed's own coverage, and the ten seeds after it beside it (two Table III frequencies each)
    assert 0.0 < out["kalman_2sigma_coverage"] <= 1.0
    spread = out["kalman_2sigma_coverage_seeds"]
    assert spread["n"] == 20 and spread["seeds"] == list(range(2, 12))
    assert 0.0 < spread["min"] <= spread["mean"] <= 1.0


# `python -m tpf reproduce` printing the table: tests/test_readme.py, which runs the command once and
# compares its whole output with the README's block.


def test_track_json_shape_and_rrd(tmp_path):
    rrd = tmp_path / "run.rrd"
    out = _json(tpf("track", "--frequency", "0.06", "--controller", "feedback", "--json", "--rrd", rrd))
    assert set(out) >= {"rms_deg", "max_fibre_temperature_C", "saturated_fraction"}
    assert rrd.stat().st_size > 0
    again = tpf("track", "--frequency", "0.06", "--controller", "feedback", "--rrd", rrd)
    assert again.returncode == 2 and "already exists" in again.stderr


@pytest.mark.parametrize("kind", ["kalman", "antagonistic", "preview", "mpc"])
def test_track_other_controllers(kind):
    out = _json(tpf("track", "--frequency", "0.06", "--controller", kind, "--periods", "1", "--json"))
    assert out["rms_deg"] > 0 and out["max_fibre_temperature_C"] < 150


def test_bench_json_shape():
    out = _json(tpfbook("bench", "--json", "--repeats", "1", "--no-batched"))
    assert out["closed_loop_100s_median_s"] > 0
    assert 0 < out["import_median_s"] < 60
    steps = out["controller_step_s"]
    assert set(steps) == {"feedback", "proposed", "kalman", "antagonistic", "preview", "mpc"}
    for st in steps.values():
        assert 0 < st["median"] <= st["p99"] <= st["max"] and st["samples"] == 6000


def _copy(data_dir, tmp_path):
    d = tmp_path / "d"
    shutil.copytree(data_dir, d)
    return d


def _one_line_error(proc, *needles):
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    for n in needles:
        assert n in lines[0], lines[0]


def test_bad_input_missing_column(data_dir, tmp_path):
    d = _copy(data_dir, tmp_path)
    f = d / "step_3.0V_trial1.csv"
    f.write_text(f.read_text().replace("angle_deg", "angle"))
    _one_line_error(tpf("identify", d), "step_3.0V_trial1.csv", "angle_deg")


def test_bad_input_nan(data_dir, tmp_path):
    d = _copy(data_dir, tmp_path)
    f = d / "step_3.0V_trial2.csv"
    lines = f.read_text().splitlines()
    parts = lines[100].split(",")
    parts[2] = "nan"
    lines[100] = ",".join(parts)
    f.write_text("\n".join(lines) + "\n")
    _one_line_error(tpf("identify", d), "step_3.0V_trial2.csv", "NaN")


def test_bad_input_uneven_sampling(data_dir, tmp_path):
    d = _copy(data_dir, tmp_path)
    f = d / "step_1.8V_trial1.csv"
    lines = f.read_text().splitlines()
    del lines[50]
    f.write_text("\n".join(lines) + "\n")
    _one_line_error(tpf("identify", d), "step_1.8V_trial1.csv", "uneven sampling")


def test_bad_input_missing_rig_json(data_dir, tmp_path):
    d = _copy(data_dir, tmp_path)
    (d / "rig.json").unlink()
    _one_line_error(tpf("identify", d), "rig.json")


def test_bad_input_unknown_controller():
    _one_line_error(tpf("track", "--frequency", "0.03", "--controller", "bangbang"), "unknown controller")


def test_bad_input_bad_usage():
    _one_line_error(tpf("track", "--frequency", "fast", "--controller", "proposed"), "invalid float")
    _one_line_error(tpf("identify"), "directory")


@pytest.mark.parametrize("command", ["sweep", "bounds", "monte-carlo", "faults", "bench", "stored"])
def test_the_studies_are_the_books_commands(command):
    """``python -m tpf`` runs the library's jobs only; the studies are ``python -m tpfbook COMMAND``."""
    _one_line_error(tpf(command), "invalid choice", command)
    assert tpfbook(command, "--help").returncode == 0


def test_book_bad_usage_is_one_line(tmp_path):
    _one_line_error(tpfbook("sweep", "--frequencies", "fast"), "invalid float")
    _one_line_error(tpfbook("sweep", "--controllers", "pid"), "unknown controller 'pid'")
    _one_line_error(tpfbook("bounds", "--frequencies", "-1", "--output", tmp_path / "b.json"), "> 0 Hz")
    _one_line_error(tpfbook("nosuch"), "invalid choice")
    assert list(tmp_path.iterdir()) == []

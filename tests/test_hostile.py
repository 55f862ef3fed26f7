"""Hostile input (issue 15): full disks, interrupts, concurrent runs, device nodes, absurd numbers, odd files.

Every case ends with exit status 2 and one line naming the problem (no
traceback, no raw ``[Errno N]`` text, no newline from a path), or, for a
harmless variant (a byte-order mark, CRLF line ends, reordered or extra
columns), succeeds; and nothing is lost or left behind: no temporary file, no
half-written data set, no replaced device node. Cases are generated in
temporary directories. The full-disk and read-only cases mount a small tmpfs
and are skipped (with the reason) where mounting is not permitted.
"""

from __future__ import annotations

import json
import math
import os
import resource
import shutil
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import bad_input_catalogue as faults
from tpf import data_dir as default_data_dir
from tpf.cli import main
from tpfbook.cli import main as book_main
from tpf.data.schema import read_directory, write_rig_json, write_trial
from tpf.errors import (BusyError, DataError, FileAccessError, OverwriteError, ParameterError,
                        SchemaError, TPFError)
from tpf.identify import identify, prepare_trial
from tpf.loop import tracking_run
from tpf.models import simulate_thermal
from tpf.params import Bridge, Instruments, ThermalModel
from tpf.safeio import AtomicDirectory, Terminated, atomic_write_bytes

REPO = Path(__file__).absolute().parent.parent
ENV = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (str(REPO), str(REPO / "book"),
                                                               os.environ.get("PYTHONPATH", "")) if p))
#: The studies' commands: ``python -m tpfbook`` (the book's), the others ``python -m tpf``.
BOOK_COMMANDS = ("sweep", "bounds", "monte-carlo", "faults", "bench", "reproducibility")


def module_of(argv) -> str:
    """The command line ``argv`` is for: ``tpfbook`` for a study, else ``tpf``."""
    return "tpfbook" if argv and str(argv[0]) in BOOK_COMMANDS else "tpf"


def main_of(argv):
    """The in-process ``main`` of ``argv``'s command line (:func:`tpf.cli.main` or :func:`tpfbook.cli.main`)."""
    return book_main if module_of(argv) == "tpfbook" else main
TRIAL = "step_4.0V_trial1.csv"


def _track(data: Path) -> list:
    """A short tracking run (one period) on models identified from the small valid directory."""
    return ["track", "--controller", "proposed", "--frequency", "0.06", "--periods", "1", "--data", data]


# --------------------------------------------------------------------------- helpers
def _one_line(status: int, out: str, err: str, *fragments: str) -> str:
    """Assert exit 2, nothing on stdout, one clean line on stderr holding ``fragments``; return the line."""
    assert status == 2, (status, err)
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    line = lines[0]
    assert line.startswith("tpf"), line
    assert "Traceback" not in err and "[Errno" not in err, err
    for frag in fragments:
        assert frag in line, (frag, line)
    return line


def cli(capsys, *argv, fragments=()):
    status = main_of(argv)([str(a) for a in argv])
    out, err = capsys.readouterr()
    return _one_line(status, out, err, *fragments)


def _run(argv, **kw):
    return subprocess.run([sys.executable, "-m", module_of(argv), *map(str, argv)], capture_output=True, text=True,
                          env=ENV, timeout=kw.pop("timeout", 180), **kw)


def _proc_one_line(proc, *fragments) -> str:
    return _one_line(proc.returncode, proc.stdout, proc.stderr, *fragments)


def _leftovers(*directories: Path) -> list[str]:
    return sorted(p.name for d in directories if d.exists() for p in d.iterdir()
                  if p.name.startswith(".") or p.name.endswith(".tmp"))


@pytest.fixture(scope="module")
def valid_dir(tmp_path_factory) -> Path:
    return faults.make_valid_directory(tmp_path_factory.mktemp("valid"))


@pytest.fixture()
def spoil(valid_dir, tmp_path):
    """A fresh copy of the valid directory to spoil."""
    d = tmp_path / "data"
    shutil.copytree(valid_dir, d)
    return d


def _mounted(directory: Path, options: str):
    """Mount a tmpfs with ``options`` on ``directory``, yield it, unmount (skip where mounting is not permitted)."""
    directory.mkdir(exist_ok=True)
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(directory)], capture_output=True,
                          text=True)
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({proc.stderr.strip() or 'mount failed'}): needs root and "
                    "mount permission")
    yield directory
    subprocess.run(["umount", "-l", str(directory)], check=False)


@pytest.fixture()
def small_disk(tmp_path):
    """A mounted 200 kB tmpfs."""
    yield from _mounted(tmp_path / "disk", "size=200k")


@pytest.fixture()
def medium_disk(tmp_path):
    """A mounted 1 MB tmpfs: three trial files fit, the fourth does not."""
    yield from _mounted(tmp_path / "disk", "size=1m")


@pytest.fixture()
def read_only_disk(tmp_path):
    """A mounted read-only tmpfs (even root cannot write there)."""
    yield from _mounted(tmp_path / "ro", "ro,size=100k")


def _file_size_limit(nbytes: int):
    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (nbytes, nbytes))
    return limit


# =========================================================================== data lost or damaged
def test_full_disk_track_rrd_fails_cleanly(small_disk, valid_dir):
    rrd = small_disk / "x.rrd"
    proc = _run([*_track(valid_dir), "--rrd", rrd], timeout=120)      # hung before: rerun's own file sink
    _proc_one_line(proc, "x.rrd", "disk is full")
    assert os.listdir(small_disk) == []


def test_file_size_limit_track_rrd_fails_cleanly(tmp_path, valid_dir):
    rrd = tmp_path / "x.rrd"
    proc = _run([*_track(valid_dir), "--rrd", rrd], preexec_fn=_file_size_limit(300 * 1024), timeout=120)
    _proc_one_line(proc, "x.rrd", "file-size limit")
    assert os.listdir(tmp_path) == []


def test_full_disk_generate_data_leaves_nothing(medium_disk):
    target = medium_disk / "set"
    proc = _run(["generate-data", target])
    line = _proc_one_line(proc, "disk is full", ".csv")
    assert str(target) in line
    assert os.listdir(medium_disk) == []                   # no partial set, no staging directory
    proc = _run(["generate-data", medium_disk])            # the mount point itself (rename is impossible there)
    _proc_one_line(proc, "disk is full")
    assert os.listdir(medium_disk) == []


def test_file_size_limit_generate_data_leaves_nothing(tmp_path):
    target = tmp_path / "set"
    proc = _run(["generate-data", target], preexec_fn=_file_size_limit(100 * 1024))
    _proc_one_line(proc, "file-size limit", str(target))
    assert os.listdir(tmp_path) == []


def test_read_only_directory_is_refused_before_work(read_only_disk, capsys, valid_dir):
    cli(capsys, *_track(valid_dir), "--rrd", read_only_disk / "x.rrd", fragments=("x.rrd", "not writable"))
    cli(capsys, "generate-data", read_only_disk / "set", fragments=("set", "not writable"))


def _wait_for(predicate, proc, timeout=60.0):
    t0 = time.monotonic()
    while not predicate():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < timeout, "timed out"
        time.sleep(0.01)


def _staging(parent: Path) -> list[Path]:
    return [p for p in parent.rglob(".*tpf-new-*")]


def _default_sigint() -> None:
    """In the child, before exec: SIGINT to its default action, as a terminal's foreground job has it.

    A background job of a non-interactive shell (``pytest ... &`` in a script)
    inherits SIGINT ignored, and Python then keeps ignoring it: the interrupt
    tests would send a signal nobody receives.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(argv) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", module_of(argv), *map(str, argv)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=ENV, preexec_fn=_default_sigint)


def test_concurrent_generate_data_is_refused(tmp_path):
    target = tmp_path / "d"
    first = _start(["generate-data", target, "--seed", "0"])
    try:
        _wait_for(lambda: _staging(tmp_path), first)          # the first run holds the lock and is writing
        os.kill(first.pid, signal.SIGSTOP)                      # hold it there, deterministically
        second = _run(["generate-data", target, "--seed", "1"])
        _proc_one_line(second, str(target), "another tpf run")
        second = _run(["generate-data", target, "--seed", "1", "--force"])
        _proc_one_line(second, "another tpf run")
    finally:
        os.kill(first.pid, signal.SIGCONT)
    out, err = first.communicate(timeout=120)
    assert first.returncode == 0, err
    assert json.loads((target / "rig.json").read_text())["seed"] == 0
    assert len(list(target.iterdir())) == 16 and _leftovers(tmp_path, target) == []
    # an existing set is locked too: a --force run over it refuses a second one
    first = _start(["generate-data", target, "--seed", "2", "--force"])
    try:
        _wait_for(lambda: _staging(target), first)
        os.kill(first.pid, signal.SIGSTOP)
        _proc_one_line(_run(["generate-data", target, "--seed", "3", "--force"]), "another tpf run")
    finally:
        os.kill(first.pid, signal.SIGCONT)
    first.communicate(timeout=120)
    assert first.returncode == 0
    assert json.loads((target / "rig.json").read_text())["seed"] == 2


def test_sibling_data_sets_are_not_serialised(tmp_path):
    """The lock is per data set: writing ``a`` does not refuse writing its sibling ``b``."""
    with AtomicDirectory(tmp_path / "a", ["x"]) as out_a:
        with AtomicDirectory(tmp_path / "b", ["x"]) as out_b:
            out_a.write("x", b"a")
            out_b.write("x", b"b")
            with pytest.raises(BusyError):
                AtomicDirectory(tmp_path / "a", ["x"]).__enter__()
    assert sorted(os.listdir(tmp_path)) == ["a", "b"]     # no lock file, no staging left
    assert (tmp_path / "a" / "x").read_bytes() == b"a" and (tmp_path / "b" / "x").read_bytes() == b"b"


def _files(directory: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in directory.iterdir()}


@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)],
                         ids=["SIGINT", "SIGTERM"])
def test_interrupted_generate_data_leaves_nothing(tmp_path, sig, status):
    target = tmp_path / "d"
    proc = _start(["generate-data", target])
    _wait_for(lambda: any(len(list(s.iterdir())) >= 3 for s in _staging(tmp_path)), proc)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == status, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert os.listdir(tmp_path) == []                       # no partial set, no staging directory


def test_interrupt_case_with_sigint_ignored_in_the_parent(tmp_path):
    """The interrupt tests hold when the test run itself ignores SIGINT (a background job of a script)."""
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        target = tmp_path / "d"
        proc = _start(["generate-data", target])
        _wait_for(lambda: any(len(list(s.iterdir())) >= 3 for s in _staging(tmp_path)), proc)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        signal.signal(signal.SIGINT, old)
    assert proc.returncode == 130, err
    assert err.strip() == "tpf: interrupted"
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_interrupted_forced_generate_data_keeps_the_old_set(tmp_path, valid_dir, sig):
    target = tmp_path / "d"
    shutil.copytree(valid_dir, target)
    (target / "notes.txt").write_text("mine\n")
    before = _files(target)
    proc = _start(["generate-data", target, "--seed", "1", "--force"])
    _wait_for(lambda: any(len(list(s.iterdir())) >= 3 for s in _staging(target)), proc)
    proc.send_signal(sig)
    proc.communicate(timeout=60)
    assert proc.returncode in (130, 143)
    assert _files(target) == before                         # not a mix of two seeds
    read_directory(target)


def test_interrupted_recording_write_leaves_nothing(tmp_path, monkeypatch):
    path = tmp_path / "x.bin"

    def term(fd):
        raise Terminated()

    monkeypatch.setattr(os, "fsync", term)
    with pytest.raises(Terminated):
        atomic_write_bytes(path, b"data")
    monkeypatch.undo()
    assert os.listdir(tmp_path) == []


# --------------------------------------------------------------------------- --force and what is not ours
def _mknod_char(path: Path, like: str) -> None:
    st = os.stat(like)
    try:
        os.mknod(path, stat.S_IFCHR | 0o666, st.st_rdev)
    except PermissionError:
        pytest.skip("mknod is not permitted here (needs root)")


@pytest.mark.parametrize("like", ["/dev/null", "/dev/full"])
def test_force_never_replaces_a_device_node(tmp_path, capsys, like, valid_dir):
    node = tmp_path / "x.rrd"
    _mknod_char(node, like)
    cli(capsys, *_track(valid_dir), "--rrd", node, "--force", fragments=("x.rrd", "character device"))
    assert stat.S_ISCHR(os.lstat(node).st_mode)
    d = tmp_path / "set"
    d.mkdir()
    _mknod_char(d / "rig.json", like)
    cli(capsys, "generate-data", d, "--force", fragments=("rig.json", "character device"))
    assert stat.S_ISCHR(os.lstat(d / "rig.json").st_mode) and os.listdir(d) == ["rig.json"]


@pytest.mark.parametrize("kind", ["fifo", "directory", "symlink_outside", "dangling_symlink"])
def test_force_never_replaces_what_is_not_a_regular_file(tmp_path, capsys, kind, valid_dir):
    d = tmp_path / "set"
    d.mkdir()
    outside = tmp_path / "outside.txt"
    outside.write_text("keep me\n")
    target = d / TRIAL
    if kind == "fifo":
        os.mkfifo(target)
    elif kind == "directory":
        target.mkdir()
    elif kind == "symlink_outside":
        target.symlink_to(outside)
    else:
        target.symlink_to(tmp_path / "nowhere")
    words = {"fifo": "FIFO", "directory": "directory", "symlink_outside": "symbolic link",
             "dangling_symlink": "symbolic link"}[kind]
    cli(capsys, "generate-data", d, "--force", fragments=(TRIAL, words))
    assert outside.read_text() == "keep me\n" and os.listdir(d) == [TRIAL]
    rrd = tmp_path / "x.rrd"
    os.rename(target, rrd) if kind != "directory" else rrd.mkdir()
    cli(capsys, *_track(valid_dir), "--rrd", rrd, "--force", fragments=("x.rrd", words))
    assert outside.read_text() == "keep me\n"


def test_force_replaces_only_our_own_files(tmp_path, valid_dir):
    d = tmp_path / "set"
    shutil.copytree(valid_dir, d)          # a different set: 2 trials, other rig.json
    (d / "notes.txt").write_text("mine\n")
    (d / "step_4.0V_trial7.csv").write_bytes((valid_dir / TRIAL).read_bytes())  # not one of the new set's names
    assert main(["generate-data", str(d), "--force"]) == 0
    assert (d / "notes.txt").read_text() == "mine\n"
    assert (d / "step_4.0V_trial7.csv").exists()
    assert json.loads((d / "rig.json").read_text())["seed"] == 0
    assert _leftovers(tmp_path, d) == []
    assert oct(os.stat(d / TRIAL).st_mode & 0o777) == oct(0o666 & ~_umask())


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_new_files_get_the_usual_mode(tmp_path, capsys, valid_dir):
    rrd = tmp_path / "x.rrd"
    assert main([str(a) for a in [*_track(valid_dir), "--rrd", rrd]]) == 0
    capsys.readouterr()
    assert os.stat(rrd).st_mode & 0o777 == 0o666 & ~_umask()   # was 0600 while CSVs got 0644


@pytest.mark.parametrize("case", ["missing_parent", "parent_is_file", "exists", "is_directory", "empty_name"])
def test_rrd_target_checked_before_the_run(tmp_path, capsys, monkeypatch, case, valid_dir):
    import tpf.cli as tcli

    def no_run(*a, **k):
        raise AssertionError("the simulation ran before the target was checked")

    monkeypatch.setattr(tcli, "_Runner", no_run)
    (tmp_path / "file").write_text("x")
    (tmp_path / "old.rrd").write_bytes(b"old")
    (tmp_path / "dir.rrd").mkdir()
    target, words = {"missing_parent": (tmp_path / "no" / "x.rrd", "does not exist"),
                     "parent_is_file": (tmp_path / "file" / "x.rrd", "not a directory"),
                     "exists": (tmp_path / "old.rrd", "--force"),
                     "is_directory": (tmp_path / "dir.rrd", "directory"),
                     "empty_name": ("", "not a file name")}[case]
    cli(capsys, *_track(valid_dir), "--rrd", target, fragments=(words,))
    assert (tmp_path / "old.rrd").read_bytes() == b"old"


@pytest.mark.parametrize("case", ["empty", "missing_parent", "is_a_file"])
def test_generate_data_bad_directories(tmp_path, capsys, monkeypatch, case):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "file").write_text("x")
    target, words = {"empty": ("", "empty directory name"),
                     "missing_parent": (tmp_path / "no" / "d", "does not exist"),
                     "is_a_file": (tmp_path / "file", "not a directory")}[case]
    cli(capsys, "generate-data", target, fragments=(words,))
    assert sorted(os.listdir(tmp_path)) == ["file"]          # '' wrote 16 files into the working directory


def test_generate_data_library_refuses_an_empty_name():
    with pytest.raises(ParameterError):
        from tpf.experiments import generate_identification_data
        generate_identification_data("")


def test_atomic_directory_only_names_its_own_files(tmp_path):
    with pytest.raises(FileAccessError):
        AtomicDirectory("", ["a"])
    with AtomicDirectory(tmp_path / "d", ["a", "b"], last="b") as out:
        out.write("a", b"1")
        out.write("b", b"2")
    assert _files(tmp_path / "d") == {"a": b"1", "b": b"2"}
    with pytest.raises(OverwriteError):
        AtomicDirectory(tmp_path / "d", ["a"]).__enter__()
    with pytest.raises(ValueError):
        with AtomicDirectory(tmp_path / "d", ["a"], force=True) as out:
            out.write("c", b"x")
    assert _files(tmp_path / "d") == {"a": b"1", "b": b"2"} and _leftovers(tmp_path / "d") == []
    with pytest.raises(BusyError):
        with AtomicDirectory(tmp_path / "d", ["a"], force=True):
            AtomicDirectory(tmp_path / "d", ["a"], force=True).__enter__()


# =========================================================================== numbers: tracebacks before
def _set_rig(d: Path, text: str) -> Path:
    (d / "rig.json").write_text(text)
    return d


def _rig_text(d: Path) -> str:
    return (d / "rig.json").read_text()


RIG_JSON_CASES = {
    "integer_400_digits": (lambda t: t.replace('"R2_ohm": 6.2', '"R2_ohm": ' + "9" * 400), "400 digits"),
    "integer_5000_digits": (lambda t: t.replace('"R2_ohm": 6.2', '"R2_ohm": ' + "9" * 5000), "5,000 digits"),
    "integer_30_digits_huge": (lambda t: t.replace('"R2_ohm": 6.2', '"R2_ohm": ' + "9" * 30), "R2_ohm"),
    "nesting_100000": (lambda t: t.replace('"R2_ohm": 6.2', '"R2_ohm": ' + "[" * 100000 + "]" * 100000),
                       "nested"),
    "nesting_in_extra_key": (lambda t: t.replace("{", '{"deep": ' + "[" * 100000 + "]" * 100000 + ",", 1),
                             "nested"),
    "unbalanced_deep": (lambda t: "[" * 100000, "nested"),
    "r2_1e300": (lambda t: t.replace('"R2_ohm": 6.2', '"R2_ohm": 1e300'), "R2_ohm"),
    "r2_1e-300": (lambda t: t.replace('"R2_ohm": 6.2', '"R2_ohm": 1e-300'), "R2_ohm"),
    "r1_1e400": (lambda t: t.replace('"R1_ohm": 1000.0', '"R1_ohm": 1e400'), "finite"),
    "nan_literal": (lambda t: t.replace('"R3_ohm": 2000.0', '"R3_ohm": NaN'), "NaN"),
    "infinity_literal": (lambda t: t.replace('"R3_ohm": 2000.0', '"R3_ohm": -Infinity'), "Infinity"),
    "sample_period_1e300": (lambda t: t.replace('"sample_period_s": 0.01', '"sample_period_s": 1e300'),
                            "sample_period_s"),
    "ambient_1e9": (lambda t: t.replace('"ambient_C": 25.0', '"ambient_C": 1e9'), "ambient_C"),
    "v_min_1e9": (lambda t: t.replace('"v_min_V": 0.1', '"v_min_V": 1e9'), "v_min_V"),
    "huge_file": (lambda t: t.replace("{", '{"pad": "' + "x" * (1024 * 1024) + '",', 1), "limit"),
}


@pytest.mark.parametrize("name", list(RIG_JSON_CASES))
def test_hostile_rig_json(spoil, capsys, name):
    edit, words = RIG_JSON_CASES[name]
    original = _rig_text(spoil)
    _set_rig(spoil, edit(original))
    assert _rig_text(spoil) != original, "the case did not apply"
    with pytest.raises(SchemaError if name != "huge_file" else FileAccessError):
        read_directory(spoil)
    cli(capsys, "identify", spoil, fragments=("rig.json", words))
    cli(capsys, "reproduce", "--data", spoil, fragments=("rig.json", words))


TRACK_REQUESTS = {
    "frequency_1e-300": (["track", "--controller", "feedback", "--frequency", "1e-300"], "limit"),
    "frequency_1e-6": (["track", "--controller", "feedback", "--frequency", "1e-6"], "limit"),
    "frequency_subnormal": (["track", "--controller", "feedback", "--frequency", "5e-324"], "limit"),
    "frequency_inf": (["track", "--controller", "feedback", "--frequency", "inf"], "finite"),
    "frequency_minus_inf": (["track", "--controller", "feedback", "--frequency=-inf"], "> 0"),
    "frequency_1e9": (["track", "--controller", "feedback", "--frequency", "1e9"], "Nyquist"),
    "frequency_50": (["track", "--controller", "feedback", "--frequency", "50"], "Nyquist"),
    "frequency_7": (["track", "--controller", "feedback", "--frequency", "7"], "upper bound"),
    "periods_1e7": (["track", "--controller", "feedback", "--frequency", "0.06", "--periods", "10000000"],
                    "periods"),
    "periods_huge_text": (["track", "--controller", "feedback", "--frequency", "0.06", "--periods", "9" * 5000],
                          "periods"),
    "periods_float": (["track", "--controller", "feedback", "--frequency", "0.06", "--periods", "2.5"], "integer"),
    "antagonistic_1e-300": (["track", "--controller", "antagonistic", "--frequency", "1e-300"], "limit"),
    "kalman_1e-6": (["track", "--controller", "kalman", "--frequency", "1e-6"], "limit"),
    "sweep_1e-300": (["sweep", "--frequencies", "0.03", "1e-300"], "limit"),
    "sweep_inf": (["sweep", "--frequencies", "inf"], "finite"),
    "sweep_50": (["sweep", "--frequencies", "50"], "Nyquist"),
    "sweep_nan": (["sweep", "--frequencies", "nan"], "> 0"),
    "seed_huge": (["track", "--controller", "feedback", "--frequency", "0.06", "--seed", "9" * 30], "seed"),
}


@pytest.mark.parametrize("name", list(TRACK_REQUESTS))
def test_run_requests_refused_before_work(capsys, monkeypatch, name):
    import tpf.cli as tcli
    import tpfbook.sweep as tsweep

    def no_work(*a, **k):
        raise AssertionError("work started before the request was checked")

    monkeypatch.setattr(tcli, "_Runner", no_work)
    monkeypatch.setattr(tsweep, "sweep", no_work)
    monkeypatch.setattr(sys.modules["tpf.identify"], "identify", no_work)
    argv, words = TRACK_REQUESTS[name]
    t0 = time.monotonic()
    cli(capsys, *argv, fragments=(words,))
    assert time.monotonic() - t0 < 5.0


def test_trial_file_size_and_count_limits(spoil, capsys):
    big = spoil / "step_3.0V_trial1.csv"
    with open(big, "wb") as fh:                               # sparse: costs no disk
        fh.truncate(40 * 1024 * 1024)
    cli(capsys, "identify", spoil, fragments=("step_3.0V_trial1.csv", "limit"))
    big.unlink()
    for n in range(2, 203):
        os.link(spoil / TRIAL, spoil / f"step_4.0V_trial{n}.csv")
    cli(capsys, "identify", spoil, fragments=("more than the limit of 200",))


# =========================================================================== bad data accepted silently before
def _lines(path: Path) -> list[str]:
    return path.read_text().splitlines(keepends=True)


def _cut_at(offset_from_row_end: int):
    """Cut the trial inside the row of 34.85 s, ``offset_from_row_end`` characters before its end."""
    def apply(d: Path) -> None:
        p = d / TRIAL
        text = p.read_text()
        start = text.index("\n34.85,") + 1
        end = text.index("\n", start)
        p.write_text(text[: end - offset_from_row_end])
    return apply


def _rename(old: str, new: str):
    def apply(d: Path) -> None:
        os.rename(d / old, d / new)
    return apply


def _copy(old: str, new: str):
    def apply(d: Path) -> None:
        shutil.copyfile(d / old, d / new)
    return apply


def _edit_rows(fn):
    def apply(d: Path) -> None:
        p = d / TRIAL
        p.write_text("".join(fn(_lines(p))))
    return apply


def _column(name: str, value):
    def fn(lines):
        j = lines[0].strip().split(",").index(name)
        out = [lines[0]]
        for i, line in enumerate(lines[1:]):
            cells = line.rstrip("\n").split(",")
            cells[j] = value(i, cells[j])
            out.append(",".join(cells) + "\n")
        return out
    return fn


DATA_CASES = {
    "cut_mid_last_number": (_cut_at(2), DataError, "truncated"),
    "cut_mid_row": (_cut_at(30), DataError, "line 3487 has"),
    "two_rows": (_edit_rows(lambda ls: ls[:3]), DataError, TRIAL),
    "no_cooling": (_edit_rows(lambda ls: ls[:3900]), DataError, "cooling"),
    "no_rest": (_edit_rows(lambda ls: ls[:1] + ls[450:]), DataError, "rest"),
    "trial01_beside_trial1": (_copy(TRIAL, "step_4.0V_trial01.csv"), SchemaError, "same trial"),
    "04.0V_beside_4.0V": (_copy(TRIAL, "step_04.0V_trial1.csv"), SchemaError, "same trial"),
    "4.00V_beside_4.0V": (_copy(TRIAL, "step_4.00V_trial1.csv"), SchemaError, "same trial"),
    "trial01_alone": (_rename(TRIAL, "step_4.0V_trial01.csv"), SchemaError, "canonical"),
    "arabic_indic_digits": (_rename(TRIAL, "step_\u0664.\u0660V_trial1.csv"), SchemaError, "canonical"),
    "fullwidth_digit_trial": (_rename(TRIAL, "step_4.0V_trial\uff11.csv"), SchemaError, "canonical"),
    "underscore_digits": (_rename(TRIAL, "step_1_0.0V_trial1.csv"), SchemaError, "canonical"),
    "trial_zero": (_rename(TRIAL, "step_4.0V_trial0.csv"), SchemaError, "canonical"),
    "upper_case_name": (_rename(TRIAL, "STEP_4.0V_TRIAL1.CSV"), SchemaError, "canonical"),
    "voltage_name_mismatch": (_rename(TRIAL, "step_9.9V_trial1.csv"), DataError, "9.9 V"),
    "v_out_constant_zero": (_edit_rows(_column("v_out_V", lambda i, c: "0.000000")), DataError, "constant"),
    "v_out_constant_one": (_edit_rows(_column("v_out_V", lambda i, c: "1.000000")), DataError, "constant"),
    "underscore_in_number": (_edit_rows(_column("angle_deg", lambda i, c: "1_0" if i == 7 else c)), DataError,
                             "plain decimal number"),
    "non_ascii_digits_in_number": (_edit_rows(_column("v_in_V", lambda i, c: "\u0660.\u0661" if i == 9 else c)),
                                   DataError, "plain decimal number"),
    "r2_1e-300": (lambda d: _set_rig(d, _rig_text(d).replace('"R2_ohm": 6.2', '"R2_ohm": 1e-300')), SchemaError,
                  "R2_ohm"),
}


@pytest.mark.parametrize("name", list(DATA_CASES))
def test_bad_data_refused(spoil, capsys, name):
    apply, error, words = DATA_CASES[name]
    apply(spoil)
    with pytest.raises(error) as info:
        read_directory(spoil)
    assert "\n" not in str(info.value)
    cli(capsys, "identify", spoil, fragments=(words,))


# --------------------------------------------------------------------------- harmless variants
def _bom_crlf_reordered(d: Path, bom=True, crlf=True, reorder=True, extra=True) -> None:
    for p in sorted(d.glob("step_*.csv")):
        lines = p.read_text().splitlines()
        rows = [line.split(",") for line in lines]
        order = [4, 0, 3, 1, 2] if reorder else [0, 1, 2, 3, 4]
        out = [",".join([r[i] for i in order] + (["note" if k == 0 else "x"] if extra else []))
               for k, r in enumerate(rows)]
        end = "\r\n" if crlf else "\n"
        p.write_bytes((b"\xef\xbb\xbf" if bom else b"") + (end.join(out) + end).encode())


@pytest.mark.parametrize("variant", ["bom", "crlf", "reordered", "extra_column", "all", "rig_json_bom_crlf"])
def test_harmless_variants_are_accepted(spoil, valid_dir, capsys, variant):
    if variant == "rig_json_bom_crlf":
        text = _rig_text(spoil).replace("\n", "\r\n")
        (spoil / "rig.json").write_bytes(b"\xef\xbb\xbf" + text.encode())
    else:
        flags = {"bom": dict(bom=True, crlf=False, reorder=False, extra=False),
                 "crlf": dict(bom=False, crlf=True, reorder=False, extra=False),
                 "reordered": dict(bom=False, crlf=False, reorder=True, extra=False),
                 "extra_column": dict(bom=False, crlf=False, reorder=False, extra=True),
                 "all": {}}[variant]
        _bom_crlf_reordered(spoil, **flags)
    got, ref = read_directory(spoil), read_directory(valid_dir)
    for a, b in zip(got.trials, ref.trials):
        np.testing.assert_array_equal(a.v_out_V, b.v_out_V)
        np.testing.assert_array_equal(a.temperature_C, b.temperature_C)
    assert main(["identify", str(spoil), "--json"]) == 0
    capsys.readouterr()


# =========================================================================== messages
def test_fifo_or_directory_named_like_a_trial(spoil, capsys):
    fifo = spoil / "step_3.0V_trial1.csv"
    os.mkfifo(fifo)
    cli(capsys, "identify", spoil, fragments=("step_3.0V_trial1.csv", "FIFO"))   # was "file not found"
    fifo.unlink()
    (spoil / "step_3.0V_trial1.csv").mkdir()
    cli(capsys, "identify", spoil, fragments=("step_3.0V_trial1.csv", "directory"))


def test_fifo_or_directory_named_rig_json(spoil, capsys):
    (spoil / "rig.json").unlink()
    os.mkfifo(spoil / "rig.json")
    cli(capsys, "identify", spoil, fragments=("rig.json", "FIFO"))
    (spoil / "rig.json").unlink()
    (spoil / "rig.json").mkdir()
    cli(capsys, "identify", spoil, fragments=("rig.json", "directory"))


@pytest.mark.parametrize("name", ["with\nnewline", "with\rreturn", "tab\there", "esc\x1b[31mred"])
def test_control_characters_in_paths_stay_on_one_line(tmp_path, valid_dir, capsys, name):
    d = tmp_path / name
    shutil.copytree(valid_dir, d)
    (d / "rig.json").unlink()
    line = cli(capsys, "identify", d, fragments=("rig.json",))
    assert "\x1b" not in line and "\r" not in line
    cli(capsys, *_track(valid_dir), "--rrd", tmp_path / name / "no" / "x.rrd", fragments=("does not exist",))
    cli(capsys, "generate-data", tmp_path / name / "no" / "d", fragments=("does not exist",))
    with pytest.raises(TPFError) as info:
        read_directory(d)
    assert "\n" not in str(info.value) and "\r" not in str(info.value)


def test_os_errors_have_no_raw_errno_text(tmp_path, capsys):
    cli(capsys, "identify", tmp_path / "nothing")
    (tmp_path / "f").write_text("x")
    cli(capsys, "identify", tmp_path / "f")
    cli(capsys, "generate-data", tmp_path / "f" / "sub", fragments=("not",))


# =========================================================================== library API
@pytest.fixture(scope="module")
def models(identified):
    return identified.thermal, identified.angle


API_CASES = {
    "seed_negative": lambda th, an: tracking_run("feedback", 0.06, th, an, seed=-1),
    "seed_float": lambda th, an: tracking_run("feedback", 0.06, th, an, seed=1.5),
    "seed_text": lambda th, an: tracking_run("feedback", 0.06, th, an, seed="1"),
    "frequency_text": lambda th, an: tracking_run("feedback", "0.06", th, an),
    "frequency_none": lambda th, an: tracking_run("feedback", None, th, an),
    "frequency_inf": lambda th, an: tracking_run("feedback", math.inf, th, an),
    "frequency_1e-300": lambda th, an: tracking_run("feedback", 1e-300, th, an),
    "frequency_nyquist": lambda th, an: tracking_run("feedback", 50.0, th, an),
    "frequency_complex": lambda th, an: tracking_run("feedback", 0.06j, th, an),
    "kind_none": lambda th, an: tracking_run(None, 0.06, th, an),
    "kind_number": lambda th, an: tracking_run(3, 0.06, th, an),
    "kind_unknown": lambda th, an: tracking_run("bang-bang", 0.06, th, an),
    "periods_fraction": lambda th, an: tracking_run("feedback", 0.06, th, an, periods=2.5),
    "periods_true": lambda th, an: tracking_run("feedback", 0.06, th, an, periods=True, scored_periods=1),
    "periods_huge": lambda th, an: tracking_run("feedback", 0.06, th, an, periods=10**7),
    "scored_periods_fraction": lambda th, an: tracking_run("feedback", 0.06, th, an, scored_periods=1.5),
    "adc_bits_fraction": lambda th, an: Instruments(adc_bits=16.5),
    "adc_bits_huge": lambda th, an: Instruments(adc_bits=10**6),
    "dac_bits_zero": lambda th, an: Instruments(dac_bits=0),
    "b3_tiny": lambda th, an: ThermalModel(b1=0.99, b2=0.0, b3=1e-300, b4=0.0, b5=0.0),
    "b3_huge": lambda th, an: ThermalModel(b1=0.99, b2=0.0, b3=1e300, b4=0.0, b5=0.0),
    "b5_huge": lambda th, an: ThermalModel(b1=0.99, b2=0.0, b3=0.01, b4=0.0, b5=-1e300),
    "r2_huge": lambda th, an: Bridge(R2_ohm=1e300),
    "r2_tiny": lambda th, an: Bridge(R2_ohm=1e-300),
}


@pytest.mark.parametrize("name", list(API_CASES))
def test_library_api_raises_tpf_errors(models, name):
    with pytest.raises(TPFError) as info:
        API_CASES[name](*models)
    assert isinstance(info.value, ParameterError), type(info.value)
    assert "\n" not in str(info.value) and len(str(info.value)) > 10


def test_a_short_valid_run_still_works(models):
    res = tracking_run("proposed", 0.06, *models, seed=0, periods=1, scored_periods=1)
    assert math.isfinite(res.rms())


# =========================================================================== identification on noisy data
def test_identify_on_noisy_camera_data(tmp_path, identified):
    """Eq. (7) exactly plus 0.3 K of white noise: the start value is not a model; the result is, and is close."""
    src = read_directory(default_data_dir())
    true = identified.thermal
    rng = np.random.default_rng(7)
    write_rig_json(tmp_path / "rig.json", src.rig)
    clean = {}
    for tr in [t for t in src.trials if t.trial == 1]:     # one trial per voltage keeps the test fast
        p = prepare_trial(tr, src.rig.bridge, src.rig.v_min_V, src.rig.sample_period_s)
        clean[tr.name] = simulate_thermal(true, p.dR, p.dV2)
        camera = p.T_o + clean[tr.name] + rng.normal(0.0, 0.3, len(tr))
        write_trial(tmp_path / tr.name, tr.time_s, tr.v_in_V, tr.v_out_V, camera, tr.angle_deg)
    noisy = read_directory(tmp_path)
    prepared = [prepare_trial(t, noisy.rig.bridge, noisy.rig.v_min_V, noisy.rig.sample_period_s)
                for t in noisy.trials]
    result = identify(tmp_path)
    th = result.thermal
    assert th.b1 == pytest.approx(true.b1, abs=2e-4)
    assert th.b3 == pytest.approx(true.b3, rel=0.02)
    assert th.b5 == pytest.approx(true.b5, rel=0.05)
    assert result.fit.temperature_rmse_K == pytest.approx(0.3, abs=0.02)   # the noise, and no more
    err = np.concatenate([simulate_thermal(th, p.dR, p.dV2) - clean[p.name] for p in prepared])
    assert np.sqrt(np.mean(err**2)) < 0.1                     # the noiseless response is recovered


def test_an_invalid_start_value_does_not_stop_the_fit(identified, monkeypatch):
    """The equation-error start is biased by camera noise and can have b3 < 0 (the issue saw -0.0151): it is a
    start value, not a model, so it must not be validated; only the output-error result is."""
    tid = sys.modules["tpf.identify"]   # the module (tpf.identify is also the function)

    trials = [p for p in identified.trials if p.trial == 1]
    reference = tid.fit_thermal_output_error(trials)
    start = tid._equation_error_coefficients(trials)
    start[2] = -0.0151
    with pytest.raises(ParameterError, match="b3"):
        ThermalModel(*start)                                 # not a valid model ...
    monkeypatch.setattr(tid, "_equation_error_coefficients", lambda tr: start.copy())
    th = tid.fit_thermal_output_error(trials)               # ... yet the fit starts from it and succeeds
    assert th.b1 == pytest.approx(reference.b1, abs=1e-5)
    assert th.b3 == pytest.approx(reference.b3, rel=1e-3)

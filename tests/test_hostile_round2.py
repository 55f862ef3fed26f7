"""Hostile input, second round (issue 23): writes that cannot be redirected, an import that works for any
user, locks that follow no link, no silent corruption, workers that end with their parent, bounded requests,
short honest messages, failures found before the work, no leftovers, and three further classes (numbers at
the edges of a float, the process's environment, environment variables).

As in ``test_hostile.py``, a refusal is exit status 2 and one line naming the problem, and nothing outside
the test's temporary directory is read or written (device nodes and FIFOs are made inside it). Cases that
need another user's permissions run a child as root with the capabilities that override file permissions
dropped (``prctl(PR_CAPBSET_DROP)`` before ``exec``): it then meets permissions as any user does. They are
skipped where the test does not run as root.
"""

from __future__ import annotations

import ctypes
import json
import os
import resource
import shutil
import signal
import stat
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

import bad_input_catalogue as faults
from test_hostile import _one_line, cli, module_of   # exit 2 and one clean line on stderr: the first round's check
from tpf.cli import main
from tpf.data.schema import read_directory, read_trial
from tpf.errors import BusyError, DataError, FileAccessError, MissingFileError, ParameterError, TPFError
from tpf.safeio import AtomicDirectory, atomic_write_bytes, remove_stale_temporaries
from tpf.validate import MAX_REPEATS, MAX_SEED, cpu_count
from tpfbook.sweep import MAX_FREQUENCIES

REPO = Path(__file__).absolute().parent.parent
# no empty entry: an empty PYTHONPATH entry is the working directory, which one test removes
ENV = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (str(REPO), str(REPO / "book"),
                                                               os.environ.get("PYTHONPATH", "")) if p))
ENV.pop("TPF_DATA_DIR", None)
ROOT = os.geteuid() == 0
NOBODY = 65534


# --------------------------------------------------------------------------- helpers
def _sigint_default() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _unprivileged() -> None:
    """In the child: drop CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH and CAP_FOWNER from the bounding set, so that
    the program ``exec``-ed next meets file permissions and the sticky bit as an ordinary user does."""
    _sigint_default()
    libc = ctypes.CDLL(None, use_errno=True)
    for cap in (1, 2, 3):   # linux/capability.h
        if libc.prctl(24, cap, 0, 0, 0) != 0:   # PR_CAPBSET_DROP
            os._exit(99)


def _run(argv, env=None, unprivileged=False, timeout=180, **kw):  # noqa: D103 - cwd may be given in kw
    args = [sys.executable, "-m", module_of(argv), *[a if isinstance(a, bytes) else str(a) for a in argv]]
    return subprocess.run(args, capture_output=True, text=True, env=env or ENV, timeout=timeout,
                          preexec_fn=_unprivileged if unprivileged else _sigint_default, **kw)


def _python(code: str, *args, env=None, unprivileged=False, timeout=180, cwd=None):
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code), *map(str, args)], capture_output=True,
                          text=True, env=env or ENV, timeout=timeout, cwd=cwd,
                          preexec_fn=_unprivileged if unprivileged else _sigint_default)


def _proc_one_line(proc, *fragments) -> str:
    return _one_line(proc.returncode, proc.stdout, proc.stderr, *fragments)


def _track(data: Path) -> list:
    return ["track", "--controller", "proposed", "--frequency", "0.06", "--periods", "1", "--data", data]


def _hidden(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir() if p.name.startswith(".") or p.name.endswith(".tmp"))


needs_root = pytest.mark.skipif(not ROOT, reason="needs root: makes files of another user, drops capabilities")


@pytest.fixture(scope="module")
def valid_dir(tmp_path_factory) -> Path:
    return faults.make_valid_directory(tmp_path_factory.mktemp("valid"))


@pytest.fixture()
def spoil(valid_dir, tmp_path):
    d = tmp_path / "data"
    shutil.copytree(valid_dir, d)
    return d


def _dead_pid() -> int:
    child = subprocess.Popen(["true"])
    child.wait()
    return child.pid


def _fail_if_called(*args, **kwargs):
    raise AssertionError("the work started before the target was checked")


# =========================================================================== 1. the bounds writer, every writer
def test_bounds_output_ignores_a_planted_temporary_symlink(tmp_path):
    """Before: ``out.json.tmp -> victim`` made ``bounds --output out.json`` write into ``victim``."""
    victim = tmp_path / "victim"
    victim.write_text("precious\n")
    (tmp_path / "out.json.tmp").symlink_to(victim)
    proc = _run(["bounds", "--quiet", "--no-antagonistic", "--frequencies", "0.1", "--output",
                 tmp_path / "out.json"])
    assert proc.returncode == 0, proc.stderr
    assert victim.read_text() == "precious\n"
    assert json.loads((tmp_path / "out.json").read_text())["frequency_Hz"] == [0.1]
    assert os.readlink(tmp_path / "out.json.tmp") == str(victim)     # not ours: left as it was
    assert sorted(os.listdir(tmp_path)) == ["out.json", "out.json.tmp", "victim"]


def _mknod_char(path: Path, like: str = "/dev/null") -> None:
    try:
        os.mknod(path, stat.S_IFCHR | 0o666, os.stat(like).st_rdev)
    except PermissionError:
        pytest.skip("mknod is not permitted here (needs root)")


@pytest.mark.parametrize("kind", ["fifo", "device", "dangling_symlink", "directory"])
def test_bounds_output_target_checked_before_solving(tmp_path, capsys, monkeypatch, kind):
    """Before: --force replaced a FIFO or a device node by a regular file, a dangling symlink was replaced
    without --force, and a directory target failed after the solve, leaving ``out.json.tmp``."""
    import tpfbook.bounds as bound

    monkeypatch.setattr(bound, "compute_bounds", _fail_if_called)
    out = tmp_path / "out.json"
    force = ["--force"]
    if kind == "fifo":
        os.mkfifo(out)
        expect = "FIFO"
    elif kind == "device":
        _mknod_char(out)
        expect = "character device"
    elif kind == "dangling_symlink":
        out.symlink_to(tmp_path / "nowhere")
        force, expect = [], "symbolic link"
    else:
        out.mkdir()
        expect = "directory"
    cli(capsys, "bounds", "--quiet", "--frequencies", "0.1", "--output", out, *force, fragments=("out.json", expect))
    assert os.listdir(tmp_path) == ["out.json"]
    mode = os.lstat(out).st_mode
    assert {"fifo": stat.S_ISFIFO, "device": stat.S_ISCHR, "dangling_symlink": stat.S_ISLNK,
            "directory": stat.S_ISDIR}[kind](mode)


def test_bounds_output_over_the_file_size_limit_leaves_nothing(tmp_path):
    def limit():
        _sigint_default()
        resource.setrlimit(resource.RLIMIT_FSIZE, (200, 200))

    proc = subprocess.run([sys.executable, "-m", "tpfbook", "bounds", "--quiet", "--no-antagonistic", "--frequencies",
                           "0.1", "--output", str(tmp_path / "out.json")], capture_output=True, text=True, env=ENV,
                          timeout=180, preexec_fn=limit)
    _proc_one_line(proc, "out.json", "file too large")
    assert os.listdir(tmp_path) == []


def test_monte_carlo_output_checked_before_the_runs(tmp_path, capsys, monkeypatch):
    import tpfbook.cli as bookcli

    monkeypatch.setattr(bookcli, "identify_directory", _fail_if_called)
    out = tmp_path / "mc.json"
    out.write_text("{}\n")
    cli(capsys, "monte-carlo", "--output", out, fragments=("mc.json", "already exists"))
    os.unlink(out)
    os.mkfifo(out)
    cli(capsys, "monte-carlo", "--output", out, "--force", fragments=("mc.json", "FIFO"))
    cli(capsys, "monte-carlo", "--output", tmp_path / "no" / "such" / "dir" / "x.json", "--workers",
        cpu_count() + 1, fragments=("--workers",))


def test_an_output_name_ending_in_a_slash_is_refused(tmp_path, capsys, valid_dir, monkeypatch):
    """Before: ``--rrd newname/`` wrote a file named ``newname``."""
    import tpf.cli as tpfcli
    from tpf.record import save_rrd

    monkeypatch.setattr(tpfcli, "_Runner", _fail_if_called)
    for option in (["track", "--controller", "proposed", "--frequency", "0.06", "--rrd"], ["bounds", "--output"],
                   ["monte-carlo", "--output"]):
        cli(capsys, *option, f"{tmp_path}/newname/", fragments=("newname/", "names a directory"))
    with pytest.raises(FileAccessError, match="names a directory"):
        save_rrd(None, f"{tmp_path}/newname/")
    assert os.listdir(tmp_path) == []


# =========================================================================== 2. import for any user
def _read_only_tree(tmp_path: Path) -> Path:
    """A copy of the package that nobody may write (as a system-wide install is), without compiled caches."""
    tree = tmp_path / "install"
    shutil.copytree(REPO / "tpf", tree / "tpf", ignore=shutil.ignore_patterns("__pycache__"))
    for path in sorted(tree.rglob("*"), reverse=True) + [tree]:
        os.chmod(path, 0o555 if path.is_dir() else 0o444)
    return tree


def _restore_writable(tree: Path) -> None:
    for path in [tree, *tree.rglob("*")]:
        os.chmod(path, 0o755 if path.is_dir() else 0o644)


@needs_root
@pytest.mark.parametrize("where", ["no_home", "numba_cache_dir_read_only"])
def test_import_works_with_no_writable_cache_location(tmp_path, where):
    """Before: ``RuntimeError: cannot cache function 'node_rates': no locator available``, even for --help."""
    tree = _read_only_tree(tmp_path)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "PYTHON", "TPF_"))}
    home_parent = tmp_path / "locked"          # HOME does not exist and cannot be made
    home_parent.mkdir()
    os.chmod(home_parent, 0o555)
    env.update(HOME=str(home_parent / "nonexistent"), PYTHONPATH=str(tree), PYTHONDONTWRITEBYTECODE="1")
    if where == "numba_cache_dir_read_only":
        ro = tmp_path / "ro-cache"
        ro.mkdir(mode=0o555)
        os.chmod(ro, 0o555)
        env["NUMBA_CACHE_DIR"] = str(ro)
    try:
        for argv in (["--version"], ["--help"]):   # run from tmp_path: the working directory is on sys.path
            proc = _run(argv, env=env, unprivileged=True, cwd=tmp_path)
            assert proc.returncode == 0 and proc.stderr == "", proc.stderr
            assert "tpf" in proc.stdout
        code = """
            import tpf
            print(tpf.__file__)
            """
        if where == "no_home":
            code += "print(tpf.VirtualRig(seed=0).step(2.0).v_out > 0)   # the rig's kernels, compiled uncached\n"
        proc = _python(code, env=env, unprivileged=True, cwd=tmp_path)
        assert proc.returncode == 0 and proc.stderr == "", proc.stderr
        assert proc.stdout.split()[0] == str(tree / "tpf" / "__init__.py")
        assert proc.stdout.split()[1:] == (["True"] if where == "no_home" else [])
        assert not list(tree.rglob("*.nbi")) and os.listdir(home_parent) == []
    finally:
        _restore_writable(tree)


# =========================================================================== 3. lock files
def test_lock_file_symlink_is_refused_and_its_target_not_created(tmp_path, capsys):
    """Before: ``ln -s victim .newd.tpf-lock; generate-data newd`` created ``victim``."""
    (tmp_path / ".newd.tpf-lock").symlink_to(tmp_path / "victim")
    cli(capsys, "generate-data", tmp_path / "newd", fragments=(".newd.tpf-lock", "symbolic link", "not tpf's"))
    assert sorted(os.listdir(tmp_path)) == [".newd.tpf-lock"]


def test_lock_file_symlink_to_an_existing_file_is_not_opened(tmp_path):
    victim = tmp_path / "victim"
    victim.write_text("precious\n")
    os.utime(victim, (1_000_000, 1_000_000))
    (tmp_path / ".newd.tpf-lock").symlink_to(victim)
    with pytest.raises(FileAccessError, match="symbolic link"):
        AtomicDirectory(tmp_path / "newd", ["a"]).__enter__()
    assert victim.read_text() == "precious\n" and os.stat(victim).st_mtime == 1_000_000


@pytest.mark.parametrize("kind", ["fifo", "hard_link", "other_user"])
def test_lock_file_that_is_not_ours_is_refused(tmp_path, kind):
    lock = tmp_path / ".newd.tpf-lock"
    if kind == "fifo":
        os.mkfifo(lock)
        expect = "FIFO"
    elif kind == "hard_link":
        (tmp_path / "victim").write_text("x")
        os.link(tmp_path / "victim", lock)
        expect = "2 hard links"
    else:
        if not ROOT:
            pytest.skip("needs root to make a file of another user")
        lock.write_text("")
        os.chown(lock, NOBODY, NOBODY)
        expect = "belongs to another user"
    with pytest.raises(FileAccessError, match=expect):
        with AtomicDirectory(tmp_path / "newd", ["a"]) as out:
            out.write("a", b"1")
    assert not (tmp_path / "newd").exists() and os.path.lexists(lock)


def test_a_stale_lock_file_of_our_own_is_taken_and_removed(tmp_path):
    (tmp_path / ".newd.tpf-lock").write_text("")   # left by a run killed on the spot
    with AtomicDirectory(tmp_path / "newd", ["a"]) as out:
        out.write("a", b"1")
    assert sorted(os.listdir(tmp_path)) == ["newd"]


# =========================================================================== 4. rows with extra fields
def test_decimal_commas_are_refused_naming_file_and_line(spoil, capsys):
    """Before: ``12,345`` in angle_deg was read as 12 and ``identify`` exited 0 with other c, b."""
    path = spoil / "step_4.0V_trial1.csv"
    lines = path.read_text().splitlines()
    head, row = lines[0], lines[1].split(",")
    row[-1] = row[-1].replace(".", ",")
    lines[1] = ",".join(row)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=r"line 2 has 6 values, expected 5.*decimal comma"):
        read_trial(path)
    cli(capsys, "identify", spoil, fragments=("step_4.0V_trial1.csv", "line 2", "decimal comma"))
    assert head == "time_s,v_in_V,v_out_V,temperature_C,angle_deg"


# =========================================================================== 5. workers end with their parent
def _children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs /proc to see the workers")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
def test_a_signal_to_the_sweep_ends_its_workers(tmp_path, sig):
    """Before: SIGTERM left two ~170 MB workers owned by PID 1, blocked on a pipe, alive a minute later."""
    if cpu_count() < 2:
        pytest.skip("needs two CPUs for two workers")
    # the antagonistic drive runs one rig at a time, on the workers (the Kalman design would only delay them)
    proc = subprocess.Popen([sys.executable, "-m", "tpfbook", "sweep", "--workers", "2", "--json", "--controllers",
                             "feedback", "antagonistic", "--frequencies", "0.05", "0.06", "0.07", "0.08", "0.09",
                             "0.1"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=ENV, preexec_fn=_sigint_default)
    try:
        t0 = time.monotonic()
        while len(_children(proc.pid)) < 2:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() - t0 < 600, "no workers started"   # identification first: slow on a busy machine
            time.sleep(0.05)
        workers = _children(proc.pid)
        time.sleep(0.5)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    if sig == signal.SIGTERM:
        assert proc.returncode == 143 and err.strip() == "tpfbook: terminated; nothing half-written was left", err
    t0 = time.monotonic()
    while any(_alive(w) for w in workers) and time.monotonic() - t0 < 20:
        time.sleep(0.1)
    assert not any(_alive(w) for w in workers), workers


def test_process_pool_ends_its_workers_on_an_exception():
    from tpfbook.batchtools import process_pool

    with pytest.raises(KeyboardInterrupt):
        with process_pool(min(2, cpu_count())) as pool:
            futures = [pool.submit(time.sleep, 30) for _ in range(2)]
            time.sleep(0.5)
            procs = list(pool._processes.values())
            raise KeyboardInterrupt
    assert all(not p.is_alive() for p in procs) and all(f.cancelled() or f.done() for f in futures)


# =========================================================================== 6. limits on the total work
def test_total_size_of_the_trial_files_is_bounded_before_reading(spoil, capsys, monkeypatch):
    """Before: 200 files of 30 MB each (each within the per-file limit) took 17 minutes and 13 GB."""
    import tpf.data.schema as schema

    for n in (2, 3, 4):
        with open(spoil / f"step_4.0V_trial{n}.csv", "wb") as fh:   # sparse: no disk space used
            fh.truncate(30 * 1024 * 1024)
    monkeypatch.setattr(schema, "read_trial", _fail_if_called)
    with pytest.raises(DataError, match="bytes together, more than the limit"):
        read_directory(spoil)
    cli(capsys, "identify", spoil, fragments=("5 trial files hold", "more than the limit of 67,108,864"))


def test_sweep_frequency_count_is_bounded(tmp_path, capsys):
    """Before: 3,000 frequencies ended in a MemoryError traceback after 25 s."""
    many = [f"{0.01 + 1e-5 * i:.5f}" for i in range(3000)]
    t0 = time.monotonic()
    cli(capsys, "sweep", "--frequencies", *many, fragments=("3,000 values", f"1 to {MAX_FREQUENCIES}"))
    cli(capsys, "bounds", "--frequencies", *many, "--output", tmp_path / "b.json", fragments=("3,000 values",))
    assert time.monotonic() - t0 < 5


# =========================================================================== 7. bounded numbers
@pytest.mark.parametrize("argv, expect", [
    (["generate-data", "d", "--seed", str(10**30)], f"from 0 to {MAX_SEED:,}"),
    (["bench", "--repeats", str(10**9)], f"from 1 to {MAX_REPEATS}"),
    (["bench", "--batched-repeats", str(10**9)], f"from 1 to {MAX_REPEATS}"),
    (["sweep", "--workers", str(10**60)], f"from 1 to {cpu_count()}"),
    (["sweep", "--workers", str(cpu_count() + 1)], f"from 1 to {cpu_count()}"),
    (["monte-carlo", "--workers", "9" * 5000], "(5,002 characters)"),
], ids=["seed", "repeats", "batched_repeats", "huge_workers", "workers_over_cpus", "5000_digit_workers"])
def test_numbers_are_bounded(tmp_path, capsys, monkeypatch, argv, expect):
    monkeypatch.chdir(tmp_path)
    line = cli(capsys, *argv, fragments=(expect,))
    assert len(line) < 250 and os.listdir(tmp_path) == []


def test_library_bounds_the_same_numbers(tmp_path):
    from tpfbook.bench import bench
    from tpfbook.sweep import sweep_report
    from tpf.experiments import generate_identification_data

    with pytest.raises(ParameterError, match="seed must be from 0"):
        generate_identification_data(tmp_path / "d", seed=10**30)
    with pytest.raises(ParameterError, match="repeats must be from 1"):
        bench(repeats=10**9)
    with pytest.raises(ParameterError, match="workers must be from 1"):
        sweep_report(frequencies=[0.05], workers=10**100)
    with pytest.raises(ParameterError, match="seed must be from 0 to .* got an integer of over 4,000 digits"):
        generate_identification_data(tmp_path / "d", seed=10**5000)
    assert os.listdir(tmp_path) == []


# =========================================================================== 8. messages
def test_a_header_is_quoted_only_in_part(spoil, capsys):
    """Before: the first line of a symlinked /etc/passwd, or a 32 MB header, was echoed whole."""
    other = spoil.parent / "not-a-trial.txt"
    other.write_text("root:x:0:0:root:/root:/bin/bash," + "y" * 100_000 + "\nline two\n")
    trial = spoil / "step_4.0V_trial1.csv"
    trial.unlink()
    trial.symlink_to(other)
    line = cli(capsys, "identify", spoil, fragments=("missing column(s)", "characters)"))
    assert len(line) < 400 and "y" * 50 not in line


@needs_root
@pytest.mark.parametrize("mode", [0o000, 0o644])
def test_an_unreadable_directory_is_reported_as_such(spoil, mode):
    """Before: "rig.json is missing" for a directory of mode 000 or 644."""
    os.chmod(spoil, mode)
    try:
        proc = _run(["identify", spoil], unprivileged=True)
    finally:
        os.chmod(spoil, 0o755)
    line = _proc_one_line(proc, "permission denied")
    assert "missing" not in line


@pytest.mark.parametrize("error, cls, expect", [
    (FileNotFoundError(2, "No such file or directory", "gone.csv"), MissingFileError, "vanished while it was read"),
    (PermissionError(13, "Permission denied", "locked.csv"), FileAccessError, "permission denied"),
])
def test_read_directory_raises_tpf_errors_only(spoil, monkeypatch, error, cls, expect):
    """Before: a raw PermissionError or FileNotFoundError (the directory removed mid-read)."""
    import tpf.data.schema as schema

    def fail(*args, **kwargs):
        raise error

    monkeypatch.setattr(schema, "read_trial", fail)
    with pytest.raises(cls, match=expect) as info:
        read_directory(spoil)
    assert isinstance(info.value, TPFError) and error.filename in str(info.value)


def test_a_non_utf8_path_is_printed_escaped(tmp_path, valid_dir):
    """Before: with PYTHONIOENCODING=utf-8, a UnicodeEncodeError traceback after the file was written."""
    name = os.fsencode(tmp_path) + b"/caf\xe9.rrd"
    proc = _run([*map(str, _track(valid_dir)), "--rrd", name], env=dict(ENV, PYTHONIOENCODING="utf-8"))
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    assert "caf\\udce9.rrd" in proc.stdout
    assert os.listdir(os.fsencode(tmp_path)) == [b"caf\xe9.rrd"]


def _loading_numpy(pid: int) -> bool:
    try:
        return "_multiarray_umath" in Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs /proc to see the import start")
@pytest.mark.parametrize("delay", [0.0, 0.3])
def test_ctrl_c_while_loading_prints_one_line(tmp_path, valid_dir, delay):
    """Before: a KeyboardInterrupt traceback from deep inside NumPy's or SciPy's import."""
    proc = subprocess.Popen([sys.executable, "-m", "tpf", "identify", valid_dir], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=ENV, preexec_fn=_sigint_default)
    t0 = time.monotonic()
    while not _loading_numpy(proc.pid):   # tpf's own import has begun (NumPy is its first dependency)
        assert proc.poll() is None and time.monotonic() - t0 < 60, proc.communicate()
        time.sleep(0.002)
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and err == "tpf: interrupted\n" and out == "", err


def test_a_closed_pipe_ends_quietly(valid_dir):
    """Before: "system error EPIPE" and status 2 (``tpf ... | head`` expects silence)."""
    read, write = os.pipe()
    os.close(read)
    try:
        proc = subprocess.run([sys.executable, "-m", "tpf", *map(str, _track(valid_dir)), "--json"], stdout=write,
                              stderr=subprocess.PIPE, text=True, env=ENV, timeout=180)
    finally:
        os.close(write)
    assert proc.returncode == 141 and proc.stderr == "", proc.stderr


def test_a_closed_stdout_is_an_error_not_a_silent_loss(tmp_path, valid_dir):
    """Before: with ``>&-`` the command exited 0 and its output was lost."""
    proc = subprocess.run([sys.executable, "-m", "tpf", *map(str, _track(valid_dir)), "--rrd", tmp_path / "x.rrd"],
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=ENV, timeout=180,
                          preexec_fn=lambda: os.close(1))
    _one_line(proc.returncode, "", proc.stderr, "standard output is closed", "nothing was done")
    assert os.listdir(tmp_path) == []
    with open("/dev/full", "w") as full:
        proc = subprocess.run([sys.executable, "-m", "tpf", *map(str, _track(valid_dir))], stdout=full,
                              stderr=subprocess.PIPE, text=True, env=ENV, timeout=180)
    _one_line(proc.returncode, "", proc.stderr, "standard output", "disk is full")


def test_no_warning_before_the_one_line_error(spoil):
    """Before: a NumPy RuntimeWarning (a directory with a single voltage) came before the line."""
    (spoil / "step_1.8V_trial1.csv").unlink()
    proc = _run(["identify", spoil])
    _proc_one_line(proc, "two or more voltages")


# =========================================================================== 9. failures found before the work
def test_a_long_rrd_name_is_written(tmp_path, capsys, valid_dir):
    """Before: a 250-character name failed after the run, naming the internal ``.tmp`` file."""
    name = tmp_path / ("r" * 246 + ".rrd")
    assert main([str(a) for a in _track(valid_dir)] + ["--rrd", str(name)]) == 0
    capsys.readouterr()
    assert os.listdir(tmp_path) == [name.name]


def test_a_too_long_rrd_name_is_refused_before_the_run(tmp_path, capsys, valid_dir, monkeypatch):
    import tpf.cli as tpfcli

    monkeypatch.setattr(tpfcli, "_Runner", _fail_if_called)
    cli(capsys, *_track(valid_dir), "--rrd", tmp_path / ("r" * 252 + ".rrd"), fragments=("256 bytes long",))
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("length", [246, 250, 255])
def test_data_sets_with_long_names_are_written(tmp_path, length):
    """Before: ``generate-data`` could not create a directory of 246-255 characters (the lock name too long)."""
    d = tmp_path / ("d" * length)
    with AtomicDirectory(d, ["a", "b"]) as out:
        out.write("a", b"1")
        out.write("b", b"2")
    assert os.listdir(tmp_path) == [d.name] and sorted(os.listdir(d)) == ["a", "b"]
    with AtomicDirectory(d, ["a", "b"], force=True) as out:   # and replaced, with staging inside it
        out.write("a", b"3")
        out.write("b", b"4")
    assert (d / "a").read_bytes() == b"3" and sorted(os.listdir(d)) == ["a", "b"]
    with pytest.raises(FileAccessError, match="256 bytes long"):
        AtomicDirectory(tmp_path / ("d" * 256), ["a"]).__enter__()


def test_sibling_long_names_do_not_share_a_lock(tmp_path):
    a, b = tmp_path / ("x" * 240 + "a"), tmp_path / ("x" * 240 + "b")
    with AtomicDirectory(a, ["f"]) as out_a:
        with AtomicDirectory(b, ["f"]) as out_b:
            out_a.write("f", b"a")
            out_b.write("f", b"b")
            with pytest.raises(BusyError):
                AtomicDirectory(a, ["f"]).__enter__()
    assert sorted(os.listdir(tmp_path)) == sorted([a.name, b.name])


@needs_root
def test_force_in_a_sticky_directory_is_refused_before_the_run(tmp_path, valid_dir):
    """Before: ``--force`` on another user's file in a sticky directory failed with EPERM after the run."""
    sticky = tmp_path / "sticky"
    sticky.mkdir()
    os.chown(sticky, NOBODY, NOBODY)
    os.chmod(sticky, 0o1777)
    theirs = sticky / "x.rrd"
    theirs.write_text("theirs\n")
    os.chown(theirs, NOBODY, NOBODY)
    proc = _python("""
        import sys
        import tpf.cli as cli
        def boom(*a, **k):
            raise SystemExit("the run started before the target was checked")
        cli._Runner = boom
        sys.exit(cli.main(sys.argv[1:]))
        """, *_track(valid_dir), "--rrd", theirs, "--force", unprivileged=True)
    _proc_one_line(proc, "x.rrd", "belongs to another user", "sticky")
    assert theirs.read_text() == "theirs\n" and os.listdir(sticky) == ["x.rrd"]


# =========================================================================== 10. leftovers of a killed run
def test_stale_temporary_files_of_dead_writers_are_removed(tmp_path):
    """Before: SIGKILL left ``.NAME.rrd.*.tmp`` (64 MB) that nothing removed."""
    dead, alive = _dead_pid(), os.getpid()
    stale = tmp_path / f".x.rrd.{dead}.abcd1234.tmp"
    live = tmp_path / f".x.rrd.{alive}.abcd1234.tmp"
    other = tmp_path / f".y.rrd.{dead}.abcd1234.tmp"
    for p in (stale, live, other):
        p.write_bytes(b"half")
    atomic_write_bytes(tmp_path / "x.rrd", b"whole")
    assert sorted(os.listdir(tmp_path)) == sorted(["x.rrd", live.name, other.name])
    assert remove_stale_temporaries(tmp_path, "y.rrd") == [other.name]


def test_staging_of_a_killed_generate_data_is_removed_by_the_next_run(tmp_path):
    """Before: SIGKILL left ``.NAME.tpf-new-*`` staging directories that nothing removed."""
    target = tmp_path / "d"
    proc = subprocess.Popen([sys.executable, "-m", "tpf", "generate-data", target], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=ENV)
    t0 = time.monotonic()
    while not [p for p in tmp_path.glob(".d.tpf-new-*") if len(list(p.iterdir())) >= 2]:
        assert proc.poll() is None and time.monotonic() - t0 < 120, proc.communicate()
        time.sleep(0.01)
    proc.kill()
    proc.communicate(timeout=60)
    assert [p.name for p in tmp_path.iterdir() if "tpf-new" in p.name]     # what SIGKILL leaves
    with AtomicDirectory(target, ["a"]) as out:
        out.write("a", b"1")
    assert os.listdir(tmp_path) == ["d"]


# =========================================================================== 11. recordings, reproducibly
def _contents(path: Path) -> list:
    """Everything in a recording but what rerun stamps with the time (row and chunk ids, start and log time)."""
    from rerun.chunk import RrdReader

    stamped = {"rerun.controls.RowId", "RecordingInfo:start_time", "log_time"}
    reader = RrdReader(str(path))
    out = []
    for store in [None, *reader.blueprints()]:
        stream = reader.stream() if store is None else reader.stream(store=store)
        for chunk in stream.to_chunks():
            batch = chunk.to_record_batch()
            cols = {n: batch.column(n).to_pylist() if not n.startswith("time") else
                    batch.column(n).cast("int64").to_pylist() for n in batch.schema.names if n not in stamped}
            out.append((str(chunk.entity_path), chunk.is_static, sorted(cols.items())))
    return sorted(out, key=repr)


def test_two_recordings_of_one_run_hold_the_same_contents(tmp_path, identified):
    """The README's statement, measured: only the time-stamped ids and times differ between two files."""
    from tpf.loop import tracking_run
    from tpf.record import save_rrd

    res = tracking_run("proposed", 0.06, identified.thermal, identified.angle, seed=1, periods=1, scored_periods=1)
    a, b = save_rrd(res, tmp_path / "a.rrd"), save_rrd(res, tmp_path / "b.rrd")
    assert _contents(a) == _contents(b)
    assert [e for e, _, _ in _contents(a) if "view/" in e]        # the blueprint's views are compared too


# =========================================================================== 12. no fcntl (Windows)
def test_import_and_safe_writes_work_without_fcntl(tmp_path):
    """``import tpf`` and the safe writers work where ``fcntl`` does not exist (locks: exclusive files)."""
    proc = _python("""
        import importlib.abc, sys
        from pathlib import Path

        class NoFcntl(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path=None, target=None):
                if name == "fcntl":
                    raise ImportError("no fcntl on this platform")

        sys.modules.pop("fcntl", None)
        sys.meta_path.insert(0, NoFcntl())
        import tpf
        from tpf import safeio
        from tpf.errors import BusyError
        assert safeio.fcntl is None and "fcntl" not in sys.modules
        d = Path(sys.argv[1])
        safeio.atomic_write_bytes(d / "f.bin", b"data")
        for target in (d / "set", d / "set"):          # a new set, then replaced in place
            with safeio.AtomicDirectory(target, ["a"], force=True) as out:
                out.write("a", b"1")
                try:
                    safeio.AtomicDirectory(target, ["a"], force=True).__enter__()
                except BusyError as exc:
                    print("busy:", exc)
        print(sorted(p.name for p in d.iterdir()), sorted(p.name for p in (d / "set").iterdir()))
        """, tmp_path)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert len(lines) == 3 and all(line.startswith("busy:") for line in lines[:2]), proc.stdout
    assert lines[2] == "['f.bin', 'set'] ['a']"


# =========================================================================== 13. numbers at the edges of a float
@pytest.mark.parametrize("extra, expect", [
    (["--frequencies", "1e-300"], "input intervals"),
    (["--frequencies", "0.1", "--control-interval", "inf"], "must be finite"),
    (["--frequencies", "0.1", "--control-interval", "1e308"], "integration steps"),
    (["--frequencies", "0.1", "--control-interval", "1e-300"], "input intervals"),
    (["--frequencies", "5e-324"], "input intervals"),
], ids=["tiny_frequency", "inf_interval", "huge_interval", "tiny_interval", "denormal_frequency"])
def test_bounds_refuses_problems_too_large_to_build(tmp_path, capsys, monkeypatch, extra, expect):
    """Before: OverflowError or "ValueError: Maximum allowed size exceeded" tracebacks from the solver setup."""
    import tpfbook.bounds as bound

    monkeypatch.setattr(bound, "compute_bounds", _fail_if_called)
    cli(capsys, "bounds", "--quiet", "--output", tmp_path / "o.json", *extra, fragments=(expect,))
    assert os.listdir(tmp_path) == []


# =========================================================================== 14. the process's environment
def test_a_removed_working_directory_is_one_line(tmp_path):
    """Before: a FileNotFoundError traceback while importing (a dependency resolves the working directory)."""
    gone = tmp_path / "gone"
    gone.mkdir()
    def remove_cwd():   # in the child, after it changed into ``gone``
        os.rmdir(os.getcwd())

    proc = subprocess.run([sys.executable, "-m", "tpf", "--version"], cwd=gone, capture_output=True, text=True,
                          env=ENV, timeout=120, preexec_fn=remove_cwd)
    _proc_one_line(proc, "working directory no longer exists")
    assert not gone.exists()


def test_a_dependency_refusing_its_environment_is_one_line():
    """Before: ``NUMBA_NUM_THREADS=0`` ended ``python -m tpf --version`` in a ValueError traceback."""
    proc = _run(["--version"], env=dict(ENV, NUMBA_NUM_THREADS="0"))
    _proc_one_line(proc, "cannot start", "NUMBA_NUM_THREADS" if "NUMBA_NUM_THREADS" in proc.stderr else "threads")


# =========================================================================== 15. environment variables
def test_an_empty_tpf_data_dir_is_refused(capsys, monkeypatch):
    """Before: ``TPF_DATA_DIR=`` (``TPF_DATA_DIR=$DIR`` with DIR unset) silently used the shipped data."""
    import tpf.cli as tpfcli

    monkeypatch.setattr(tpfcli, "_Runner", _fail_if_called)
    for value in ("", "  "):
        monkeypatch.setenv("TPF_DATA_DIR", value)
        cli(capsys, "track", "--controller", "proposed", "--frequency", "0.06", fragments=("TPF_DATA_DIR", "empty"))


def test_an_ascii_only_stdout_gets_escapes(tmp_path, valid_dir):
    proc = _run([*map(str, _track(valid_dir)), "--rrd", tmp_path / "d\u00e9.rrd"],
                env=dict(ENV, PYTHONIOENCODING="ascii"))
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    assert "d\\xe9.rrd" in proc.stdout and os.listdir(tmp_path) == ["d\u00e9.rrd"]

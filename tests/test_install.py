"""The coursework example of the README runs verbatim after a non-editable install, outside the source tree.

The test builds tpf's wheel, installs it (without dependencies) into a fresh
virtual environment whose only other packages are those of the environment
running the tests, and runs the example from a temporary directory. So it
checks what a student gets from ``pip install .``: the public API, and the
shipped data found as package data, not through the source tree.
"""

from __future__ import annotations

import os
import re
import shutil
import site
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent


def readme_example() -> str:
    """The README's coursework example (the python block after its 'Coursework example' heading)."""
    text = (REPO / "README.md").read_text()
    m = re.search(r"## Coursework example.*?```python\n(.*?)```", text, flags=re.S)
    assert m, "README.md has no '## Coursework example' section with a python block"
    return m.group(1)


def _run(args, **kw):
    return subprocess.run(args, capture_output=True, text=True, timeout=600, **kw)


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """A virtual environment with tpf installed from its wheel; returns its python."""
    tmp = tmp_path_factory.mktemp("install")
    # build from a clean copy (the package and the top-level files), so that no stale build/ of the
    # working tree can slip into the wheel and nothing is written into the repository
    src = tmp / "src"
    shutil.copytree(REPO / "tpf", src / "tpf", ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.nbi", "*.nbc"))
    for f in REPO.iterdir():
        if f.is_file():
            shutil.copy2(f, src / f.name)
    build = _run([sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "--no-build-isolation",
                  "-q", "-w", str(tmp / "wheel")])
    if build.returncode != 0 and "No module named pip" in build.stderr:
        pytest.skip("pip is not available in the test environment, so no wheel can be built")
    assert build.returncode == 0, build.stderr
    wheel = next((tmp / "wheel").glob("tpf_actuator-*.whl"))
    env_dir = tmp / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    py = env_dir / ("Scripts/python.exe" if os.name == "nt" else "bin/python")
    inst = _run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "--no-index", "-q",
                 str(wheel)])
    assert inst.returncode == 0, inst.stderr
    # the dependencies: those of the running environment, by path (its .pth files, the editable
    # install of the source tree among them, are not processed from there)
    target_site = Path(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"])
                       .stdout.strip())
    deps = [p for p in site.getsitepackages() + [sysconfig.get_paths()["purelib"]] if Path(p).is_dir()]
    (target_site / "_tpf_test_deps.pth").write_text("\n".join(dict.fromkeys(deps)) + "\n")
    return py


def test_the_coursework_example_runs_from_outside_the_repository(installed, tmp_path):
    work = tmp_path / "student"
    work.mkdir()
    (work / "example.py").write_text(readme_example())
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "TPF_DATA_DIR")}
    env["MPLBACKEND"] = "Agg"
    where = _run([str(installed), "-c", "import tpf; print(tpf.__file__); print(tpf.data_dir())"], cwd=work, env=env)
    assert where.returncode == 0, where.stderr
    tpf_file, data = where.stdout.split()
    assert not Path(tpf_file).is_relative_to(REPO), f"imported the source tree ({tpf_file}), not the installed wheel"
    assert not Path(data).is_relative_to(REPO) and (Path(data) / "rig.json").is_file(), data
    res = _run([str(installed), "example.py"], cwd=work, env=env)
    assert res.returncode == 0, res.stderr
    # "my PI, 0.06 Hz: RMS 2.07 deg, hottest fibre 63 degC", then the same for "proposed"
    rows = re.findall(r"^(.+?), 0\.06 Hz: RMS ([0-9.]+) deg, hottest fibre ([0-9]+) degC$", res.stdout, flags=re.M)
    assert [r[0] for r in rows] == ["my PI", "proposed"], res.stdout
    for _, rms, t_max in rows:
        assert 0.5 < float(rms) < 3.0 and 30.0 < float(t_max) < 150.0, res.stdout
    assert "Warning" not in res.stderr, res.stderr   # the paper's limits: no clipping, no overheating
    assert (work / "mine.rrd").stat().st_size > 0 and (work / "compare.png").stat().st_size > 0


def test_the_coursework_example_is_a_pi_on_the_estimate_in_at_most_30_lines():
    code = readme_example()
    assert len(code.splitlines()) <= 30
    for block in ("tpf.ModelEstimator(", "tpf.AngleInverse(", "tpf.saturate(", "tpf.interlock_fault(",
                  "tpf.plot_runs(", "to_rerun("):
        assert block in code
    assert "angle_deg" not in code    # the paper's kind of controller: the bridge only, never the encoder


def test_data_dir_follows_the_environment_variable(installed, tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["TPF_DATA_DIR"] = str(tmp_path)
    res = _run([str(installed), "-c", "import tpf; print(tpf.data_dir())"], cwd=tmp_path, env=env)
    assert res.returncode == 0, res.stderr
    assert Path(res.stdout.strip()) == tmp_path


# --------------------------------------------------------------------------- a chapter outside the checkout
#: A small chapter (about 30 s): it needs tpf, numpy, scipy and matplotlib, and a kernel.
SMALL_CHAPTER = "03_discretisation.ipynb"

_EXECUTE = """
import sys, nbformat
from nbclient import NotebookClient
nb = nbformat.read(sys.argv[1], as_version=4)
nb.cells.append(nbformat.v4.new_code_cell(
    "import tpf, tpfbook, calibration_surface, sys; print(sys.executable); print(tpf.__file__); "
    "print(tpfbook.__file__); print(calibration_surface.DEFAULT_PATH.is_file())"))
NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": "."}}).execute()
nbformat.write(nb, "executed.ipynb")
print(nb.cells[-1].outputs[0]["text"])
"""


@pytest.fixture(scope="module")
def with_book(installed, tmp_path_factory):
    """``installed`` plus the book's helper package (``book/pyproject.toml``), built and installed as a wheel."""
    tmp = tmp_path_factory.mktemp("book")
    src = tmp / "src"
    shutil.copytree(REPO / "book" / "tpfbook", src / "tpfbook", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(REPO / "book" / "data", src / "data")   # the stored results, shipped inside tpfbook
    for name in ("pyproject.toml", "calibration_surface.py"):
        shutil.copy2(REPO / "book" / name, src / name)
    build = _run([sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "--no-build-isolation",
                  "-q", "-w", str(tmp / "wheel")])
    assert build.returncode == 0, build.stderr
    wheel = next((tmp / "wheel").glob("tpfbook-*.whl"))
    inst = _run([sys.executable, "-m", "pip", "--python", str(installed), "install", "--no-deps", "--no-index", "-q",
                 str(wheel)])
    assert inst.returncode == 0, inst.stderr
    return installed


def test_the_book_extra_lists_what_the_chapters_import():
    import tomllib

    extras = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    names = {re.split(r"[\[<>=]", req)[0] for req in extras["book"]}
    assert {"ipykernel", "myst-nb", "nbclient", "sympy", "rerun-sdk"} <= names
    locked = dict(line.split("==") for line in (REPO / "requirements.lock").read_text().splitlines()
                  if "==" in line and not line.startswith("#"))
    for req in extras["book"]:   # each lower bound is at or below the locked version
        name, low = re.match(r"([\w.-]+)(?:\[.*\])?>=([\d.]+)", req).groups()
        version = tuple(int(x) for x in re.findall(r"\d+", locked[name])[:len(low.split("."))])
        assert version >= tuple(int(x) for x in low.split(".")), (req, locked[name])


def test_a_chapter_runs_from_a_temporary_directory_after_a_non_editable_install(with_book, tmp_path):
    work = tmp_path / "reader"
    work.mkdir()
    shutil.copy2(REPO / "book" / SMALL_CHAPTER, work / SMALL_CHAPTER)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "TPF_DATA_DIR")}
    env["MPLBACKEND"] = "module://matplotlib_inline.backend_inline"
    res = _run([str(with_book), "-c", _EXECUTE, SMALL_CHAPTER], cwd=work, env=env)
    assert res.returncode == 0, res.stderr[-3000:]
    executable, tpf_file, tpfbook_file, surface = res.stdout.split()[-4:]
    assert Path(executable).parent == with_book.parent, "the kernel is not the fresh environment's python"
    for f in (tpf_file, tpfbook_file):
        assert not Path(f).is_relative_to(REPO), f"the chapter imported the source tree ({f})"
    assert surface == "True"   # the calibration surface chapter 4 reads is shipped with tpfbook
    assert (work / "executed.ipynb").stat().st_size > 0

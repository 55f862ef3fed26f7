"""Packaging and feedback: a light ``import tpf`` whose public names load on first use, the version, help for
every option, and progress bars (silent unless asked; the command line shows them on a terminal only)."""

from __future__ import annotations

import io
import os
import subprocess
import sys
from pathlib import Path

import pytest

import tpf
from tpf import cli
from tpf.batch import RunSpec, tracking_batch
from tpf.control.factory import ControllerSpec
from tpf.progress import open_bar, terminal_bar

REPO = Path(__file__).resolve().parent.parent
#: what ``import tpf`` must not load (each is loaded by the function that needs it)
HEAVY = ("casadi", "rerun", "tqdm", "scipy.signal", "filterpy", "matplotlib", "sympy")


def _fresh_python(code: str) -> subprocess.CompletedProcess:
    path = os.pathsep.join([str(REPO)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO,
                          env=dict(os.environ, PYTHONPATH=path))


def test_import_tpf_loads_no_heavy_library():
    proc = _fresh_python("import sys, tpf; print(' '.join(sorted(sys.modules)))")
    assert proc.returncode == 0, proc.stderr
    loaded = set(proc.stdout.split())
    found = [m for m in HEAVY if m in loaded]
    assert not found, f"import tpf loads {found}"


def test_public_names_load_on_first_use():
    proc = _fresh_python("import tpf, tpf.identify\n"
                         "from tpf import tracking_run, VirtualRig\n"
                         "assert callable(tpf.identify) and tpf.identify.__module__ == 'tpf.identify'\n"
                         "assert set(tpf.__all__) <= set(dir(tpf)) and {'rig', 'control', 'models'} <= set(dir(tpf))\n"
                         "assert all(getattr(tpf, n) is not None for n in tpf.__all__)\n"
                         "assert tpf.rig.VirtualRig is VirtualRig and tpf.paper.KP == 1.4\n"
                         "ns = {}; exec('from tpf import *', ns); assert set(tpf.__all__) <= set(ns)\n"
                         "try:\n    tpf.no_such_name\nexcept AttributeError as exc:\n    print(exc)\n")
    assert proc.returncode == 0, proc.stderr
    assert "no attribute 'no_such_name'" in proc.stdout


class Counter:
    """A bar factory that records what it is told."""

    def __init__(self):
        self.bars = []

    def __call__(self, total, desc, **options):
        self.bars.append(self)
        self.total, self.desc, self.done, self.closed, self.postfix = total, desc, 0, False, []
        return self

    def update(self, n=1):
        self.done += n

    def set_postfix_str(self, s="", refresh=True):
        self.postfix.append(s)

    def close(self):
        self.closed = True


class FakeTerminal(io.StringIO):
    def isatty(self):
        return True


def test_silent_bar_does_nothing():
    for progress in (None, False):
        bar = open_bar(progress, 10, "x")
        bar.update(3)
        bar.set_postfix_str("y")
        bar.close()


def test_a_batch_reports_its_progress(identified):
    counter = Counter()
    spec = ControllerSpec.of("proposed", identified.thermal, identified.angle)
    tracking_batch([RunSpec(spec, 0.5, seed=1, periods=1, scored_periods=1)], progress=counter)
    assert counter.bars and counter.total > 0 and counter.done == counter.total and counter.closed


def test_terminal_bar_only_on_a_terminal():
    assert terminal_bar(stream=io.StringIO()) is None
    assert terminal_bar(enabled=False, stream=FakeTerminal()) is None
    term = FakeTerminal()
    bar = open_bar(terminal_bar(stream=term), 4, "work")
    bar.update(4)
    bar.close()
    assert "work" in term.getvalue() and "4/4" in term.getvalue()


@pytest.mark.parametrize("json_flag, shown", [([], True), (["--json"], False)])
def test_cli_decides(monkeypatch, json_flag, shown):
    term = FakeTerminal()
    monkeypatch.setattr(sys, "stderr", term)
    args = cli.build_parser().parse_args(["reproduce", *json_flag])
    assert (cli.progress_bar(args) is not None) is shown
    monkeypatch.setattr(sys, "stderr", io.StringIO())   # not a terminal: never
    assert cli.progress_bar(args) is None


def test_version_is_one_string():
    from importlib.metadata import PackageNotFoundError, version

    assert tpf.__version__.count(".") >= 2
    try:
        assert version("tpf-actuator") == tpf.__version__
    except PackageNotFoundError:  # pragma: no cover - running from a source tree without installing
        pass
    out = subprocess.run([sys.executable, "-m", "tpf", "--version"], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == f"tpf {tpf.__version__}"


def test_every_cli_option_has_help():
    import argparse

    missing = []

    def walk(parser, name):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sub, p in action.choices.items():
                    walk(p, sub)
            elif not action.help:
                missing.append(f"{name} {'/'.join(action.option_strings) or action.dest}")

    walk(cli.build_parser(), "tpf")
    assert not missing, f"options without help: {missing}"

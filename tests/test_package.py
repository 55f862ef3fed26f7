"""Packaging and feedback: the version, help for every option, and progress bars (silent unless asked; the
command line shows them on a terminal only)."""

from __future__ import annotations

import io
import subprocess
import sys

import pytest

import tpf
from tpf import cli
from tpf.progress import open_bar, terminal_bar
from tpfbook.sweep import sweep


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


def test_sweep_counts_every_job(identified):
    counter = Counter()
    sweep(identified, frequencies=[0.05], controllers=("feedback", "kalman"),
          progress=counter, bounds=False)
    assert counter.bars and counter.desc == "sweep"
    assert counter.total == 2 and counter.done == 2 and counter.closed   # one batch + one Kalman run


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

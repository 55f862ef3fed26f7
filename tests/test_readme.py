"""What the README prints is what the code prints: its `reproduce` block against the command's output."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

README = Path(__file__).resolve().parent.parent / "README.md"


def readme_reproduce_block() -> list[str]:
    """The lines of the first code block after the README's ``python -m tpf reproduce`` paragraph."""
    text = README.read_text(encoding="utf-8")
    start = text.index("`python -m tpf reproduce`")
    block = re.search(r"```\n(.*?)```", text[start:], flags=re.S)
    assert block is not None, "no code block after the reproduce paragraph"
    return block.group(1).rstrip("\n").split("\n")


def test_readme_shows_what_reproduce_prints():
    """``python -m tpf reproduce`` exits 0 and prints the README's block, every digit.

    This is also the command line's test of the printed table (Table III beside the paper's
    numbers, "simulated"): the command is run once for both.
    """
    proc = subprocess.run([sys.executable, "-m", "tpf", "reproduce"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    printed = proc.stdout.rstrip("\n").split("\n")
    assert "Table III" in proc.stdout and "(1.955)" in proc.stdout and "simulated" in proc.stdout
    assert readme_reproduce_block() == printed  # every printed digit

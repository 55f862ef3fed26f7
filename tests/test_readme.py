"""What the README prints is what the code prints: its `reproduce` block against the command's output."""

from __future__ import annotations

import re
from pathlib import Path

from tpf.cli import main

README = Path(__file__).resolve().parent.parent / "README.md"


def readme_reproduce_block() -> list[str]:
    """The lines of the first code block after the README's ``python -m tpf reproduce`` paragraph."""
    text = README.read_text(encoding="utf-8")
    start = text.index("`python -m tpf reproduce`")
    block = re.search(r"```\n(.*?)```", text[start:], flags=re.S)
    assert block is not None, "no code block after the reproduce paragraph"
    return block.group(1).rstrip("\n").split("\n")


def test_readme_shows_what_reproduce_prints(capsys):
    assert main(["reproduce"]) == 0
    printed = capsys.readouterr().out.rstrip("\n").split("\n")
    assert readme_reproduce_block() == printed  # every printed digit

"""The book's table helper (book/tpfbook/show.py): what nbval compares is what the HTML shows."""

from __future__ import annotations

import pytest

from tpfbook.show import Table, cell, sig


def test_significant_figures():
    assert sig(0.000204882) == "0.000205"
    assert sig(91.1371) == "91.1"
    assert sig(0.9955, 4) == "0.9955"
    assert sig(1.2e-7) == "1.20e-07"
    assert sig(0.0) == "0"


def test_cells_round_without_a_negative_zero():
    assert cell(-0.00004, ".4f") == "0.0000"
    assert cell(-0.00004, "+.4f") == "+0.0000"
    assert cell(float("nan"), ".2f") == "-"
    assert cell(None) == "-"
    assert cell(True) == "yes"
    assert cell(3, "d") == "3"


def test_text_and_html_hold_the_same_numbers():
    t = Table(["controller", "RMS [deg]"], [("feedback", 2.8012), ("proposed <x>", 1.7049)],
              formats=["", ".2f"])
    text, page = repr(t), t._repr_html_()
    for value in ("2.80", "1.70"):
        assert value in text and f">{value}</td>" in page
    assert "2.801" not in text and "2.801" not in page
    assert "&lt;x&gt;" in page and "<x>" in text          # escaped in HTML only
    assert text.splitlines()[0].startswith("controller")


def test_a_format_per_column():
    with pytest.raises(ValueError, match="2 formats for 3 columns"):
        Table(["a", "b", "c"], [(1, 2, 3)], formats=["", ""])

"""Tables and figure styling for the book's chapters.

A chapter builds a :class:`Table` from rows of numbers and a format per column;
Jupyter Book renders it as an HTML table, and its plain-text form (the same
numbers, aligned in columns) is what ``nbval`` compares, so that a table checks
no less than the ``print`` it replaces::

    from tpfbook.show import Table
    Table(["controller", "RMS [deg]"], [("feedback", 2.801), ("proposed", 1.712)],
          formats=["", ".2f"])
"""

from __future__ import annotations

import html
import math
from collections.abc import Iterable, Sequence
from typing import Any

__all__ = ["Table", "cell", "sig"]


def sig(x: float, digits: int = 3) -> str:
    """``x`` with ``digits`` significant figures, in fixed notation where it is readable.

    >>> sig(0.000204882), sig(91.1371), sig(0.9955, 4)
    ('0.000205', '91.1', '0.9955')
    """
    if x == 0 or not math.isfinite(x):
        return "0" if x == 0 else str(x)
    exponent = math.floor(math.log10(abs(x)))
    if exponent < -4 or exponent >= digits + 2:
        return f"{x:.{digits - 1}e}"
    decimals = max(digits - 1 - exponent, 0)
    return f"{x:.{decimals}f}"


def cell(x: Any, fmt: str = "") -> str:
    """One table entry: ``x`` formatted with ``fmt``; ``-`` for a missing or non-finite number.

    ``fmt`` is a format specification (``".2f"``), ``"sig3"`` for three
    significant figures (:func:`sig`), or ``""`` for ``str(x)``. A
    ``round(x, d) + 0.0`` first removes a machine-dependent ``-0.00``.
    """
    if x is None:
        return "-"
    if isinstance(x, str):
        return x
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float) and not math.isfinite(x):
        return "-"
    if fmt.startswith("sig"):
        return sig(float(x), int(fmt[3:] or 3))
    if fmt.endswith("f") and fmt[-2:-1].isdigit():
        digits = int(fmt.rstrip("f").split(".")[-1])
        x = round(float(x), digits) + 0.0
    return format(x, fmt)


class Table:
    """A table that renders as HTML in the book and as aligned text in a test.

    Parameters
    ----------
    header
        Column titles.
    rows
        One sequence of entries per row (numbers or strings).
    formats
        One format per column (see :func:`cell`); strings are printed as they are.
    caption
        Optional caption, shown above the table.
    """

    def __init__(self, header: Sequence[str], rows: Iterable[Sequence[Any]],
                 formats: Sequence[str] | None = None, caption: str | None = None) -> None:
        self.header = [str(h) for h in header]
        formats = list(formats) if formats is not None else [""] * len(self.header)
        if len(formats) != len(self.header):
            raise ValueError(f"{len(formats)} formats for {len(self.header)} columns")
        self.rows = [[cell(x, f) for x, f in zip(row, formats, strict=True)] for row in rows]
        self.caption = caption

    def __repr__(self) -> str:
        widths = [max(len(r[j]) for r in [self.header, *self.rows]) for j in range(len(self.header))]

        def line(r: Sequence[str]) -> str:
            first = r[0].ljust(widths[0])
            return "  ".join([first, *(x.rjust(w) for x, w in zip(r[1:], widths[1:]))]).rstrip()

        text = [line(self.header), *(line(r) for r in self.rows)]
        return "\n".join(([self.caption] if self.caption else []) + text)

    def _repr_html_(self) -> str:
        esc = html.escape
        head = "".join(f"<th>{esc(h)}</th>" for h in self.header)
        body = "".join("<tr>" + "".join(
            f'<td style="text-align:{"left" if j == 0 else "right"}">{esc(x)}</td>'
            for j, x in enumerate(r)) + "</tr>" for r in self.rows)
        cap = f"<caption>{esc(self.caption)}</caption>" if self.caption else ""
        return (f'<table class="table tpf-table">{cap}<thead><tr>{head}</tr></thead>'
                f"<tbody>{body}</tbody></table>")

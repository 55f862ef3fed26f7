"""The reproducibility measurement of the book's appendix, stored with the command that makes it.

The measurement (:func:`tpf.analysis.reproducibility.measure_reproducibility`:
one-ulp nudges of the rig, the models and the data, other noise seeds, and the
stored bounds and Monte Carlo recomputed) takes a few minutes, longer than a
chapter may spend, so the appendix shows the stored result. Recompute it with::

    cd book && python -m tpfbook.reproducibility --force

``tests/test_book_reproducibility.py`` recomputes a cheap part (one controller,
one frequency) and compares it with the stored file to the measured tolerances.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import tpf
from tpf.analysis.reproducibility import measure_reproducibility
from tpf.safeio import atomic_write_bytes, check_writable_target

from .show import Table

__all__ = ["DEFAULT_PATH", "COMMAND", "StoredReproducibility", "measure", "load", "main"]

#: Where the measurement is stored (under book/, beside the chapters).
DEFAULT_PATH = Path(__file__).resolve().parent.parent / "data" / "reproducibility.json"
#: The command that makes :data:`DEFAULT_PATH`, run from book/.
COMMAND = "python -m tpfbook.reproducibility --force"


def measure(progress=None, **kwargs: Any) -> dict[str, Any]:
    """Run the measurement on the shipped data; returns the JSON-ready result.

    ``kwargs`` go to :func:`~tpf.analysis.reproducibility.measure_reproducibility`
    (the stored file holds its defaults: three controllers, two frequencies).
    """
    data = tpf.data_dir()
    ident = tpf.identify(data)
    report = measure_reproducibility(tpf.read_directory(data), ident, progress=progress, **kwargs)
    out = report.to_json()
    for row in out["rows"]:          # strict JSON: no NaN (the stored rows have no seed spread)
        row["seed_spread"] = row["seed_spread"] if np.isfinite(row["seed_spread"]) else None
    out["within_tolerance"] = report.within_tolerance()
    out["meta"] = {"command": COMMAND, "tpf": tpf.__version__, "numpy": np.__version__,
                   "python": platform.python_version(), "machine": platform.machine()}
    return out


@dataclass(frozen=True)
class StoredReproducibility:
    """The stored measurement (:func:`load`)."""

    data: dict[str, Any]

    @property
    def rows(self) -> list[dict[str, Any]]:
        return self.data["rows"]

    def table(self) -> Table:
        """Quantity, nominal value (at its printed decimals), spread under a nudge and across seeds."""
        rows = []
        for r in self.rows:
            d = r["digits"]
            nominal = f"{r['nominal']:.{4 if d is None else d}f}"
            rows.append((f"{r['quantity']} [{r['unit']}]", nominal, f"{r['nudge_spread']:.1e}",
                         "-" if r["seed_spread"] is None or not np.isfinite(r["seed_spread"])
                         else f"{r['seed_spread']:.1e}", f"{r['tolerance']:.0e}",
                         "-" if d is None else str(d)))
        return Table(["quantity", "nominal", "1-ulp nudge", "seeds (sd)", "tolerance", "decimals"], rows)

    def counts(self) -> dict[str, int]:
        """How many rows have their nudge spread below the tolerance, below the seed spread, etc."""
        rows = self.rows
        seeded = [r for r in rows if r["seed_spread"] is not None and np.isfinite(r["seed_spread"])]
        return {"rows": len(rows), "nudge_below_tolerance": sum(r["nudge_spread"] <= r["tolerance"] for r in rows),
                "seeded": len(seeded),
                "nudge_below_seeds": sum(r["nudge_spread"] < r["seed_spread"] for r in seeded),
                "seeds_above_tolerance": sum(r["seed_spread"] > r["tolerance"] for r in seeded)}

    def plot(self):
        """Nudge spread, seed spread and tolerance per quantity (log scale); returns the figure."""
        import matplotlib.pyplot as plt

        rows = self.rows
        fig, ax = plt.subplots(figsize=(8, 0.36 * len(rows) + 1.6))
        y = np.arange(len(rows))
        tiny = 1e-18
        seeds = [r["seed_spread"] if r["seed_spread"] is not None else np.nan for r in rows]
        ax.scatter([max(r["nudge_spread"], tiny) for r in rows], y, marker="o", label="one-ulp nudge (largest)")
        ax.scatter(seeds, y, marker="s", label="across noise seeds (sd)")
        ax.scatter([r["tolerance"] for r in rows], y, marker="|", s=300, color="k", label="tolerance")
        ax.set_yticks(y, [f"{r['quantity']} [{r['unit']}]" for r in rows], fontsize=8)
        ax.set_xscale("log")
        ax.set_xlabel("spread, in units of the quantity (zero drawn at the left edge)")
        ax.invert_yaxis()
        # above the axes, so that no point is hidden
        ax.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=3, fontsize="small", frameon=False)
        ax.grid(True, axis="x", alpha=0.3)
        fig.tight_layout()
        return fig


def load(path: str | Path = DEFAULT_PATH) -> StoredReproducibility:
    """Read a measurement stored by :func:`main`."""
    with open(path, encoding="utf-8") as fh:
        return StoredReproducibility(json.load(fh))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tpfbook.reproducibility", description=__doc__.split("\n")[0])
    parser.add_argument("--output", type=Path, default=DEFAULT_PATH, help="where to write the JSON file")
    parser.add_argument("--force", action="store_true", help="replace an existing file")
    args = parser.parse_args(argv)
    try:
        check_writable_target(args.output, force=args.force, make_parents=True)   # before minutes of work
        result = measure(progress=lambda label: print(label, file=sys.stderr, flush=True))
        text = json.dumps(result, indent=1, allow_nan=False) + "\n"
        atomic_write_bytes(args.output, text.encode(), force=args.force, make_parents=True)
    except tpf.TPFError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

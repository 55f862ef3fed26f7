"""The virtual rig's calibration surface over a widened grid (book-side; chapter 4).

``tpf.calibrate.calibrate_rig`` searches the chamber's air speed only up to
0.5 m/s, the top of the range the rig's docstring allows, and the optimum it
returns sits on that edge. This script evaluates the same pipeline (record
the Table I step trials, identify, run the feedback-only controller) over a
wider grid, from still air to 1.3 m/s, and stores every point, because the
grid takes minutes, more than a chapter may spend. It changes no default of
the rig.

Run from the repository root::

    python book/calibration_surface.py --force

which writes ``book/data/calibration/surface.json`` (see ``book/data/README.md``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from tpfbook.calibrate import PAPER_FEEDBACK_RMS, CalibrationPoint, calibrate_rig
from tpf.data import atomic_write_text
from tpfbook._paths import book_data_path

#: The widened grid: air speed from still air to beyond what chamber vendors quote for an empty
#: workspace; R2 over the three neighbouring E24 values already searched (the cost has its
#: minimum inside them).
WIDE_GRID = {
    "chamber_air_speed_m_per_s": (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.55, 0.6, 0.7, 0.85, 1.0, 1.3),
    "R2_ohm": (5.6, 6.2, 6.8),
}
#: The stored surface (``book/data/calibration/surface.json``).
DEFAULT_PATH = book_data_path("calibration", "surface.json")


def point_dict(p: CalibrationPoint) -> dict:
    """One point as stored."""
    return {"values": p.values, "feedback_rms_deg": {str(f): v for f, v in p.feedback_rms.items()},
            "cost": p.cost, "cooling_time_constant_s": p.cooling_time_constant_s,
            "steady_angle_at_vmax_deg": p.steady_angle_at_vmax_deg,
            "steady_fibre_at_vmax_C": p.steady_fibre_at_vmax_C, "holds_peak": p.holds_peak}


def load(path: str | Path = DEFAULT_PATH) -> dict:
    """The stored surface: ``{"grid": ..., "points": [...], ...}``."""
    return json.loads(Path(path).read_text())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=DEFAULT_PATH)
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--force", action="store_true", help="overwrite an existing file")
    args = ap.parse_args(argv)
    if args.out.exists() and not args.force:
        print(f"{args.out} exists (use --force)", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    best, points = calibrate_rig(WIDE_GRID, processes=args.processes,
                                 progress=lambda p: print(p.values, round(p.cost, 4), flush=True))
    out = {"simulated": True, "command": "python book/calibration_surface.py --force",
           "grid": {k: list(v) for k, v in WIDE_GRID.items()}, "targets_deg": {str(f): v for f, v in
                                                                              PAPER_FEEDBACK_RMS.items()},
           "best_holding_peak": best.values, "points": [point_dict(p) for p in points]}
    atomic_write_text(args.out, json.dumps(out, indent=1) + "\n", force=True)
    print(f"wrote {args.out} ({len(points)} points, {time.perf_counter() - t0:.0f} s); best holding the peak: "
          f"{best.values}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

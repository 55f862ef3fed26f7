"""The whole pipeline on rigs of other structures (chapter 11).

For the calibrated rig and each variant of :data:`tpf.STRUCTURE_VARIANTS`:

1. the Table I records on that rig (:func:`tpf.generate_identification_data`);
2. identification from those records alone (:func:`tpf.identify`), and the
   angle model's structure chosen from them (:func:`tpf.select_angle_model`);
3. every single-fibre controller built from that identification, the
   Kalman filter designed on the same records, the predictive controllers
   on the selected model (and, for comparison, the MPC on eq. (1) with the
   softening spring);
4. runs on that rig over :data:`SCORED_SEEDS`, scored against the rig's own
   achievable bound (:class:`tpfbook.bounds.BoundSolver` on its physics).

Nothing is tuned here: the preview's lead, the MPC's horizon and weights
come from the choice studies of :mod:`tpfbook.predictive` (calibrated
rig, seeds 101-102); the selection rule is :mod:`tpf.selection`'s.

The full study takes minutes; its result is stored in
``book/results/other_rigs.json``, made by :data:`RECOMPUTE_COMMAND`.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

import tpf
from .bounds import BoundSolver
from tpf import STRUCTURE_VARIANTS, VARIANT_NAMES, TPFError, variant_params

__all__ = ["RIGS", "CONTROLLER_KINDS", "SCORED_SEEDS", "FREQUENCIES", "PERIODS", "SCORED_PERIODS", "RECORD_SEED", "GOAL", "STORED_PATH",
           "RECOMPUTE_COMMAND", "CONTROLLER_LABELS", "CANDIDATE_LABELS", "rig_study", "run_study", "load_study", "variants_rows", "selection_rows",
           "goal_rows"]

#: The rigs: the calibrated one and the variants.
RIGS: tuple[str, ...] = ("ours",) + VARIANT_NAMES
#: The controllers, in the table's order (``mpc_softening``: the MPC on eq. 1 with the softening spring).
CONTROLLER_KINDS: tuple[str, ...] = ("feedback", "proposed", "kalman", "preview", "mpc", "mpc_softening")
#: The controllers' and the candidate angle models' names in tables and figures.
CONTROLLER_LABELS = {"feedback": "feedback", "proposed": "proposed", "kalman": "Kalman", "preview": "preview",
                     "mpc": "MPC", "mpc_softening": "MPC, softening"}
CANDIDATE_LABELS = {"eq1": "eq. (1)", "softening": "softening", "quadratic": "quadratic", "slow": "slow mode",
                    "softening+slow": "softening\n+ slow", "quadratic+slow": "quadratic\n+ slow"}
#: Noise seeds of the scored runs (the choice studies of the predictive controllers used 101 and 102).
SCORED_SEEDS: tuple[int, ...] = tuple(range(1, 11))
FREQUENCIES: tuple[float, ...] = (0.03, 0.06)
#: Periods of each run and the last ones scored: a rig with a slow mode (the creep arm relaxes over
#: 25 s) needs more than the default three to settle into the periodic response the bound is taken on.
PERIODS, SCORED_PERIODS = 6, 2
#: Base seed of each rig's Table I records.
RECORD_SEED = 0
#: ``ratio, offset_deg``: the best single-fibre controller within ``ratio x bound + offset``.
GOAL = (1.15, 0.05)
STORED_PATH = Path(__file__).resolve().parent.parent / "results" / "other_rigs.json"
RECOMPUTE_COMMAND = "cd book && python -m tpfbook.structures --force"


def _controller(kind: str, ident, selected, softening, rig, records: Path):
    th = ident.thermal
    if kind in ("feedback", "proposed"):
        return tpf.build_controller(kind, th, ident.angle, rig)
    if kind == "kalman":  # designed on this rig's own records
        return tpf.build_controller("kalman", th, ident.angle, rig, data=records)
    if kind in ("preview", "mpc"):
        return tpf.build_controller(kind, th, selected, rig)
    if kind == "mpc_softening":
        ctrl = tpf.build_controller("mpc", th, softening, rig)
        ctrl.name = "mpc_softening"
        return ctrl
    raise ValueError(kind)


def rig_study(name: str, seeds: Sequence[int] = SCORED_SEEDS, frequencies: Sequence[float] = FREQUENCIES,
              kinds: Sequence[str] = CONTROLLER_KINDS, workdir: str | Path | None = None) -> dict[str, Any]:
    """The pipeline on rig ``name`` (``"ours"`` or a variant): records, identification, selection, runs, bound.

    Returns a JSON-ready dict: the selection (:meth:`tpf.ModelSelection.to_json`), the bound per frequency,
    and per controller and frequency the RMS [deg] of every seed (``nan`` where a controller could not be
    built from this rig's records, with the reason under ``failures``).
    """
    params = variant_params(name)
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        records = Path(tmp) / name
        tpf.generate_identification_data(records, seed=RECORD_SEED, params=params)
        ident = tpf.identify(records)
        selection = tpf.select_angle_model(records)
        softening = selection.models.get("softening", ident.angle_softening)
        solver = BoundSolver(params)
        bounds = {f"{f:g}": solver.solve(float(f)).rms_deg for f in frequencies}
        rms: dict[str, dict[str, list[float]]] = {k: {} for k in kinds}
        failures: dict[str, str] = {}
        for kind in kinds:
            for f in frequencies:
                out = []
                for seed in seeds:
                    rig = tpf.VirtualRig(params, seed=seed, camera=False)
                    try:
                        ctrl = _controller(kind, ident, selection.model, softening, rig, records)
                    except (TPFError, np.linalg.LinAlgError) as exc:
                        failures[kind] = f"{type(exc).__name__}: {exc}"
                        out.append(math.nan)
                        continue
                    run = tpf.tracking_run(ctrl, float(f), rig=rig, seed=seed, periods=PERIODS,
                                           scored_periods=SCORED_PERIODS)
                    out.append(float(run.rms()))
                rms[kind][f"{f:g}"] = out
    return {"rig": name, "models": "calibrated rig" if name == "ours" else STRUCTURE_VARIANTS[name].models,
            "selection": selection.to_json(), "bound_deg": bounds, "rms_deg": rms, "failures": failures}


def run_study(rigs: Sequence[str] = RIGS, seeds: Sequence[int] = SCORED_SEEDS,
              frequencies: Sequence[float] = FREQUENCIES, kinds: Sequence[str] = CONTROLLER_KINDS,
              workers: int = 1) -> dict[str, Any]:
    """:func:`rig_study` on every rig, with the settings that made it (``workers`` processes, one rig each)."""
    if workers > 1:
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            done = list(pool.map(rig_study, rigs, *([x] * len(rigs) for x in (seeds, frequencies, kinds))))
    else:
        done = [rig_study(r, seeds, frequencies, kinds) for r in rigs]
    return {"schema": "tpfbook.other_rigs/1", "command": RECOMPUTE_COMMAND, "seeds": list(seeds),
            "periods": PERIODS, "scored_periods": SCORED_PERIODS,
            "frequencies_Hz": list(frequencies), "record_seed": RECORD_SEED,
            "rigs": {r: d for r, d in zip(rigs, done)}}


def load_study(path: str | Path = STORED_PATH) -> dict[str, Any]:
    """The stored study (:data:`STORED_PATH`)."""
    return json.loads(Path(path).read_text())


def _stats(values: Sequence[float]) -> tuple[float, float]:
    v = np.asarray(values, dtype=float)
    if np.isnan(v).any():
        return math.nan, math.nan
    return float(v.mean()), float(v.std(ddof=1)) if len(v) > 1 else 0.0


def variants_rows(study: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per rig, frequency and controller: mean and spread of the RMS over seeds, ratio to the bound."""
    rows = []
    for name, r in study["rigs"].items():
        for f, bound in r["bound_deg"].items():
            for kind, per in r["rms_deg"].items():
                mean, sd = _stats(per[f])
                rows.append({"rig": name, "frequency_Hz": float(f), "controller": kind, "rms_deg": mean,
                             "sd_deg": sd, "bound_deg": bound, "ratio": mean / bound})
    return rows


def selection_rows(study: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per rig and candidate: its leave-one-voltage-out error, and whether it was chosen."""
    rows = []
    for name, r in study["rigs"].items():
        sel = r["selection"]
        for cand in sel["candidates"]:
            rows.append({"rig": name, "candidate": cand, "validation_rmse_deg": sel["validation_rmse_deg"][cand],
                         "fit_rmse_deg": sel["fit_rmse_deg"][cand], "chosen": cand == sel["choice"]})
    return rows


def goal_rows(study: dict[str, Any], goal: tuple[float, float] = GOAL) -> list[dict[str, Any]]:
    """Per rig and frequency: the best single-fibre controller, its mean RMS, and the goal ``ratio x bound + offset``."""
    ratio, offset = goal
    rows = []
    for name, r in study["rigs"].items():
        for f, bound in r["bound_deg"].items():
            means = {k: _stats(v[f])[0] for k, v in r["rms_deg"].items()}
            means = {k: m for k, m in means.items() if math.isfinite(m)}
            best = min(means, key=means.get)
            limit = ratio * bound + offset
            rows.append({"rig": name, "frequency_Hz": float(f), "best": best, "rms_deg": means[best],
                         "bound_deg": bound, "limit_deg": limit, "met": means[best] <= limit})
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tpfbook.structures", description=__doc__.splitlines()[0])
    ap.add_argument("--output", default=str(STORED_PATH))
    ap.add_argument("--force", action="store_true", help="replace an existing result")
    ap.add_argument("--workers", type=int, default=1, help="processes, one rig each (the result is the same)")
    args = ap.parse_args(argv)
    out = Path(args.output)
    if out.exists() and not args.force:
        print(f"{out} exists: pass --force to replace it", file=sys.stderr)
        return 2
    study = run_study(workers=args.workers)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".json.part")
    tmp.write_text(json.dumps(study, indent=1, sort_keys=True))
    tmp.replace(out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

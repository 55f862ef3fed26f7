"""What is reproducible, and to what precision: measured, not assumed.

On one machine with one set of versions every number of the project is
identical from run to run. Across machines it is not: NumPy picks SIMD kernels
for ``exp``, ``log`` and ``pow`` by CPU (its AVX-512 kernels round differently
from its AVX2 and baseline ones, and from the scalar functions the compiled rig
calls), and BLAS sums matrix products in a CPU-dependent order. Such
differences are one unit in the last place (ulp) where they arise; what they
grow to is a property of the computation, so it is measured here.

The measurement perturbs one input by one ulp (``np.nextafter``) and records
how far each headline number moves:

* the rig: its initial state (the ambient it starts at) or one physical
  parameter (the chamber air speed). The rig's instruments quantise what the
  controller sees (AD board, encoder), so a one-ulp change of the rig's state
  never reaches the readings: the closed loop repeats exactly;
* the controller's models: one identified coefficient (``b1`` of eq. 7 or ``c``
  of eq. 1), or one sample of the identification data (which moves the
  output-error fit at about 1e-7 relative). Now a command sometimes lands on the
  other side of a DA step, the loop takes another path, and whole-run numbers
  move by up to about 1e-4 deg. This is the difference two machines show,
  since NumPy's kernels and BLAS enter through the identification fits and the
  Kalman filter.

Beside each nudge spread the table gives the spread across noise seeds, the
physical uncertainty of a number (about a hundred times larger), the tolerance
the tests use (:data:`TOLERANCES`) and the decimals the book prints.

The measurement takes a few minutes, longer than a chapter may spend, so the
appendix shows the stored one (:data:`DEFAULT_PATH`, made by :data:`COMMAND`;
:func:`load` reads it). ``tests/test_book_reproducibility.py`` recomputes a
cheap part and compares it with the stored file to the measured tolerances.
"""

from __future__ import annotations

import dataclasses
import json
import math
import platform
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import tpf

from tpf.data import IdentificationData
from tpf import IdentificationResult, ParameterError, RigParams, RunResult, VirtualRig, identify, tracking_run
from .bounds import load_bounds, solve_bound
from tpf.control import KalmanDesign, design_kalman, make_kalman_controller
from tpf.data import atomic_write_text

from ._paths import book_data_path
from .montecarlo import MC_EXTRAS_PATH, extras_monte_carlo, load_monte_carlo
from .show import Table

__all__ = ["TOLERANCES", "Tolerance", "SpreadRow", "ReproducibilityReport", "RunComparison", "compare_runs",
           "nudged_identification", "measure_reproducibility", "QUANTISED_SIGNALS", "CONTINUOUS_SIGNALS",
           "DEFAULT_PATH", "COMMAND", "StoredReproducibility", "measure", "load", "write_measurement", "main"]


@dataclass(frozen=True)
class Tolerance:
    """How closely two machines (or two code paths) agree on one kind of number.

    ``value`` is absolute in ``unit`` (relative where ``unit`` is ``"relative"``);
    ``digits`` is the number of decimals the book and the command line print in
    output that the tests compare (a printed digit must sit well above the spread).
    """

    value: float
    unit: str
    digits: int | None
    reason: str


#: The tolerances the tests use, one place. Each is the measured spread under a
#: one-ulp nudge (:func:`measure_reproducibility`, printed in the introduction)
#: times a margin of 3 to 10 (the Kalman controller's spreads are the largest), rounded up to 1, 2 or
#: 5 in its decade.
TOLERANCES: dict[str, Tolerance] = {
    "rates": Tolerance(1e-12, "relative", None,
                       "one-step rates of the compiled, batched and CasADi rigs: the same arithmetic, "
                       "transcendental functions within a few ulp"),
    "states": Tolerance(1e-12, "relative", None,
                        "continuous rig states of two code paths while their readings agree "
                        "(measured up to 7e-16: an ulp of the state, not accumulated)"),
    "identification": Tolerance(1e-6, "relative", 5,
                                "identified b1..b5, c, b after a one-ulp change of one data sample "
                                "(output-error fit stops at its own tolerance)"),
    "rms_deg": Tolerance(1e-3, "deg", 2,
                         "closed-loop RMS tracking error when a command crosses a DA step differently"),
    "estimation_rms_K": Tolerance(5e-3, "K", 2,
                                  "closed-loop estimation RMS when a command crosses a DA step differently"),
    "max_fibre_C": Tolerance(1e-2, "degC", 1, "hottest fibre temperature of a run"),
    "phase_lag_s": Tolerance(1e-2, "s", 1, "phase lag: a whole number of 10 ms samples (one sample apart when a loop diverges)"),
    "bound": Tolerance(1e-9, "relative", 4,
                       "achievable bound (IPOPT): its own convergence tolerance; a cold solve, a warm-started "
                       "one and one on a nudged rig agree to about 1e-12"),
}

#: Signals the instruments or the controller quantise or compute from quantised
#: readings: equal between two paths until a quantiser step is crossed differently.
QUANTISED_SIGNALS = ("angle_deg", "R_ohm", "dT_est_K", "dT_d_K", "v_in_V", "v_applied_V", "u_ff", "u_fb", "fault")
#: The rig's true, continuous signals: within :data:`TOLERANCES` ``["states"]`` while the readings agree.
CONTINUOUS_SIGNALS = ("angle_true_deg", "dT_true_K", "fibre_true_C", "wire_true_C")


# --------------------------------------------------------------------------- comparing two runs
@dataclass(frozen=True)
class RunComparison:
    """How two runs of the same experiment differ (see :func:`compare_runs`).

    Attributes
    ----------
    first_divergence
        First sample whose quantised signals (readings, estimate, command)
        differ, or ``None`` if they agree throughout.
    max_state_rel
        Largest relative difference of the continuous true states before
        ``first_divergence``.
    rms_diff_deg, estimation_diff_K
        Differences of the whole-run scores.
    max_signal_diff
        Largest absolute difference of each signal over the whole run.
    """

    first_divergence: int | None
    max_state_rel: float
    rms_diff_deg: float
    estimation_diff_K: float
    max_signal_diff: dict[str, float]

    def agrees(self) -> bool:
        """Within :data:`TOLERANCES`: states before any divergence, and the scores."""
        return (self.max_state_rel <= TOLERANCES["states"].value
                and abs(self.rms_diff_deg) <= TOLERANCES["rms_deg"].value
                and abs(self.estimation_diff_K) <= TOLERANCES["estimation_rms_K"].value)

    def describe(self) -> str:
        div = "never" if self.first_divergence is None else f"from sample {self.first_divergence}"
        return (f"readings and commands differ {div}; true states {self.max_state_rel:.1e} relative before that; "
                f"RMS {self.rms_diff_deg:+.1e} deg, estimation {self.estimation_diff_K:+.1e} K")


def _differs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return ~((a == b) | (np.isnan(a) & np.isnan(b)))


def compare_runs(a: RunResult, b: RunResult) -> RunComparison:
    """Compare two runs of one experiment made by two code paths (or on two machines).

    Two paths whose arithmetic differs by an ulp give the same readings as long
    as no quantiser step is crossed differently; the true, continuous states
    then agree to the ulp. After a divergence the loop takes another path and
    only the scores are comparable (to :data:`TOLERANCES`).
    """
    if a.time_s.shape != b.time_s.shape:
        raise ParameterError(f"runs of different lengths ({a.time_s.size} and {b.time_s.size} samples)")
    n = a.time_s.size
    first = n
    for name in QUANTISED_SIGNALS:
        d = np.flatnonzero(_differs(np.asarray(getattr(a, name), float), np.asarray(getattr(b, name), float)))
        if d.size:
            first = min(first, int(d[0]))
    worst = 0.0
    for name in CONTINUOUS_SIGNALS:
        x, y = getattr(a, name)[:first], getattr(b, name)[:first]
        scale = np.maximum(np.maximum(np.abs(x), np.abs(y)), 1.0)
        if x.size:
            worst = max(worst, float(np.nanmax(np.abs(x - y) / scale)))
    diffs = {name: float(np.nanmax(np.abs(np.asarray(getattr(a, name), float) - np.asarray(getattr(b, name), float))))
             for name in QUANTISED_SIGNALS + CONTINUOUS_SIGNALS}
    return RunComparison(first_divergence=None if first == n else first, max_state_rel=worst,
                         rms_diff_deg=b.rms() - a.rms(), estimation_diff_K=b.estimation_rms() - a.estimation_rms(),
                         max_signal_diff=diffs)


# --------------------------------------------------------------------------- the nudges
def nudged_identification(data: IdentificationData, trial: int = 0, sample: int = 1500,
                          column: str = "temperature_C") -> IdentificationResult:
    """Identify from ``data`` with one sample of one trial moved up by one ulp."""
    t = data.trials[trial]
    values = np.array(getattr(t, column), dtype=float)
    values[sample] = np.nextafter(values[sample], np.inf)
    trials = data.trials[:trial] + (dataclasses.replace(t, **{column: values}),) + data.trials[trial + 1:]
    return identify(dataclasses.replace(data, trials=trials))


def _up(x: float) -> float:
    return float(np.nextafter(x, np.inf))


@dataclass(frozen=True)
class _Setup:
    """One variant of the experiment: the models the controller uses and the rig it runs on."""

    label: str
    ident: IdentificationResult
    rig_params: RigParams
    ambient_C: float
    design: KalmanDesign | None = None


def _run(kind: str, f: float, setup: _Setup, seed: int) -> RunResult:
    rig = VirtualRig(setup.rig_params, seed=seed, camera=False, ambient=setup.ambient_C)
    th, an = setup.ident.thermal, setup.ident.angle
    if kind == "kalman":
        return tracking_run(make_kalman_controller(th, an, rig, design=setup.design), f, rig=rig, seed=seed)
    return tracking_run(kind, f, th, an, rig=rig, seed=seed)


# --------------------------------------------------------------------------- the report
@dataclass(frozen=True)
class SpreadRow:
    """One quantity of the reproducibility table."""

    quantity: str
    unit: str
    nominal: float
    nudge_spread: float
    seed_spread: float
    tolerance: Tolerance

    @property
    def margin(self) -> float:
        """Tolerance over the measured nudge spread (``inf`` where nothing moved)."""
        return self.tolerance.value / self.nudge_spread if self.nudge_spread > 0 else math.inf


@dataclass(frozen=True)
class ReproducibilityReport:
    """The measured spreads (:func:`measure_reproducibility`)."""

    rows: tuple[SpreadRow, ...]
    nudges: tuple[str, ...]
    seeds: tuple[int, ...]
    identification_rel: dict[str, float]
    rig_nudge_divergences: int
    rig_nudge_runs: int

    def within_tolerance(self) -> bool:
        """Every nudge spread within the tolerance the tests use."""
        return all(r.nudge_spread <= r.tolerance.value for r in self.rows) and \
            max(self.identification_rel.values()) <= TOLERANCES["identification"].value

    def table(self) -> str:
        """The table as text (quantity, nominal, spread under a nudge, across seeds, tolerance, decimals).

        The nominal value is printed with the decimals of the last column.
        """
        head = (f"{'quantity':46s} {'nominal':>9s} {'1-ulp nudge':>12s} {'seeds (sd)':>11s} "
                f"{'tolerance':>10s} {'printed':>8s}")
        lines = [head]
        for r in self.rows:
            digits = "-" if r.tolerance.digits is None else f"{r.tolerance.digits} dec."
            nominal = f"{r.nominal:.{4 if r.tolerance.digits is None else r.tolerance.digits}f}"
            lines.append(f"{r.quantity + ' [' + r.unit + ']':46s} {nominal:>9s} {r.nudge_spread:12.1e} "
                         f"{r.seed_spread:11.1e} {r.tolerance.value:10.0e} {digits:>8s}")
        return "\n".join(lines)

    def to_json(self) -> dict[str, Any]:
        return {"nudges": list(self.nudges), "seeds": list(self.seeds),
                "identification_rel": self.identification_rel,
                "rig_nudge_divergences": self.rig_nudge_divergences, "rig_nudge_runs": self.rig_nudge_runs,
                "rows": [{"quantity": r.quantity, "unit": r.unit, "nominal": r.nominal,
                          "nudge_spread": r.nudge_spread, "seed_spread": r.seed_spread,
                          "tolerance": r.tolerance.value, "digits": r.tolerance.digits} for r in self.rows]}

    def plot(self, ax=None):
        """Nudge spread, seed spread and tolerance per quantity, on a log scale."""
        import matplotlib.pyplot as plt

        if ax is None:
            _, ax = plt.subplots(figsize=(8, 0.45 * len(self.rows) + 1.2))
        y = np.arange(len(self.rows))
        tiny = 1e-18
        ax.scatter([max(r.nudge_spread, tiny) for r in self.rows], y, marker="o", label="one-ulp nudge (max)")
        ax.scatter([max(r.seed_spread, tiny) for r in self.rows], y, marker="s", label="across seeds (sd)")
        ax.scatter([r.tolerance.value for r in self.rows], y, marker="|", s=300, color="k", label="tolerance")
        ax.set_yticks(y, [f"{r.quantity} [{r.unit}]" for r in self.rows])
        ax.set_xscale("log")
        ax.set_xlabel("spread (units of the quantity)")
        ax.invert_yaxis()
        ax.legend(loc="lower right", fontsize="small")
        ax.grid(True, axis="x", alpha=0.3)
        return ax


def measure_reproducibility(data: IdentificationData, ident: IdentificationResult | None = None,
                            controllers: Sequence[str] = ("feedback", "proposed", "kalman"),
                            frequencies: Sequence[float] = (0.03, 0.06), seeds: Sequence[int] = (2, 3, 4, 5),
                            seed: int = 1, stored: bool = True,
                            progress: Callable[[str], None] | None = None) -> ReproducibilityReport:
    """Measure how far the headline numbers move under one-ulp nudges and across seeds.

    Parameters
    ----------
    data, ident
        The identification data and (optionally) what was identified from it.
    controllers, frequencies
        The runs of Table III (``"kalman"`` is the two-node EKF of chapter 7).
    seeds
        Other noise seeds, for the physical spread; ``seed`` is the nominal one.
    stored
        Also recompute the stored results: the bound at 0.06 Hz (``book/data/bounds``,
        cold solves on the calibrated and a nudged rig) and the first two rigs
        of the stored Monte Carlo (``book/data/robustness``, as identified and with
        ``b1`` one ulp larger). Their spread is the distance to the stored value,
        which was computed on another machine.
    progress
        Called with a label before each group of runs.
    """
    ident = ident if ident is not None else identify(data)
    base_params = RigParams()
    th, an = ident.thermal, ident.angle
    data_ident = nudged_identification(data)
    needs_design = "kalman" in controllers

    def setup(label, ident_, params=base_params, ambient=base_params.ambient_C):
        design = design_kalman(ident_.thermal, data, trials=ident_.trials) if needs_design else None
        return _Setup(label, ident_, params, ambient, design)

    nominal = setup("nominal", ident)
    rig_nudges = [
        dataclasses.replace(nominal, label="rig: initial state (ambient +1 ulp)", ambient_C=_up(base_params.ambient_C)),
        dataclasses.replace(nominal, label="rig: air speed +1 ulp", rig_params=dataclasses.replace(
            base_params, chamber_air_speed_m_per_s=_up(base_params.chamber_air_speed_m_per_s))),
    ]
    model_nudges = [
        setup("model: b1 of eq. (7) +1 ulp", dataclasses.replace(ident, thermal=dataclasses.replace(th, b1=_up(th.b1)))),
        setup("model: c of eq. (1) +1 ulp", dataclasses.replace(ident, angle=dataclasses.replace(an, c=_up(an.c)))),
        setup("data: one camera sample +1 ulp", data_ident),
    ]
    ident_rel = {}
    for name in ("b1", "b2", "b3", "b4", "b5"):
        a, b = getattr(th, name), getattr(data_ident.thermal, name)
        ident_rel[name] = abs(b - a) / abs(a)
    for name in ("c", "b"):
        a, b = getattr(an, name), getattr(data_ident.angle, name)
        ident_rel[name] = abs(b - a) / abs(a)

    metrics: dict[str, Callable[[RunResult], float]] = {
        "rms_deg": lambda r: r.rms(), "estimation_rms_K": lambda r: r.estimation_rms(),
        "max_fibre_C": lambda r: r.max_fibre_temperature_C, "phase_lag_s": lambda r: r.phase_lag_s()}
    units = {"rms_deg": "deg", "estimation_rms_K": "K", "max_fibre_C": "degC", "phase_lag_s": "s"}
    labels = {"rms_deg": "RMS", "estimation_rms_K": "estimation RMS", "max_fibre_C": "hottest fibre",
              "phase_lag_s": "phase lag"}
    rows = []
    divergences = rig_runs = 0
    for kind in controllers:
        for f in frequencies:
            if progress is not None:
                progress(f"{kind} at {f:g} Hz")
            ref = _run(kind, f, nominal, seed)
            nudged = []
            for s in rig_nudges:
                r = _run(kind, f, s, seed)
                rig_runs += 1
                divergences += compare_runs(ref, r).first_divergence is not None
                nudged.append(r)
            nudged += [_run(kind, f, s, seed) for s in model_nudges]
            others = [_run(kind, f, nominal, s) for s in seeds]
            for key, fn in metrics.items():
                x0 = fn(ref)
                spread = max(abs(fn(r) - x0) for r in nudged)
                sd = float(np.std([x0] + [fn(r) for r in others], ddof=1)) if others else math.nan
                rows.append(SpreadRow(f"{kind} {f:g} Hz: {labels[key]}", units[key], x0, spread, sd, TOLERANCES[key]))
    if stored:
        if progress is not None:
            progress("stored results")
        rows += _stored_rows(data, th, an, base_params)
    return ReproducibilityReport(rows=tuple(rows), nudges=tuple(s.label for s in rig_nudges + model_nudges),
                                 seeds=(seed, *seeds), identification_rel=ident_rel,
                                 rig_nudge_divergences=divergences, rig_nudge_runs=rig_runs)


def _stored_rows(data: IdentificationData, th, an, params: RigParams) -> list[SpreadRow]:
    """Recompute stored results against their files (see :func:`measure_reproducibility`)."""
    rows = []
    table = load_bounds(params=params)
    nudged = dataclasses.replace(params, chamber_air_speed_m_per_s=_up(params.chamber_air_speed_m_per_s))
    for anta in (False, True):
        ref = table.result(0.06, anta).rms_deg
        fresh = [solve_bound(0.06, antagonistic=anta, params=p, settings=table.settings).rms_deg
                 for p in (params, nudged)]
        rows.append(SpreadRow(f"stored bound 0.06 Hz{', antagonistic' if anta else ''}", "relative", ref,
                              max(abs(x - ref) / ref for x in fresh), math.nan, TOLERANCES["bound"]))
    mc = load_monte_carlo(MC_EXTRAS_PATH)
    spread = {name: 0.0 for name in mc.rms_deg}
    for thermal in (th, th.replace(b1=_up(th.b1))):
        fresh = extras_monte_carlo(thermal, an, data_dir=data, extras_n_rigs=2, workers=1)
        for name in spread:
            spread[name] = max(spread[name], float(np.max(np.abs(fresh.rms_deg[name][:2] - mc.rms_deg[name][:2]))))
    for name, value in spread.items():
        rows.append(SpreadRow(f"stored Monte Carlo, {name}, 2 rigs", "deg", float(mc.rms_deg[name][0, 0]), value,
                              math.nan, TOLERANCES["rms_deg"]))
    return rows


# --------------------------------------------------------------------------- the stored measurement
#: Where the measurement is stored (under book/, beside the chapters).
DEFAULT_PATH = book_data_path("reproducibility.json")
#: The command that makes :data:`DEFAULT_PATH` (also ``python -m tpfbook reproducibility --force``).
COMMAND = "python -m tpfbook.reproducibility --force"


def measure(progress=None, **kwargs: Any) -> dict[str, Any]:
    """Run the measurement on the shipped data; returns the JSON-ready result.

    ``kwargs`` go to :func:`measure_reproducibility`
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


def write_measurement(output: str | Path = DEFAULT_PATH, force: bool = False) -> Path:
    """Measure (:func:`measure`, a few minutes; progress on stderr) and store the result at ``output``."""
    result = measure(progress=lambda label: print(label, file=sys.stderr, flush=True))
    text = json.dumps(result, indent=1, allow_nan=False) + "\n"
    atomic_write_text(Path(output), text, force=force)
    return Path(output)


def main(argv: list[str] | None = None) -> int:
    """``python -m tpfbook.reproducibility [--output PATH] [--force]``: ``python -m tpfbook reproducibility``."""
    from .cli import main as book_main

    return book_main(["reproducibility", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())

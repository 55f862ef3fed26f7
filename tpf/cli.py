"""Command line: ``python -m tpf SUBCOMMAND ...``.

Subcommands: ``generate-data``, ``identify``, ``reproduce``, ``track``,
``bench``, ``faults``. Each prints a human-readable summary, or with ``--json``
one JSON object whose shape is a public contract (keys may be added, never
renamed).

Bad input ends with exit status 2 and a one-line message on stderr, never a
traceback (control characters in it are escaped). Commands that write files
(``generate-data``, ``track --rrd``) check their targets before any work,
write each file atomically (``generate-data`` the whole set at once, under a
lock) and refuse to replace an existing one without ``--force``; ``--force``
replaces only regular files (:mod:`tpf.safeio`). Requests are bounded before
any work (:mod:`tpf.validate`). Ctrl-C exits with status 130, SIGTERM with
143 (worker processes end too), leaving nothing half-written. A closed pipe
(``tpf ... | head``) ends the command quietly with status 141, as SIGPIPE
would; a closed or failing standard output is an error (status 2), never a
silent loss. Warnings raised on the way to an error are not shown (the
error explains them).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

from . import paper
from .control.factory import CONTROLLERS, predictive_angle_model
from .data import data_dir
from ._startup import loaded
from .errors import FileAccessError, TPFError, cut, one_line
from .safeio import Terminated, check_writable_target, describe_os_error
from .validate import (MAX_REPEATS, MAX_SEED, check_frequencies, check_run_request, check_seed, check_workers,
                       cpu_count)
from ._version import __version__
from .progress import open_bar, terminal_bar

__all__ = ["main", "build_parser", "default_data_dir", "PAPER_TABLE_III"]

PAPER_TABLE_III = paper.TABLE_III_RMS_DEG
FREQUENCIES = paper.TABLE_III_FREQUENCIES_HZ


class UsageError(Exception):
    """Bad command-line usage (exit status 2)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, status 2; quoted arguments cut (argparse quotes them whole)
        raise UsageError(f"{self.prog}: {cut(message, 200)}")


def default_data_dir() -> Path:
    """Deprecated: use :func:`tpf.data_dir` (the shipped data, or ``$TPF_DATA_DIR``)."""
    warnings.warn("tpf.cli.default_data_dir is deprecated; use tpf.data_dir()", DeprecationWarning, stacklevel=2)
    return data_dir()


def _dump(obj: Any) -> str:
    def clean(v):
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        if isinstance(v, float) and not math.isfinite(v):
            return None
        return v

    return json.dumps(clean(obj), indent=2)


def _print(*values: Any) -> None:
    """``print`` to stdout; a failure there (a full disk, a failing device) names standard output."""
    try:
        print(*values)
    except BrokenPipeError:
        raise
    except OSError as exc:
        raise FileAccessError(f"standard output: cannot write: {describe_os_error(exc)}") from None


def _progress(args):
    """A progress-bar factory for a long command: on a terminal only, and never with ``--json``."""
    return terminal_bar(enabled=not args.json)


# --------------------------------------------------------------------------- commands
def cmd_generate_data(args) -> int:
    from .experiments import generate_identification_data

    files = generate_identification_data(args.directory, seed=args.seed, force=args.force)
    if args.json:
        _print(_dump({"directory": str(args.directory), "seed": args.seed, "files": [p.name for p in files]}))
    else:
        _print(f"wrote {len(files)} files to {args.directory} (seed {args.seed}; simulated data from the virtual rig)")
    return 0


def _identify(directory: Path, method: str = "output_error"):
    from .data.schema import read_directory

    data = read_directory(directory)  # validate first: bad input fails fast, before SciPy is even imported
    from .identify import identify

    return identify(data, method=method)


def cmd_identify(args) -> int:
    from .uncertainty import identify_report

    result = _identify(Path(args.directory), args.method)
    out = identify_report(result)
    if args.json:
        _print(_dump(out))
        return 0
    th, an, fit = result.thermal, result.angle, result.fit
    _print(f"identified from {args.directory} ({len(result.trials)} trials, {result.method} fit)")
    _print("eq. (7):  " + "  ".join(f"b{i}={getattr(th, f'b{i}'):.6g}" for i in range(1, 6)))
    _print(f"eq. (1):  c={an.c:.4g} N m/K  b={an.b:.4g} N m s/rad  k_s={an.k_s:.4g} N m/rad (scale fixed by k_s)")
    _print(f"          c/k_s = {math.degrees(an.gain_rad_per_K):.4f} deg/K, b/k_s = {an.time_constant_s:.3f} s")
    _print(f"fit:      temperature RMSE {fit.temperature_rmse_K:.3f} K, angle RMSE {fit.angle_rmse_deg:.3f} deg")
    if result.angle_softening is not None and result.fit_softening is not None:
        sa = result.angle_softening
        _print(f"eq. (1) with a softening spring (the predictive controllers' model): softening "
              f"{sa.softening_per_K:.4g} 1/K, c/k_s = {math.degrees(sa.gain_rad_per_K):.4f} deg/K at rest, "
              f"b/k_s = {sa.time_constant_s:.3f} s; angle RMSE {result.fit_softening.angle_rmse_deg:.3f} deg")
    se = out["std_error"]
    _print("std err:  " + "  ".join(f"b{i}={se[f'b{i}']:.2g}" for i in range(1, 6))
          + f"  c/k_s={math.degrees(se['c_over_k_s']):.2g} deg/K  b/k_s={se['b_over_k_s']:.2g} s "
          f"({out['std_error_method']}; 95 % interval +/- {out['t_critical_95']:.2f} std err)")
    _print("leave one voltage out (fit on the others):  "
          + "  ".join(f"{v} V: {q['temperature_rmse_K']:.3f} K / {q['angle_rmse_deg']:.3f} deg"
                      for v, q in out["leave_one_voltage_out"].items()))
    return 0


#: Controllers the command line can run: the paper's two, the Kalman variant
#: (issue 4) and the antagonistic drive (issue 5).
CLI_CONTROLLERS = CONTROLLERS


class _Runner:
    """Builds and runs controllers for the commands, identifying (and designing the filter) once."""

    def __init__(self, data: Path) -> None:
        self.ident = _identify(data)
        self.data = data
        self._design = None

    def design(self):
        """The Kalman design, from the records of this identification (made once)."""
        from .control.kalman import design_kalman

        return design_kalman(self.ident)

    def track(self, kind: str, frequency: float, seed: int, periods: int = 3):
        from .loop import SCORED_PERIODS, tracking_run

        scored = min(SCORED_PERIODS, periods)  # a short run is scored over all of its periods
        if kind not in CLI_CONTROLLERS:
            raise UsageError(f"tpf: unknown controller {kind!r} (choose from {', '.join(CLI_CONTROLLERS)})")
        # every model, and the Kalman design, from the identification of --data
        return tracking_run(kind, frequency, self.ident, seed=seed, periods=periods, scored_periods=scored)


#: How many noise seeds after ``--seed`` ``reproduce`` scores the Kalman filter's band on.
COVERAGE_SEED_COUNT = 10


def cmd_reproduce(args) -> int:
    from .analysis.estimation import coverage_across_seeds, estimation_rms_K, two_sigma_coverage
    from .data import read_directory

    kinds = ("feedback", "proposed", "kalman")
    bar = open_bar(_progress(args), 2 + len(FREQUENCIES) * len(kinds), "reproduce", unit="step")
    bar.set_postfix_str("identification")
    runner = _Runner(Path(args.data))
    bar.update(1)
    rms: dict[str, dict[str, float]] = {}
    runs: dict[str, list] = {"proposed": [], "kalman": []}
    for f in FREQUENCIES:
        rms[f] = {}
        for kind in kinds:
            bar.set_postfix_str(f"{kind} at {f} Hz")
            res = runner.track(kind, float(f), args.seed)
            bar.update(1)
            rms[f][kind] = res.rms()
            if kind in runs:
                runs[kind].append(res)
    ident = runner.ident
    out = {"rms_deg": rms, "paper_rms_deg": PAPER_TABLE_III, "parameters": ident.to_json(),
           "estimation_rms_K": estimation_rms_K(ident.thermal, ident.angle, runs=runs)}
    rig_info = read_directory(Path(args.data)).rig
    out["kalman_2sigma_coverage"] = two_sigma_coverage(runner.design(), runs["kalman"], rig_info.bridge,
                                                       rig_info.v_min_V)["coverage"]
    # the same band on the ten seeds after --seed, at the same frequencies: one seed, with its spread beside it
    bar.set_postfix_str(f"Kalman band on {COVERAGE_SEED_COUNT} more seeds")
    seeds = tuple(range(args.seed + 1, args.seed + 1 + COVERAGE_SEED_COUNT))
    spread = coverage_across_seeds(runner.design(), ident.thermal, ident.angle,
                                   frequencies=tuple(float(f) for f in FREQUENCIES), seeds=seeds)
    bar.update(1)
    bar.close()
    out["kalman_2sigma_coverage_seeds"] = {"mean": spread["mean"], "min": spread["min"], "n": spread["n"],
                                           "seeds": list(seeds)}
    if args.json:
        _print(_dump(out))
        return 0
    _print("Table III, RMS error [deg] (virtual rig, simulated; paper in brackets)")
    _print(f"{'':18s}{'f = 0.03 Hz':>20s}{'f = 0.06 Hz':>20s}")
    for kind in kinds:
        # two decimals: what is reproducible on every machine (tpf.analysis.reproducibility); the paper printed three
        cells = [f"{rms[f][kind]:.2f}" + (f" ({PAPER_TABLE_III[f][kind]:.3f})" if kind in PAPER_TABLE_III[f] else "")
                 for f in FREQUENCIES]
        _print(f"{kind:18s}{cells[0]:>20s}{cells[1]:>20s}")
    e = out["estimation_rms_K"]
    _print(f"temperature estimation RMS over these runs: eq. (7) {e['model']:.2f} K, Kalman filter {e['kalman']:.2f} K")
    sp = out["kalman_2sigma_coverage_seeds"]
    _print(f"Kalman filter: {100 * out['kalman_2sigma_coverage']:.0f} % of scored samples inside its +/- 2 sigma band "
          f"(seeds {seeds[0]}-{seeds[-1]}: mean {100 * sp['mean']:.0f} %, lowest {100 * sp['min']:.0f} %)")
    return 0


def cmd_track(args) -> int:
    if args.controller not in CLI_CONTROLLERS:
        raise UsageError(f"tpf track: unknown controller {args.controller!r} (choose from {', '.join(CLI_CONTROLLERS)})")
    if not args.frequency > 0:
        raise UsageError(f"tpf track: --frequency must be > 0 Hz, got {args.frequency}")
    check_run_request(args.frequency, args.periods)  # the run's length, before anything is computed
    check_seed(args.seed)
    if args.rrd is not None:
        check_writable_target(args.rrd, force=args.force)  # the target, before the simulation runs
    res = _Runner(Path(args.data)).track(args.controller, args.frequency, args.seed, args.periods)
    if args.rrd is not None:
        from .record import save_rrd

        save_rrd(res, args.rrd, force=args.force)
    out = res.summary()
    if args.json:
        _print(_dump(out))
        return 0
    _print(f"{args.controller} at {args.frequency:g} Hz: RMS {out['rms_deg']:.3f} deg, "
          f"max fibre {out['max_fibre_temperature_C']:.1f} degC, at V_max {100 * out['saturated_fraction']:.1f} % of the time"
          + (f"; recording in {args.rrd}" if args.rrd else ""))
    return 0


def cmd_faults(args) -> int:
    from .analysis.faults import run_suite

    ident = _identify(Path(args.data))
    report = run_suite(ident.thermal, ident.angle, predictive_angle=predictive_angle_model(ident))
    if args.json:
        _print(_dump(report.to_json()))
        return 0
    _print("Fault-injection suite (virtual rig, simulated; interlock fitted)")
    _print(report.table())
    _print("all scenarios passed" if report.passed else "SOME SCENARIOS FAILED")
    return 0


def cmd_bench(args) -> int:
    from .analysis.bench import bench

    out = bench(repeats=args.repeats, batched=not args.no_batched, batched_repeats=args.batched_repeats)
    if args.json:
        _print(_dump(out))
        return 0
    for key, value in out.items():
        if key == "controller_step_s":
            for name, st in value.items():
                _print(f"controller_step_s[{name}]: median {1e3 * st['median']:.3f} ms, p99 {1e3 * st['p99']:.3f} ms"
                      + ("" if st["real_time"] else " (NOT real time: p99 over half the sample)"))
            continue
        _print(f"{key}: {value:.4g}" if isinstance(value, float) else f"{key}: {value}")
    return 0


def cmd_sweep(args) -> int:
    from .analysis.sweep import sweep_report

    if args.frequencies is not None and not all(f > 0 for f in args.frequencies):
        raise UsageError("tpf sweep: --frequencies must all be > 0 Hz")
    if args.frequencies is not None:
        check_frequencies(args.frequencies, name="--frequencies")
    check_workers(args.workers, name="--workers")
    out = sweep_report(frequencies=args.frequencies, data_dir=args.data, workers=args.workers,
                       progress=_progress(args))
    if args.json:
        _print(_dump(out))
        return 0
    names = list(out["rms_deg"])
    _print("Frequency sweep, RMS error [deg] (virtual rig, simulated)")
    _print(f"{'f [Hz]':>8s}" + "".join(f"{n:>20s}" for n in names))
    for i, f in enumerate(out["frequency_Hz"]):
        cells = "".join(f"{out['rms_deg'][n][i]:20.3f}" for n in names)
        _print(f"{f:8.3f}{cells}")
    cross = out.get("crossing_2deg_Hz", {})
    if cross:
        _print("passes 2 deg RMS at: " + ", ".join(f"{k} {v:.4f} Hz" if v == v and v is not None else f"{k} -"
                                                  for k, v in cross.items()))
    return 0


def cmd_bounds(args) -> int:
    from .analysis.bound import EXTRA_FREQUENCIES, SWEEP_FREQUENCIES, BoundSettings, compute_bounds, default_bounds_path

    output = Path(args.output) if args.output is not None else default_bounds_path()
    check_writable_target(output, force=args.force, make_parents=True)   # before minutes of solving
    freqs = args.frequencies if args.frequencies is not None else list(SWEEP_FREQUENCIES + EXTRA_FREQUENCIES)
    if not all(f > 0 for f in freqs):
        raise UsageError("tpf bounds: --frequencies must all be > 0 Hz")
    freqs = check_frequencies(freqs, name="--frequencies")
    settings = BoundSettings() if args.control_interval is None else BoundSettings(control_interval_s=args.control_interval)
    _check_bound_size(freqs, settings)
    bar = terminal_bar(not args.quiet)   # a bar on a terminal, else one line per solve (unless --quiet)
    lines = None if args.quiet or bar is not None else (lambda line: print(line, file=sys.stderr, flush=True))
    table = compute_bounds(freqs, settings=settings, antagonistic=not args.no_antagonistic, progress=lines, bar=bar)
    path = table.save(output, force=args.force)
    _print(f"wrote {path}: {len(table.frequency_Hz)} frequencies in {table.meta['total_time_s']} s")
    return 0


#: Largest optimal-control problem ``bounds`` sets up: input intervals per period, RK4 steps per period.
MAX_BOUND_INTERVALS = 20_000
MAX_BOUND_STEPS = 200_000


def _check_bound_size(freqs: list[float], settings) -> None:
    """Refuse, before CasADi builds it, a problem too large to solve (a tiny frequency or control interval)."""
    ci, h = settings.control_interval_s, settings.integration_step_s
    if not math.isfinite(ci):
        raise UsageError(f"tpf bounds: --control-interval must be finite, got {ci}")
    for f in freqs:
        intervals = max(1.0, (1.0 / f) / ci)
        steps = intervals * max(1.0, ci / h)
        if not (intervals <= MAX_BOUND_INTERVALS and steps <= MAX_BOUND_STEPS):
            raise UsageError(f"tpf bounds: at {f:g} Hz with --control-interval {ci:g} s the problem has "
                             f"{intervals:.3g} input intervals and {steps:.3g} integration steps per period, more "
                             f"than the limits of {MAX_BOUND_INTERVALS:,} and {MAX_BOUND_STEPS:,} (raise the "
                             "frequency or the control interval)")


def cmd_monte_carlo(args) -> int:
    from .analysis.robustness import (MC_EXTRAS_PATH, MC_PREDICTIVE_COMMAND, MC_PREDICTIVE_PATH, extras_monte_carlo,
                                      predictive_monte_carlo, save_monte_carlo)

    output = args.output if args.output is not None else (MC_PREDICTIVE_PATH if args.predictive else MC_EXTRAS_PATH)
    check_writable_target(output, force=args.force, make_parents=True)   # before minutes of runs
    check_workers(args.workers, name="--workers")
    ident = _identify(Path(args.data))
    if args.predictive:
        study = predictive_monte_carlo(ident.thermal, ident.angle, data_dir=Path(args.data), workers=args.workers,
                                       progress=terminal_bar())
        path = save_monte_carlo(study, output, force=args.force, command=MC_PREDICTIVE_COMMAND)
    else:
        study = extras_monte_carlo(ident.thermal, ident.angle, data_dir=Path(args.data), workers=args.workers,
                                   progress=terminal_bar())
        path = save_monte_carlo(study, output, force=args.force)
    _print(f"wrote {path} ({study.n_rigs} rigs, {study.wall_s:.0f} s)")
    return 0


# --------------------------------------------------------------------------- parser
_JSON_HELP = "print one JSON object instead of text (its keys are a stable contract)"
_DATA_HELP = "identification directory (default: the shipped data, or $TPF_DATA_DIR)"


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="tpf", description="Twisted polymeric fibre actuator: models, virtual rig, controllers "
                                        "(a reproduction of Hayashi et al., IEEE RA-L 2019). All data are simulated.")
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    g = sub.add_parser("generate-data", help="record the Table I step trials on the virtual rig")
    g.add_argument("directory", type=_directory, help="directory to write the trials into (created if missing)")
    g.add_argument("--seed", type=_seed, default=0, help="noise seed of the virtual rig (default 0)")
    g.add_argument("--force", action="store_true", help="overwrite existing files")
    g.add_argument("--json", action="store_true", help=_JSON_HELP)
    g.set_defaults(func=cmd_generate_data)

    i = sub.add_parser("identify", help="fit eq. (7) and eq. (1) to a directory of step trials")
    i.add_argument("directory", type=Path, help="directory of step trials (as written by generate-data)")
    i.add_argument("--method", choices=("output_error", "equation_error"), default="output_error",
                   help="output_error: eq. (7) run recursively, fitted to the measured rise (default, the paper's); "
                        "equation_error: linear least squares of one-step predictions")
    i.add_argument("--json", action="store_true", help=_JSON_HELP)
    i.set_defaults(func=cmd_identify)

    r = sub.add_parser("reproduce", help="identify, then run both controllers at 0.03 and 0.06 Hz (Table III)")
    r.add_argument("--data", type=Path, default=None, help=_DATA_HELP)
    r.add_argument("--seed", type=_seed, default=1, help="noise seed of the tracking runs")
    r.add_argument("--json", action="store_true", help=_JSON_HELP)
    r.set_defaults(func=cmd_reproduce)

    t = sub.add_parser("track", help="one tracking run on the virtual rig")
    t.add_argument("--frequency", type=float, required=True, help="trajectory frequency [Hz]")
    t.add_argument("--controller", required=True, help="feedback, proposed, kalman, antagonistic, preview or mpc")
    t.add_argument("--data", type=Path, default=None, help=_DATA_HELP)
    t.add_argument("--seed", type=_seed, default=1, help="noise seed of the run (default 1)")
    t.add_argument("--periods", type=_positive_int, default=3, help="periods of the trajectory to run (default 3)")
    t.add_argument("--rrd", type=_file_name, default=None, help="write a rerun recording of the run")
    t.add_argument("--force", action="store_true", help="overwrite an existing --rrd file")
    t.add_argument("--json", action="store_true", help=_JSON_HELP)
    t.set_defaults(func=cmd_track)

    b = sub.add_parser("bench", help="median wall time of a 100 s closed-loop run")
    b.add_argument("--repeats", type=_repeats, default=9,
                   help=f"timed repeats of the single run (default 9, at most {MAX_REPEATS})")
    b.add_argument("--batched-repeats", type=_repeats, default=3,
                   help=f"repeats of the batched benchmark (1,000 runs of 100 s each; default 3, at most {MAX_REPEATS})")
    b.add_argument("--no-batched", action="store_true", help="skip the batched benchmark")
    b.add_argument("--json", action="store_true", help=_JSON_HELP)
    b.set_defaults(func=cmd_bench)

    w = sub.add_parser("sweep", help="frequency sweep: RMS, phase lag and bound for every controller")
    w.add_argument("--data", type=Path, default=None, help=_DATA_HELP)
    w.add_argument("--frequencies", type=float, nargs="+", default=None, help="frequencies [Hz] (default 15, 0.01..0.15)")
    w.add_argument("--workers", type=_workers, default=_DEFAULT_WORKERS,
                   help=f"processes to share the runs (default {_DEFAULT_WORKERS}, at most the {cpu_count()} CPUs)")
    w.add_argument("--json", action="store_true", help=_JSON_HELP)
    w.set_defaults(func=cmd_sweep)

    f = sub.add_parser("faults", help="run both controllers through the fault-injection scenarios")
    f.add_argument("--data", type=Path, default=None, help=_DATA_HELP)
    f.add_argument("--json", action="store_true", help=_JSON_HELP)
    f.set_defaults(func=cmd_faults)

    o = sub.add_parser("bounds", help="recompute the achievable limit of the sweep (CasADi + IPOPT, minutes)")
    o.add_argument("--output", type=_file_name, default=None, help="where to write the table (default: the shipped one)")
    o.add_argument("--frequencies", type=float, nargs="+", default=None,
                   help="frequencies [Hz] to solve (default: the sweep's and the extra ones)")
    o.add_argument("--no-antagonistic", action="store_true", help="skip the antagonistic bound")
    o.add_argument("--control-interval", type=float, default=None, help="seconds between input changes")
    o.add_argument("--force", action="store_true", help="overwrite an existing table")
    o.add_argument("--quiet", action="store_true", help="print neither progress nor a line per solve")
    o.set_defaults(func=cmd_bounds)

    m = sub.add_parser("monte-carlo", help="recompute the stored Monte Carlo of the single-run controllers (minutes)")
    m.add_argument("--data", type=Path, default=None, help="identification directory (default: the shipped data, or $TPF_DATA_DIR)")
    m.add_argument("--output", type=_file_name, default=None, help="where to write it (default: the shipped file)")
    m.add_argument("--workers", type=_workers, default=_DEFAULT_WORKERS,
                   help=f"processes for the single runs (default {_DEFAULT_WORKERS}, at most the {cpu_count()} CPUs)")
    m.add_argument("--force", action="store_true", help="overwrite the stored file")
    m.add_argument("--predictive", action="store_true", help="the preview and MPC controllers (issue 13) instead")
    m.set_defaults(func=cmd_monte_carlo)
    return p


def _int_at_least(minimum: int, label: str = "", maximum: int | None = None) -> Callable[[str], int]:
    """An argparse type: an integer >= ``minimum`` (and <= ``maximum``; ``label`` names it in the message)."""
    span = f"from {minimum} to {maximum:,}" if maximum is not None else f">= {minimum}"

    def parse(text: str) -> int:
        try:
            value = int(text) if len(text) <= 40 else None
        except ValueError:
            value = None
        if value is None:
            raise argparse.ArgumentTypeError(f"{label}must be an integer {span}, got {cut(repr(text))}") from None
        if value < minimum or (maximum is not None and value > maximum):
            raise argparse.ArgumentTypeError(f"{label}must be an integer {span}, got {cut(value)}")
        return value

    return parse


_seed = _int_at_least(0, "seed ", MAX_SEED)            # a noise seed: the same limit everywhere (tpf.validate)
_positive_int = _int_at_least(1)
_repeats = _int_at_least(1, "repeats ", MAX_REPEATS)
_workers = _int_at_least(1, "workers ", cpu_count())    # at most the CPUs this process may use
_DEFAULT_WORKERS = min(2, cpu_count())


def _file_name(text: str) -> Path:
    """An argparse type: a file to write; a name ending in ``/`` names a directory and is refused."""
    if not text:
        raise argparse.ArgumentTypeError("'': not a file name")
    if text.endswith(("/", os.sep)):
        raise argparse.ArgumentTypeError(f"{text} ends with '/', so it names a directory: "
                                         "give a file name")
    return Path(text)


def _directory(text: str) -> Path:
    """An argparse type: a non-empty directory name (``Path("")`` would silently mean the working directory)."""
    if not text:
        raise argparse.ArgumentTypeError("an empty directory name ('') is not a directory")
    return Path(text)


def _on_term(signum, frame) -> None:
    raise Terminated()


def _say(text: str) -> None:
    """One line on stderr (if there is one)."""
    if sys.stderr is not None:
        try:
            print(one_line(text), file=sys.stderr, flush=True)
        except (OSError, ValueError):
            pass


def _quiet_stdout() -> None:
    """Point the closed stdout at /dev/null, so that the interpreter's final flush does not complain."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status (0, 2 for bad input, 130/143 for signals, 141 EPIPE)."""
    loaded()   # Ctrl-C is KeyboardInterrupt again from here, tracebacks Python's (see tpf._startup)
    for stream in (sys.stdout, sys.stderr):   # a non-UTF-8 path in a message never ends in UnicodeEncodeError
        if stream is not None and hasattr(stream, "reconfigure"):
            try:
                stream.reconfigure(errors="backslashreplace")
            except (OSError, ValueError):
                pass
    old_term = signal.getsignal(signal.SIGTERM)
    main_thread = True
    try:
        signal.signal(signal.SIGTERM, _on_term)   # SIGTERM unwinds like Ctrl-C: clean-up runs, workers end
    except ValueError:   # not the main thread: signals stay as they are
        main_thread = False
    try:
        return _main(argv)
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, old_term)


def _main(argv: list[str] | None) -> int:
    parser = build_parser()
    caught: list = []
    try:
        if sys.stdout is None:
            raise UsageError("tpf: error: standard output is closed (>&-): the output would be lost; "
                             "nothing was done")
        with warnings.catch_warnings(record=True) as caught:   # the filters stay; what passes them is held
            args = parser.parse_args(argv)
            if getattr(args, "data", "unset") is None:
                args.data = data_dir()
            status = int(args.func(args) or 0)
            _flush_stdout()
        for w in caught:   # the command succeeded: show its warnings after all
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
        return status
    except UsageError as exc:
        _say(str(exc))
        return 2
    except TPFError as exc:
        _say(f"tpf: error: {exc}")
        return 2
    except BrokenPipeError:   # the reader went away (tpf ... | head): stop quietly, as SIGPIPE would
        _quiet_stdout()
        return 141
    except OSError as exc:  # unreadable or unwritable paths
        where = f"{exc.filename}: " if exc.filename is not None else ""
        _say(f"tpf: error: {where}{describe_os_error(exc)}")
        _quiet_stdout()
        return 2
    except MemoryError:
        _say("tpf: error: out of memory (a smaller request, or more memory, is needed)")
        return 2
    except Terminated:
        _say("tpf: terminated; nothing half-written was left")
        return 143
    except KeyboardInterrupt:
        _say("tpf: interrupted")
        return 130


def _flush_stdout() -> None:
    """Flush stdout now: a full disk or a failing device there is an error, not a silent loss at exit."""
    try:
        sys.stdout.flush()
    except BrokenPipeError:
        raise
    except OSError as exc:
        _quiet_stdout()
        raise FileAccessError(f"standard output: cannot write: {describe_os_error(exc)}") from None

"""The book's studies on the command line: ``python -m tpfbook COMMAND``.

Commands: ``sweep``, ``bounds``, ``monte-carlo``, ``faults``, ``bench``, ``reproducibility``, ``stored``. Each has the
options and the ``--json`` keys it had as ``python -m tpf COMMAND`` (a public contract: keys are added, never
renamed) and tpf's command-line handling (:func:`tpf.cli.run_cli`): bad input exits 2 with one line, no
traceback; targets are checked before any work and replaced only with ``--force``.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

from tpf.cli import (Parser, UsageError, add_command, dump, emit, file_name_arg, identify_directory, int_at_least,
                     progress_bar, run_cli)
from tpf.control.factory import predictive_angle_model
from tpf.progress import terminal_bar
from tpf.safeio import check_writable_target
from tpf.validate import MAX_REPEATS, check_workers, cpu_count

__all__ = ["main", "build_parser", "MAX_BOUND_INTERVALS", "MAX_BOUND_STEPS"]

PROG = "tpfbook"
repeats_arg = int_at_least(1, "repeats ", MAX_REPEATS)
workers_arg = int_at_least(1, "workers ", cpu_count())    # at most the CPUs this process may use
DEFAULT_WORKERS = min(2, cpu_count())

#: Largest optimal-control problem ``bounds`` sets up: input intervals per period, RK4 steps per period.
MAX_BOUND_INTERVALS = 20_000
MAX_BOUND_STEPS = 200_000


def cmd_faults(args) -> int:
    from .faults import run_suite

    ident = identify_directory(Path(args.data))
    report = run_suite(ident.thermal, ident.angle, predictive_angle=predictive_angle_model(ident))
    if args.json:
        emit(dump(report.to_json()))
        return 0
    emit("Fault-injection suite (virtual rig, simulated; interlock fitted)")
    emit(report.table())
    emit("all scenarios passed" if report.passed else "SOME SCENARIOS FAILED")
    return 0


def cmd_stored(args) -> int:
    from tpf import data_dir
    from .recompute import STUDIES
    from .stored import stored_path

    names = args.names or list(STUDIES)
    unknown = [n for n in names if n not in STUDIES]
    if unknown:
        raise UsageError(f"{PROG} stored: unknown study {unknown[0]!r} (one of: {', '.join(STUDIES)})")
    if args.list:
        for name in names:
            emit(f"{name}: {stored_path(name)}" + ("" if stored_path(name).is_file() else " (not made yet)"))
        return 0
    for name in names:
        check_writable_target(stored_path(name), force=args.force, make_parents=True)
    ident = identify_directory(data_dir())
    for name in names:
        emit(f"{name}: wrote {STUDIES[name](ident, args.force)}")
    return 0


def cmd_bench(args) -> int:
    from .bench import bench

    out = bench(repeats=args.repeats, batched=not args.no_batched, batched_repeats=args.batched_repeats)
    if args.json:
        emit(dump(out))
        return 0
    for key, value in out.items():
        if key == "controller_step_s":
            for name, st in value.items():
                emit(f"controller_step_s[{name}]: median {1e3 * st['median']:.3f} ms, p99 {1e3 * st['p99']:.3f} ms"
                     + ("" if st["real_time"] else " (NOT real time: p99 over half the sample)"))
            continue
        emit(f"{key}: {value:.4g}" if isinstance(value, float) else f"{key}: {value}")
    return 0


def cmd_sweep(args) -> int:
    from .sweep import BATCHED, EXTRA_FACTORIES, check_frequencies, sweep_report

    if args.frequencies is not None and not all(f > 0 for f in args.frequencies):
        raise UsageError(f"{PROG} sweep: --frequencies must all be > 0 Hz")
    if args.frequencies is not None:
        check_frequencies(args.frequencies, name="--frequencies")
    check_workers(args.workers, name="--workers")
    known = (*BATCHED, *EXTRA_FACTORIES)
    unknown = [n for n in args.controllers or () if n not in known]
    if unknown:
        raise UsageError(f"{PROG} sweep: unknown controller {unknown[0]!r} (one of: {', '.join(known)})")
    out = sweep_report(frequencies=args.frequencies, controllers=args.controllers, data_dir=args.data,
                       workers=args.workers, progress=progress_bar(args))
    if args.json:
        emit(dump(out))
        return 0
    names = list(out["rms_deg"])
    emit("Frequency sweep, RMS error [deg] (virtual rig, simulated)")
    emit(f"{'f [Hz]':>8s}" + "".join(f"{n:>20s}" for n in names))
    for i, f in enumerate(out["frequency_Hz"]):
        emit(f"{f:8.3f}" + "".join(f"{out['rms_deg'][n][i]:20.3f}" for n in names))
    cross = out.get("crossing_2deg_Hz", {})
    if cross:
        emit("passes 2 deg RMS at: " + ", ".join(f"{k} {v:.4f} Hz" if v == v and v is not None else f"{k} -"
                                                for k, v in cross.items()))
    return 0


def cmd_bounds(args) -> int:
    from .bounds import EXTRA_FREQUENCIES, SWEEP_FREQUENCIES, BoundSettings, compute_bounds, default_bounds_path
    from .sweep import check_frequencies

    output = Path(args.output) if args.output is not None else default_bounds_path()
    check_writable_target(output, force=args.force, make_parents=True)   # before minutes of solving
    freqs = args.frequencies if args.frequencies is not None else list(SWEEP_FREQUENCIES + EXTRA_FREQUENCIES)
    if not all(f > 0 for f in freqs):
        raise UsageError(f"{PROG} bounds: --frequencies must all be > 0 Hz")
    freqs = check_frequencies(freqs, name="--frequencies")
    settings = BoundSettings() if args.control_interval is None else BoundSettings(control_interval_s=args.control_interval)
    _check_bound_size(freqs, settings)
    bar = terminal_bar(not args.quiet)   # a bar on a terminal, else one line per solve (unless --quiet)
    lines = None if args.quiet or bar is not None else (lambda line: print(line, file=sys.stderr, flush=True))
    table = compute_bounds(freqs, settings=settings, antagonistic=not args.no_antagonistic, progress=lines, bar=bar)
    path = table.save(output, force=args.force)
    emit(f"wrote {path}: {len(table.frequency_Hz)} frequencies in {table.meta['total_time_s']} s")
    return 0


def _check_bound_size(freqs: list[float], settings) -> None:
    """Refuse, before CasADi builds it, a problem too large to solve (a tiny frequency or control interval)."""
    ci, h = settings.control_interval_s, settings.integration_step_s
    if not math.isfinite(ci):
        raise UsageError(f"{PROG} bounds: --control-interval must be finite, got {ci}")
    for f in freqs:
        intervals = max(1.0, (1.0 / f) / ci)
        steps = intervals * max(1.0, ci / h)
        if not (intervals <= MAX_BOUND_INTERVALS and steps <= MAX_BOUND_STEPS):
            raise UsageError(f"{PROG} bounds: at {f:g} Hz with --control-interval {ci:g} s the problem has "
                             f"{intervals:.3g} input intervals and {steps:.3g} integration steps per period, more "
                             f"than the limits of {MAX_BOUND_INTERVALS:,} and {MAX_BOUND_STEPS:,} (raise the "
                             "frequency or the control interval)")


def cmd_monte_carlo(args) -> int:
    from .montecarlo import (MC_EXTRAS_PATH, MC_PREDICTIVE_COMMAND, MC_PREDICTIVE_PATH, extras_monte_carlo,
                             predictive_monte_carlo, save_monte_carlo)

    output = args.output if args.output is not None else (MC_PREDICTIVE_PATH if args.predictive else MC_EXTRAS_PATH)
    check_writable_target(output, force=args.force, make_parents=True)   # before minutes of runs
    check_workers(args.workers, name="--workers")
    ident = identify_directory(Path(args.data))
    study_of = predictive_monte_carlo if args.predictive else extras_monte_carlo
    study = study_of(ident.thermal, ident.angle, data_dir=Path(args.data), workers=args.workers,
                     progress=terminal_bar())
    path = (save_monte_carlo(study, output, force=args.force, command=MC_PREDICTIVE_COMMAND) if args.predictive
            else save_monte_carlo(study, output, force=args.force))
    emit(f"wrote {path} ({study.n_rigs} rigs, {study.wall_s:.0f} s)")
    return 0


def cmd_reproducibility(args) -> int:
    from .reproducibility import DEFAULT_PATH, write_measurement

    output = args.output if args.output is not None else DEFAULT_PATH
    check_writable_target(output, force=args.force, make_parents=True)   # before minutes of work
    emit(f"wrote {write_measurement(output, force=args.force)}")
    return 0


def build_parser() -> Parser:
    """The ``python -m tpfbook`` parser: one subcommand per study."""
    p = Parser(prog=PROG, description="The tpf book's studies (python -m tpfbook COMMAND). All data are simulated.")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser, required=True)
    workers_help = f"processes to share the runs (default {DEFAULT_WORKERS}, at most the {cpu_count()} CPUs)"

    w = add_command(sub, "sweep", cmd_sweep, "frequency sweep: RMS, phase lag and bound for every controller",
                    data=True)
    w.add_argument("--frequencies", type=float, nargs="+", default=None, help="frequencies [Hz] (default 15, 0.01..0.15)")
    w.add_argument("--workers", type=workers_arg, default=DEFAULT_WORKERS, help=workers_help)
    w.add_argument("--controllers", nargs="+", default=None, metavar="NAME",
                   help="controllers to run (default all: feedback, proposed, kalman, antagonistic, preview, mpc)")

    o = add_command(sub, "bounds", cmd_bounds, "recompute the achievable limit of the sweep (CasADi + IPOPT, minutes)",
                    force="overwrite an existing table", json_=False)
    o.add_argument("--output", type=file_name_arg, default=None, help="where to write the table (default: the stored one)")
    o.add_argument("--frequencies", type=float, nargs="+", default=None,
                   help="frequencies [Hz] to solve (default: the sweep's and the extra ones)")
    o.add_argument("--no-antagonistic", action="store_true", help="skip the antagonistic bound")
    o.add_argument("--control-interval", type=float, default=None, help="seconds between input changes")
    o.add_argument("--quiet", action="store_true", help="print neither progress nor a line per solve")

    m = add_command(sub, "monte-carlo", cmd_monte_carlo, "recompute the stored Monte Carlo of the single-run "
                    "controllers (minutes)", data=True, force="overwrite the stored file", json_=False)
    m.add_argument("--output", type=file_name_arg, default=None, help="where to write it (default: the stored file)")
    m.add_argument("--workers", type=workers_arg, default=DEFAULT_WORKERS, help=workers_help)
    m.add_argument("--predictive", action="store_true", help="the preview and MPC controllers instead")

    add_command(sub, "faults", cmd_faults, "run the controllers through the fault-injection scenarios", data=True)

    b = add_command(sub, "bench", cmd_bench, "median wall times: a 100 s closed-loop run, a batch, import tpf")
    b.add_argument("--repeats", type=repeats_arg, default=9,
                   help=f"timed repeats of the single run (default 9, at most {MAX_REPEATS})")
    b.add_argument("--batched-repeats", type=repeats_arg, default=3,
                   help=f"repeats of the batched benchmark (1,000 runs of 100 s each; default 3, at most {MAX_REPEATS})")
    b.add_argument("--no-batched", action="store_true", help="skip the batched benchmark")

    s = add_command(sub, "stored", cmd_stored, "recompute the book's stored studies (all, or the NAMEs; minutes)",
                    force="replace the stored files", json_=False)
    s.add_argument("names", nargs="*", metavar="NAME", help="stored studies to recompute (default: all)")
    s.add_argument("--list", action="store_true", help="list the stored studies and their files, compute nothing")

    r = add_command(sub, "reproducibility", cmd_reproducibility, "recompute the stored reproducibility measurement "
                    "of the appendix (minutes)", force="replace an existing file", json_=False)
    r.add_argument("--output", type=file_name_arg, default=None, help="where to write it (default: the stored file)")
    return p


def main(argv: list[str] | None = None) -> int:
    """Run ``python -m tpfbook``; returns the exit status (0, 2 bad input, 130/143 signals, 141 closed pipe)."""
    return run_cli(build_parser(), argv)

"""``python -m tpf``: ``generate-data``, ``identify``, ``reproduce`` (Table III), ``track``; :func:`run_cli` also runs
the book's. Text, or with ``--json`` one JSON object (keys a stable contract). Bad input: exit 2, one line; targets
written atomically, replaced only with ``--force``. Ctrl-C 130, SIGTERM 143, a closed pipe 141."""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import warnings
from contextlib import suppress
from pathlib import Path
from typing import Any

import numpy as np

from . import paper
from .control.factory import CONTROLLERS
from .data import data_dir, read_directory
from ._startup import loaded
from .errors import FileAccessError, TPFError, cut, one_line
from .safeio import Terminated, check_writable_target, describe_os_error
from .validate import MAX_SEED, check_run_request, check_seed
from ._version import __version__
from .progress import open_bar, terminal_bar

__all__ = ["main", "build_parser", "run_cli", "Parser", "UsageError", "emit", "dump", "progress_bar",
           "identify_directory", "add_command", "int_at_least", "seed_arg", "file_name_arg", "JSON_HELP", "DATA_HELP"]

JSON_HELP = "print one JSON object instead of text (its keys are a stable contract)"
DATA_HELP = "identification directory (default: the shipped data, or $TPF_DATA_DIR)"


class UsageError(Exception):
    """Bad command-line usage (exit status 2, one line)."""


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one :class:`UsageError` line (quoted arguments cut)."""

    def error(self, message: str) -> None:
        raise UsageError(f"{self.prog}: {cut(message, 200)}")


def dump(obj: Any) -> str:
    """``obj`` as indented JSON, non-finite floats as ``null``."""
    return json.dumps(json.loads(json.dumps(obj), parse_constant=lambda _: None), indent=2)


def emit(*values: Any) -> None:
    """``print`` to stdout; a failure there (a full disk, a failing device) names standard output."""
    _stdout(print, *values)


def _stdout(write, *values: Any) -> None:
    try:
        write(*values)
    except BrokenPipeError:
        raise
    except OSError as exc:   # a full disk or a failing device: an error, not a silent loss at exit
        _quiet_stdout()
        raise FileAccessError(f"standard output: cannot write: {describe_os_error(exc)}") from None


def progress_bar(args):
    """A progress-bar factory for a long command: on a terminal only, and never with ``--json``."""
    return terminal_bar(enabled=not args.json)


def identify_directory(directory: Path, method: str = "output_error"):
    """:func:`tpf.identify` on ``directory``, read and validated first (bad input fails before SciPy loads)."""
    data = read_directory(directory)
    from .identify import identify   # after the check, so that bad input fails before SciPy is imported
    return identify(data, method=method)


def cmd_generate_data(args) -> int:
    from .experiments import generate_identification_data
    files = generate_identification_data(args.directory, seed=args.seed, force=args.force)
    emit(dump({"directory": str(args.directory), "seed": args.seed, "files": [p.name for p in files]}) if args.json
         else f"wrote {len(files)} files to {args.directory} (seed {args.seed}; simulated data from the virtual rig)")
    return 0


def cmd_identify(args) -> int:
    from .uncertainty import identify_report
    result = identify_directory(Path(args.directory), args.method)
    out = identify_report(result)
    if args.json:
        emit(dump(out))
        return 0
    th, an, fit = result.thermal, result.angle, result.fit
    emit(f"identified from {args.directory} ({len(result.trials)} trials, {result.method} fit)")
    emit("eq. (7):  " + "  ".join(f"b{i}={getattr(th, f'b{i}'):.6g}" for i in range(1, 6)))
    emit(f"eq. (1):  c={an.c:.4g} N m/K  b={an.b:.4g} N m s/rad  k_s={an.k_s:.4g} N m/rad (scale fixed by k_s)")
    emit(f"          c/k_s = {math.degrees(an.gain_rad_per_K):.4f} deg/K, b/k_s = {an.time_constant_s:.3f} s")
    emit(f"fit:      temperature RMSE {fit.temperature_rmse_K:.3f} K, angle RMSE {fit.angle_rmse_deg:.3f} deg")
    if result.angle_softening is not None and result.fit_softening is not None:
        sa = result.angle_softening
        emit(f"eq. (1) with a softening spring (the predictive controllers' model): softening "
              f"{sa.softening_per_K:.4g} 1/K, c/k_s = {math.degrees(sa.gain_rad_per_K):.4f} deg/K at rest, "
              f"b/k_s = {sa.time_constant_s:.3f} s; angle RMSE {result.fit_softening.angle_rmse_deg:.3f} deg")
    se = out["std_error"]
    emit("std err:  " + "  ".join(f"b{i}={se[f'b{i}']:.2g}" for i in range(1, 6))
          + f"  c/k_s={math.degrees(se['c_over_k_s']):.2g} deg/K  b/k_s={se['b_over_k_s']:.2g} s "
          f"({out['std_error_method']}; 95 % interval +/- {out['t_critical_95']:.2f} std err)")
    emit("leave one voltage out (fit on the others):  "
          + "  ".join(f"{v} V: {q['temperature_rmse_K']:.3f} K / {q['angle_rmse_deg']:.3f} deg"
                      for v, q in out["leave_one_voltage_out"].items()))
    return 0


class _Runner:
    """Identifies once, then runs controllers (every model, and the Kalman design, from ``data``)."""

    def __init__(self, data: Path) -> None:
        self.ident = identify_directory(data)

    def track(self, kind: str, frequency: float, seed: int, periods: int = 3):
        from .loop import SCORED_PERIODS, tracking_run
        return tracking_run(kind, frequency, self.ident, seed=seed, periods=periods,
                            scored_periods=min(SCORED_PERIODS, periods))   # a short run is scored over all of it


#: Noise seeds after ``--seed`` on which ``reproduce`` scores the Kalman band too (its spread beside the one seed).
COVERAGE_SEED_COUNT = 10


def _band(design, runs, bridge, v_rest: float) -> np.ndarray:
    """Per scored sample: is the true rise inside a fresh two-node filter's +/- 2 sigma, fed the run's readings?"""
    from .control.kalman import make_estimator, replay
    inside = []
    for r in runs:
        v_e = np.concatenate(([v_rest], r.v_in_V[:-1]))
        v_out = bridge.gain * v_e * (bridge.R2_ohm / (r.R_ohm + bridge.R2_ohm) - 0.5)
        tr = replay(make_estimator(design, "ekf", r.time_s[1] - r.time_s[0], record=False), v_out, v_e)
        w = r.scored_mask()
        inside.append(np.abs(tr.estimate_K[w] - r.dT_true_K[w]) <= 2.0 * tr.sigma_K[w])
    return np.concatenate(inside)


def _pooled_rms(runs) -> float:
    return float(np.sqrt(np.mean(np.concatenate([(r.dT_est_K - r.dT_true_K)[r.scored_mask()] for r in runs]) ** 2)))


def cmd_reproduce(args) -> int:
    from .control.kalman import design_kalman
    from .params import RigParams
    kinds = ("feedback", "proposed", "kalman")
    bar = open_bar(progress_bar(args), 2 + len(paper.TABLE_III_FREQUENCIES_HZ) * len(kinds), "reproduce", unit="step")
    bar.set_postfix_str("identification")
    runner = _Runner(Path(args.data))
    bar.update(1)
    rms: dict[str, dict[str, float]] = {f: {} for f in paper.TABLE_III_FREQUENCIES_HZ}
    runs: dict[str, list] = {"proposed": [], "kalman": []}
    for f in paper.TABLE_III_FREQUENCIES_HZ:
        for kind in kinds:
            bar.set_postfix_str(f"{kind} at {f} Hz")
            res = runner.track(kind, float(f), args.seed)
            bar.update(1)
            rms[f][kind] = res.rms()
            runs.get(kind, []).append(res)
    ident, design = runner.ident, design_kalman(runner.ident)
    out = {"rms_deg": rms, "paper_rms_deg": paper.TABLE_III_RMS_DEG, "parameters": ident.to_json(),
           "estimation_rms_K": {"model": _pooled_rms(runs["proposed"]), "kalman": _pooled_rms(runs["kalman"])}}
    rig_info = read_directory(Path(args.data)).rig
    out["kalman_2sigma_coverage"] = float(np.mean(_band(design, runs["kalman"], rig_info.bridge, rig_info.v_min_V)))
    bar.set_postfix_str(f"Kalman band on {COVERAGE_SEED_COUNT} more seeds")
    seeds = tuple(range(args.seed + 1, args.seed + 1 + COVERAGE_SEED_COUNT))
    bridge = RigParams().bridge   # the runs' rig: a fresh virtual one per seed, as in every run above
    cover = [float(np.mean(_band(design, [runner.track("kalman", float(f), s)], bridge, design.v_rest_V)))
             for f in paper.TABLE_III_FREQUENCIES_HZ for s in seeds]
    bar.update(1)
    bar.close()
    out["kalman_2sigma_coverage_seeds"] = {"mean": float(np.mean(cover)), "min": float(np.min(cover)),
                                           "n": len(cover), "seeds": list(seeds)}
    if args.json:
        emit(dump(out))
        return 0
    emit("Table III, RMS error [deg] (virtual rig, simulated; paper in brackets)")
    emit(f"{'':18s}{'f = 0.03 Hz':>20s}{'f = 0.06 Hz':>20s}")
    for kind in kinds:
        # two decimals: what is reproducible on every machine (the book's reproducibility appendix)
        table = paper.TABLE_III_RMS_DEG
        cells = [f"{rms[f][kind]:.2f}" + (f" ({table[f][kind]:.3f})" if kind in table[f] else "")
                 for f in paper.TABLE_III_FREQUENCIES_HZ]
        emit(f"{kind:18s}{cells[0]:>20s}{cells[1]:>20s}")
    e = out["estimation_rms_K"]
    emit(f"temperature estimation RMS over these runs: eq. (7) {e['model']:.2f} K, Kalman filter {e['kalman']:.2f} K")
    sp = out["kalman_2sigma_coverage_seeds"]
    emit(f"Kalman filter: {100 * out['kalman_2sigma_coverage']:.0f} % of scored samples inside its +/- 2 sigma band "
         f"(seeds {seeds[0]}-{seeds[-1]}: mean {100 * sp['mean']:.0f} %, lowest {100 * sp['min']:.0f} %)")
    return 0


def cmd_track(args) -> int:
    if args.controller not in CONTROLLERS:
        raise UsageError(f"tpf track: unknown controller {args.controller!r} (choose from {', '.join(CONTROLLERS)})")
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
    emit(dump(out) if args.json else f"{args.controller} at {args.frequency:g} Hz: RMS {out['rms_deg']:.3f} deg, "
          f"max fibre {out['max_fibre_temperature_C']:.1f} degC, at V_max {100 * out['saturated_fraction']:.1f} % of the time"
          + (f"; recording in {args.rrd}" if args.rrd else ""))
    return 0


def add_command(sub, name: str, func, help: str, data: bool = False, force: str | None = None,
                json_: bool = True) -> argparse.ArgumentParser:
    """A subcommand ``name`` running ``func(args)``, with ``--data``, ``--force`` (its help) and ``--json``."""
    c = sub.add_parser(name, help=help)
    c.set_defaults(func=func)
    if data:
        c.add_argument("--data", type=Path, default=None, help=DATA_HELP)
    if force:
        c.add_argument("--force", action="store_true", help=force)
    if json_:
        c.add_argument("--json", action="store_true", help=JSON_HELP)
    return c


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="tpf", description="Twisted polymeric fibre actuator: models, virtual rig, controllers "
                                       "(a reproduction of Hayashi et al., IEEE RA-L 2019). All data are simulated. "
                                       "The book's studies: python -m tpfbook.")
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser, required=True)

    g = add_command(sub, "generate-data", cmd_generate_data, "record the Table I step trials on the virtual rig",
                force="overwrite existing files")
    g.add_argument("directory", type=lambda text: file_name_arg(text, directory=True), help="directory to write the trials into (created if missing)")
    g.add_argument("--seed", type=seed_arg, default=0, help="noise seed of the virtual rig (default 0)")
    i = add_command(sub, "identify", cmd_identify, "fit eq. (7) and eq. (1) to a directory of step trials")
    i.add_argument("directory", type=Path, help="directory of step trials (as written by generate-data)")
    i.add_argument("--method", choices=("output_error", "equation_error"), default="output_error",
                   help="output_error: eq. (7) run recursively, fitted to the measured rise (default, the paper's); "
                        "equation_error: linear least squares of one-step predictions")
    r = add_command(sub, "reproduce", cmd_reproduce, "identify, then run both controllers at 0.03 and 0.06 Hz (Table III)",
                data=True)
    r.add_argument("--seed", type=seed_arg, default=1, help="noise seed of the tracking runs")
    t = add_command(sub, "track", cmd_track, "one tracking run on the virtual rig", data=True,
                force="overwrite an existing --rrd file")
    t.add_argument("--frequency", type=float, required=True, help="trajectory frequency [Hz]")
    t.add_argument("--controller", required=True, help="feedback, proposed, kalman, antagonistic, preview or mpc")
    t.add_argument("--seed", type=seed_arg, default=1, help="noise seed of the run (default 1)")
    t.add_argument("--periods", type=int_at_least(1), default=3, help="periods of the trajectory to run (default 3)")
    t.add_argument("--rrd", type=file_name_arg, default=None, help="write a rerun recording of the run")
    return p


def int_at_least(minimum: int, label: str = "", maximum: int | None = None):
    """An argparse type: an integer >= ``minimum`` (and <= ``maximum``; ``label`` names it in the message)."""
    span = f"from {minimum} to {maximum:,}" if maximum is not None else f">= {minimum}"

    def parse(text: str) -> int:
        try:
            value = int(text) if len(text) <= 40 else None
        except ValueError:
            value = None
        if value is None or value < minimum or (maximum is not None and value > maximum):
            got = cut(repr(text)) if value is None else cut(value)
            raise argparse.ArgumentTypeError(f"{label}must be an integer {span}, got {got}") from None
        return value

    return parse


seed_arg = int_at_least(0, "seed ", MAX_SEED)            # a noise seed: the same limit everywhere (tpf.validate)


def file_name_arg(text: str, directory: bool = False) -> Path:
    """An argparse type: a file to write (a name ending in ``/`` is refused), or a non-empty ``directory`` name."""
    if not text:   # Path("") would silently mean the working directory
        raise argparse.ArgumentTypeError("an empty directory name ('') is not a directory" if directory
                                         else "'': not a file name")
    if text.endswith(("/", os.sep)) and not directory:
        raise argparse.ArgumentTypeError(f"{text} ends with '/', so it names a directory: give a file name")
    return Path(text)


def _say(text: str, status: int = 2) -> int:
    """One line on stderr (if there is one); returns ``status``."""
    with suppress(OSError, ValueError):
        if sys.stderr is not None:
            print(one_line(text), file=sys.stderr, flush=True)
    return status


def _terminated(signum, frame) -> None:
    raise Terminated()


def _quiet_stdout() -> None:
    """Point the closed stdout at /dev/null, so that the interpreter's final flush does not complain."""
    with suppress(OSError, ValueError, AttributeError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)


def main(argv: list[str] | None = None) -> int:
    """Run ``python -m tpf``; returns the exit status (0, 2 bad input, 130/143 signals, 141 closed pipe)."""
    return run_cli(build_parser(), argv)


def run_cli(parser: argparse.ArgumentParser, argv: list[str] | None = None) -> int:
    """Parse ``argv`` with ``parser``, run ``args.func(args)``; bad input: one line, status 2."""
    loaded()   # Ctrl-C is KeyboardInterrupt again from here, tracebacks Python's (see tpf._startup)
    for stream in (sys.stdout, sys.stderr):   # a non-UTF-8 path in a message never ends in UnicodeEncodeError
        with suppress(AttributeError, OSError, ValueError):
            stream.reconfigure(errors="backslashreplace")
    try:   # SIGTERM unwinds like Ctrl-C: clean-up runs, workers end
        old_term = signal.signal(signal.SIGTERM, _terminated)
    except ValueError:   # not the main thread: signals stay as they are
        return _run(parser, argv)
    try:
        return _run(parser, argv)
    finally:
        signal.signal(signal.SIGTERM, old_term)


def _run(parser: argparse.ArgumentParser, argv: list[str] | None) -> int:
    prog, caught = parser.prog, []
    try:
        if sys.stdout is None:
            raise UsageError(f"{prog}: error: standard output is closed (>&-): the output would be lost; nothing was done")
        with warnings.catch_warnings(record=True) as caught:   # the filters stay; what passes them is held
            args = parser.parse_args(argv)
            if getattr(args, "data", "unset") is None:
                args.data = data_dir()
            status = int(args.func(args) or 0)
            _stdout(sys.stdout.flush)
        for w in caught:   # the command succeeded: show its warnings after all
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
        return status
    except (UsageError, TPFError) as exc:
        return _say(str(exc) if isinstance(exc, UsageError) else f"{prog}: error: {exc}", 2)
    except BrokenPipeError:   # the reader went away (tpf ... | head): stop quietly, as SIGPIPE would
        _quiet_stdout()
        return 141
    except OSError as exc:  # unreadable or unwritable paths
        where = f"{exc.filename}: " if exc.filename is not None else ""
        _quiet_stdout()
        return _say(f"{prog}: error: {where}{describe_os_error(exc)}", 2)
    except MemoryError:
        return _say(f"{prog}: error: out of memory (a smaller request, or more memory, is needed)", 2)
    except Terminated:
        return _say(f"{prog}: terminated; nothing half-written was left", 143)
    except KeyboardInterrupt:
        return _say(f"{prog}: interrupted", 130)


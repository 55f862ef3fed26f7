"""Execute the book's chapters in parallel into Jupyter Book's jupyter-cache.

``make book`` runs this before ``jupyter-book build``: every chapter of ``book/_toc.yml``
whose code is not in the cache yet is executed, ``--jobs`` at a time (each in its own
process and kernel), the longest first, exactly as myst-nb's ``execute_notebooks: cache``
would execute it (nbclient through jupyter-cache's ``single_nb_execution``, in ``book/``,
with the timeout and ``allow_errors`` of ``book/_config.yml``), and stored in the cache
under the hash myst-nb looks up. The build then finds every chapter cached and only
renders it, and a cell writing to stderr still fails the build (myst-nb checks the cached
outputs as it renders them, ``stderr_output: warn`` with ``-W``).

A cell error stops this script with exit status 1 and the chapter's traceback, so that a
broken chapter fails ``make book`` before anything is built. The cached notebooks hold
only outputs (the files in ``book/`` are not written).

Usage: ``python tools/execute_chapters.py BOOK_DIR [--jobs N] [--cache DIR]``;
``--print-order`` only prints the book's ``*.ipynb`` longest first (the order ``make nbval``
hands them to pytest-xdist, so that the longest chapters start first).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import multiprocessing
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import yaml
from jupyter_cache import get_cache
from jupyter_cache.base import CacheBundleIn
from jupyter_cache.cache.db import NbProjectRecord
from jupyter_cache.executors.utils import single_nb_execution


@dataclass(frozen=True)
class Outcome:
    """One chapter's execution: its path, wall time in seconds, traceback if it failed."""

    path: str
    seconds: float
    error: str | None


def toc_notebooks(book: Path) -> list[Path]:
    """The ``.ipynb`` files that ``_toc.yml`` lists (root and chapters), in its order."""
    toc = yaml.safe_load((book / "_toc.yml").read_text())
    names = [toc["root"]] + [entry["file"] for entry in toc.get("chapters", [])]
    return [book / f"{name}.ipynb" for name in names if (book / f"{name}.ipynb").is_file()]


def execute_config(book: Path) -> tuple[int, bool]:
    """The per-cell timeout and ``allow_errors`` of ``_config.yml``'s ``execute`` section."""
    execute = yaml.safe_load((book / "_config.yml").read_text()).get("execute", {})
    mode = execute.get("execute_notebooks", "auto")
    if mode != "cache":
        sys.exit(f"execute_chapters: {book / '_config.yml'} has execute_notebooks: {mode}, "
                 "not cache: the build would not read the cache")
    return int(execute.get("timeout", 30)), bool(execute.get("allow_errors", False))


def recorded_seconds(path: Path) -> float:
    """The chapter's last execution time, from the cell timings its outputs were saved with.

    Used only to start the longest chapters first; 0 when the file holds no timings.
    """
    total = 0.0
    for cell in json.loads(path.read_text()).get("cells", []):
        stamps = cell.get("metadata", {}).get("execution", {})
        try:
            start = datetime.fromisoformat(stamps["iopub.execute_input"].replace("Z", "+00:00"))
            end = datetime.fromisoformat(stamps["shell.execute_reply"].replace("Z", "+00:00"))
        except (KeyError, ValueError):
            continue
        total += max((end - start).total_seconds(), 0.0)
    return total


def execute_one(cache_path: str, uri: str, timeout: int, allow_errors: bool) -> Outcome:
    """Execute one project notebook in its own folder and cache it (myst-nb's way)."""
    cache = get_cache(cache_path)
    project = cache.get_project_notebook(uri)
    NbProjectRecord.remove_tracebacks([project.pk], cache.db)
    notebook = project.nb
    result = single_nb_execution(notebook, cwd=str(Path(uri).parent), timeout=timeout,
                                 allow_errors=allow_errors, meta_override=True)
    if result.err is not None:
        NbProjectRecord.set_traceback(uri, result.exc_string, cache.db)
        return Outcome(uri, result.time, result.exc_string)
    cache.cache_notebook_bundle(CacheBundleIn(result.nb, uri, data={"execution_seconds": result.time}),
                                check_validity=False, overwrite=True)
    return Outcome(uri, result.time, None)


def uncached(cache_path: str, notebooks: list[Path]) -> list[Path]:
    """The notebooks whose code has no executed copy in the cache."""
    cache = get_cache(cache_path)
    missing = []
    for path in notebooks:
        cache.add_nb_to_project(str(path))
        if cache.get_cached_project_nb(str(path)) is None:
            missing.append(path)
    return missing


def run(book: Path, cache_path: str, jobs: int) -> int:
    """Execute the uncached chapters, ``jobs`` at a time; 0 if all succeeded, else 1."""
    timeout, allow_errors = execute_config(book)
    todo = sorted(uncached(cache_path, toc_notebooks(book)), key=recorded_seconds, reverse=True)
    if not todo:
        print("execute_chapters: every chapter is cached")
        return 0
    print(f"execute_chapters: executing {len(todo)} chapter(s), {jobs} at a time", flush=True)
    start = time.perf_counter()
    failed: list[Outcome] = []
    # spawn: a worker opens the cache's database itself (no connection inherited by fork)
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=jobs, mp_context=context) as pool:
        pending = {pool.submit(execute_one, cache_path, str(p), timeout, allow_errors) for p in todo}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                outcome = future.result()
                status = "FAILED" if outcome.error else "executed"
                print(f"  {status} {Path(outcome.path).name} in {outcome.seconds:.0f} s", flush=True)
                if outcome.error:
                    failed.append(outcome)
            if failed:   # stop: the chapters running now finish, the others are not started
                for future in pending:
                    future.cancel()
    print(f"execute_chapters: {len(todo)} chapter(s) in {time.perf_counter() - start:.0f} s wall")
    for outcome in failed:
        print(f"\n{Path(outcome.path).name} failed:\n{outcome.error}", file=sys.stderr)
    return 1 if failed else 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("book", type=Path, help="the book's folder (with _toc.yml and _config.yml)")
    parser.add_argument("--jobs", type=int, default=2, help="chapters executed at a time (default 2)")
    parser.add_argument("--cache", help="the jupyter-cache folder (default BOOK/_build/.jupyter_cache)")
    parser.add_argument("--print-order", action="store_true",
                        help="print the folder's *.ipynb names, longest recorded execution first, and exit")
    args = parser.parse_args(argv)
    book = args.book.resolve()
    if args.print_order:
        print("\n".join(p.name for p in sorted(book.glob("*.ipynb"), key=recorded_seconds, reverse=True)))
        return 0
    cache_path = str(Path(args.cache).resolve() if args.cache else book / "_build" / ".jupyter_cache")
    return run(book, cache_path, max(args.jobs, 1))


if __name__ == "__main__":
    sys.exit(main())

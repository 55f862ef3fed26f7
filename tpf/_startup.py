"""Quiet Ctrl-C while the command line is still loading.

``python -m tpf`` first imports the package (NumPy, SciPy, Numba: about a
second) and only then reaches :func:`tpf.cli.main`, which reports an interrupt
in one line. :func:`quiet_interrupts` (called first thing by ``tpf/__init__.py``
when it is imported to run the command line, and only then) makes a Ctrl-C in
that second print the same line and exit 130 instead of a traceback;
:func:`restore_interrupts` (called by ``main``) hands SIGINT back to Python.
A library import never changes any signal.
"""

from __future__ import annotations

import os
import signal
import sys

__all__ = ["started_as_command", "quiet_interrupts", "restore_interrupts"]


def started_as_command() -> bool:
    """Whether this import is ``python -m tpf`` (``argv[0]`` is ``-m`` while the module is located)."""
    return sys.argv[:1] == ["-m"]


def _interrupted(signum, frame) -> None:  # pragma: no cover - runs in a subprocess
    try:
        os.write(2, b"tpf: interrupted\n")
    finally:
        os._exit(130)


def quiet_interrupts() -> None:
    """Until :func:`restore_interrupts`: SIGINT prints ``tpf: interrupted`` and exits 130 (if not ignored)."""
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, _interrupted)


def restore_interrupts() -> None:
    """Python's own SIGINT handler again (``KeyboardInterrupt``), if :func:`quiet_interrupts` replaced it."""
    if signal.getsignal(signal.SIGINT) is _interrupted:
        signal.signal(signal.SIGINT, signal.default_int_handler)

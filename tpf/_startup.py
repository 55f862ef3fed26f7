"""``python -m tpf``'s first second: until :func:`loaded`, Ctrl-C prints ``tpf: interrupted`` (exit 130), an
exception while importing one line (exit 2), and a removed working directory is refused."""

from __future__ import annotations

import os
import signal
import sys

__all__ = ["started_as_command", "loading", "loaded"]

_saved_hook = None


def started_as_command() -> bool:
    """Whether this import is ``python -m tpf`` (``argv[0]`` is ``-m`` while the module is located)."""
    return sys.argv[:1] == ["-m"]


def _say_and_exit(text: str, status: int) -> None:  # pragma: no cover - runs in a subprocess
    try:
        os.write(2, text.encode("utf-8", "backslashreplace") + b"\n")
    finally:
        os._exit(status)


def _interrupted(signum, frame) -> None:  # pragma: no cover - runs in a subprocess
    _say_and_exit("tpf: interrupted", 130)


def _failed(exc_type, exc, tb) -> None:  # pragma: no cover - runs in a subprocess
    if issubclass(exc_type, KeyboardInterrupt):
        _say_and_exit("tpf: interrupted", 130)
    text = " ".join(str(exc).split())
    text = text if len(text) <= 200 else text[:200] + "..."
    _say_and_exit(f"tpf: error: cannot start: {exc_type.__name__}: {text} (python -c 'import tpf' shows where)", 2)


def loading() -> None:
    """Until :func:`loaded`: Ctrl-C and failures while importing end in one line."""
    global _saved_hook
    try:
        os.getcwd()
    except OSError:
        _say_and_exit("tpf: error: the working directory no longer exists (it was removed): change to an "
                      "existing directory", 2)
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, _interrupted)
    _saved_hook = sys.excepthook
    sys.excepthook = _failed


def loaded() -> None:
    """Python's own SIGINT handler and excepthook again, if :func:`loading` replaced them."""
    global _saved_hook
    if signal.getsignal(signal.SIGINT) is _interrupted:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if sys.excepthook is _failed and _saved_hook is not None:
        sys.excepthook = _saved_hook
    _saved_hook = None

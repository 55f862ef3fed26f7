"""Progress of long computations: a ``progress`` argument (:data:`ProgressLike`) is ``None``/``False`` (silent),
``True`` (a ``tqdm.auto`` bar on stderr) or a factory ``progress(total=N, desc="...")`` returning a :class:`Bar`."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import Any, Protocol, TextIO

__all__ = ["Bar", "ProgressLike", "open_bar", "terminal_bar"]


class Bar(Protocol):
    """What a progress bar must do (a subset of ``tqdm.tqdm``)."""

    def update(self, n: int = 1) -> Any: ...

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> Any: ...

    def close(self) -> Any: ...


#: ``None``/``False`` (silent), ``True`` (tqdm on stderr) or a factory ``(total=, desc=) -> Bar``.
ProgressLike = bool | Callable[..., Bar] | None


class _Silent:
    """A bar that shows nothing."""

    def update(self, n: int = 1) -> None: ...

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None: ...

    def close(self) -> None: ...


def open_bar(progress: ProgressLike, total: int, desc: str, **options: Any) -> Bar:
    """A bar for ``total`` steps as ``progress`` asks; ``options`` (``unit="run"``) go to tqdm, and to a factory
    that takes them."""
    if progress is None or progress is False:
        return _Silent()
    if progress is True:
        from tqdm.auto import tqdm

        return tqdm(total=total, desc=desc, file=sys.stderr, **options)
    try:
        return progress(total=total, desc=desc, **options)
    except TypeError:  # a factory that takes only total and desc
        return progress(total=total, desc=desc)


def terminal_bar(enabled: bool = True, stream: TextIO | None = None) -> Callable[..., Bar] | None:
    """tqdm on ``stream`` (default stderr) if ``enabled`` and ``stream`` is a terminal, else ``None``."""
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    if not enabled or isatty is None or not isatty():
        return None
    from tqdm import tqdm

    return functools.partial(tqdm, file=stream, mininterval=0.5, dynamic_ncols=True)

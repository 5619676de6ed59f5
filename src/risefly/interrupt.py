"""A Ctrl-C that cannot be lost.

Python turns SIGINT into a ``KeyboardInterrupt`` raised wherever the main thread happens to be. When
that is inside a finaliser (``__del__``, a weakref callback: numba and llvmlite run thousands of them
while they compile, which is when a cold first run spends its first minutes), Python prints
"Exception ignored in ..." and goes on: the interrupt is gone. :func:`catching` installs a handler
that also *records* the request, and long-running loops call :func:`check` at their safe points
(after each simulation, between studies), so a swallowed interrupt still stops the run there.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

_requested = False


def _on_sigint(signum: int, frame: object) -> None:
    global _requested
    _requested = True
    raise KeyboardInterrupt


def requested() -> bool:
    """Whether a SIGINT arrived since :func:`catching` was entered."""
    return _requested


def check() -> None:
    """Raise ``KeyboardInterrupt`` if a SIGINT arrived, even one whose exception was swallowed."""
    if _requested:
        raise KeyboardInterrupt


@contextmanager
def catching() -> Iterator[None]:
    """Record every SIGINT for :func:`check` while the block runs (main thread only; elsewhere a no-op).

    A process started with SIGINT ignored (``nohup``, a background job of a non-interactive shell)
    keeps ignoring it, as Python itself does at start-up.
    """
    global _requested
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _requested = False
    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        yield
        return
    old = signal.signal(signal.SIGINT, _on_sigint)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)

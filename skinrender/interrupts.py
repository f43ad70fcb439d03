"""Ctrl-C that is never lost.

Some libraries run Python code where an exception cannot propagate (destructors, callbacks: Python then prints
"Exception ignored in ..." and carries on), so a KeyboardInterrupt raised there is swallowed and the run would go on
to exit 0. :func:`install` makes SIGINT and SIGTERM both raise KeyboardInterrupt *and* set a flag that stays set;
long loops call :func:`raise_if_interrupted` between units of work (frames), and the command line checks
:func:`requested` when a command returns. :func:`deferred` holds an interrupt back while a few renames commit an
output, so that Ctrl-C never leaves half of a group of files under their final names.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from typing import Iterator

__all__ = ["install", "requested", "raise_if_interrupted", "deferred"]

_REQUESTED = threading.Event()
_SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: Nesting depth of :func:`deferred` (only the outermost one holds signals back and raises).
_DEFER_DEPTH = [0]


def _handler(signum, frame):
    _REQUESTED.set()
    raise KeyboardInterrupt


def install() -> None:
    """Route SIGINT and SIGTERM through the flag (main thread only; a no-op elsewhere)."""
    if threading.current_thread() is not threading.main_thread():
        return
    _REQUESTED.clear()
    signal.signal(signal.SIGINT, _handler)
    signal.signal(signal.SIGTERM, _handler)


def requested() -> bool:
    """Whether Ctrl-C or SIGTERM arrived since :func:`install`."""
    return _REQUESTED.is_set()


def raise_if_interrupted() -> None:
    """Raise KeyboardInterrupt if an interrupt arrived, even one that a library swallowed."""
    if _REQUESTED.is_set():
        raise KeyboardInterrupt


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back for the block: they set the flag and raise KeyboardInterrupt when it ends.

    For the few renames that commit an output (all of them or none happen). Nested blocks defer to the
    outermost; outside the main thread (where signals cannot be handled) it does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    if _DEFER_DEPTH[0]:
        _DEFER_DEPTH[0] += 1
        try:
            yield
        finally:
            _DEFER_DEPTH[0] -= 1
        return
    got = []

    def hold(signum, frame):
        _REQUESTED.set()
        got.append(signum)

    old = {s: signal.signal(s, hold) for s in _SIGNALS}
    _DEFER_DEPTH[0] = 1
    try:
        yield
    finally:
        _DEFER_DEPTH[0] = 0
        for s, h in old.items():
            signal.signal(s, h)
    if got:
        raise KeyboardInterrupt

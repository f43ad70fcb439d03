"""Ctrl-C that is never lost.

Some libraries run Python code where an exception cannot propagate (destructors, callbacks: Python then prints
"Exception ignored in ..." and carries on), so a KeyboardInterrupt raised there is swallowed and the run would go on
to exit 0. :func:`install` makes SIGINT and SIGTERM both raise KeyboardInterrupt *and* set a flag that stays set;
long loops call :func:`raise_if_interrupted` between units of work (frames), and the command line checks
:func:`requested` when a command returns.
"""

from __future__ import annotations

import signal
import threading

__all__ = ["install", "requested", "raise_if_interrupted"]

_REQUESTED = threading.Event()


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

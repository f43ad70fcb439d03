"""Ctrl-C that is never lost.

Some libraries run Python code where an exception cannot propagate (destructors, callbacks: Python then prints
"Exception ignored in ..." and carries on), so a KeyboardInterrupt raised there is swallowed and the run would go on
to exit 0. :func:`install` makes SIGINT and SIGTERM both raise KeyboardInterrupt *and* set a flag that stays set;
long loops call :func:`raise_if_interrupted` between units of work (frames), and the command line checks
:func:`requested` when a command returns. :func:`deferred` holds an interrupt back while a few renames commit an
output, so that Ctrl-C never leaves half of a group of files under their final names. :func:`end_progress_bars`
ends the line of a progress bar that an interrupt (or an error) left on the screen, so that the one line the command
line prints next starts on a fresh line.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from typing import Iterator

__all__ = ["install", "requested", "raise_if_interrupted", "deferred", "end_progress_bars"]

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


def end_progress_bars() -> None:
    """End the line of every tqdm bar still drawn and keep it from drawing again.

    A bar that an exception interrupted stays open until its frame is freed, its line without a newline; a
    message printed now would be glued to it, and the bar, closed later, would draw itself again under the
    message. So each live bar is disabled (it never draws again) and each stream one drew on gets a newline.
    Does nothing when tqdm was never imported.
    """
    tqdm_class = getattr(sys.modules.get("tqdm"), "tqdm", None)
    streams = []
    for bar in list(getattr(tqdm_class, "_instances", ())):
        if getattr(bar, "disable", True):
            continue
        bar.disable = True
        fp = getattr(bar, "fp", None)
        if fp is not None and not any(fp is seen for seen in streams):
            streams.append(fp)
    for fp in streams:
        with contextlib.suppress(Exception):       # a closed or broken stream: nothing to end
            fp.write("\n")
            fp.flush()

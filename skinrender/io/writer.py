"""Writing off the critical path: frame jobs on background threads behind a bounded queue, results in order.

A sequence's frames are computed one after another on the main thread (a Mitsuba render or the fast path's
synthesis) and each is then handed to a *job* (denoise, write the EXR file, tone-map for the preview) that runs on
one of ``workers`` threads while the main thread goes on to the next frame.  The libraries the jobs call release
Python's global interpreter lock while they work (OpenEXR's compression and file writing, Open Image Denoise,
FFmpeg's encoders through PyAV; numpy's array loops), so the threads run on other cores in parallel
(``benchmarks/bench_writer.py`` measures it).

* **Bounded.** At most ``depth`` jobs wait or run; :meth:`WriterPool.submit` blocks until the oldest finishes, so
  memory stays at ``depth`` frames however fast the main thread is.
* **In order.** :meth:`WriterPool.submit` and :meth:`WriterPool.finished` hand back the results of finished jobs in submission order (a job that
  finished early waits for those before it), so the caller can record frames and feed an ordered consumer (a video
  encoder, the *ordered lane*: one more thread running :meth:`WriterPool.ordered` calls one at a time in order).
* **Errors.** A job's exception is raised in the main thread by the next :meth:`submit`, :meth:`finished`,
  :meth:`drain` or :meth:`close`; jobs not yet started are then dropped and running ones allowed to end.
* **Ctrl-C.** Waiting loops in short slices and calls :func:`skinrender.interrupts.raise_if_interrupted`, so an
  interrupt is seen at once.  Leaving the ``with`` block on an exception drops the jobs that have not started and
  waits for the running ones: every file a job writes is atomic (:mod:`skinrender.io.atomic`), so it is either
  complete under its final name or gone.
"""

from __future__ import annotations

import collections
import concurrent.futures as cf
from typing import Any, Callable

from skinrender import interrupts

__all__ = ["WriterPool", "DEFAULT_WORKERS", "DEFAULT_DEPTH"]

#: Writer threads (the machine this project targets has 2 cores; the main thread renders on all of them).
DEFAULT_WORKERS = 2
#: Jobs waiting or running at most: a few frames of look-ahead, a few frames of memory.
DEFAULT_DEPTH = 4
#: Seconds between checks for Ctrl-C while waiting for a job.
_POLL_S = 0.1


class WriterPool:
    """Background frame jobs (module docstring).

    Use as a context manager::

        with WriterPool() as pool:
            for i in frames:
                for key, result in pool.submit(i, job, args...):
                    ...                      # finished jobs, in submission order
            for key, result in pool.drain():
                ...
    """

    def __init__(self, workers: int = DEFAULT_WORKERS, depth: int = DEFAULT_DEPTH):
        self.depth = max(1, int(depth))
        self._jobs = cf.ThreadPoolExecutor(max(1, int(workers)), thread_name_prefix="skinrender-writer")
        self._lane = cf.ThreadPoolExecutor(1, thread_name_prefix="skinrender-ordered")
        self._pending: collections.deque = collections.deque()       # (key, future), submission order
        self._lane_futures: collections.deque = collections.deque()

    def __enter__(self) -> "WriterPool":
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False

    @property
    def pending(self) -> int:
        """Jobs submitted whose results have not been handed back yet."""
        return len(self._pending)

    def submit(self, key: Any, fn: Callable, *args) -> list[tuple[Any, Any]]:
        """Run ``fn(*args)`` on a writer thread, first waiting (in order) while :attr:`depth` jobs are pending;
        returns what :meth:`finished` would, the results that waiting released included."""
        self._raise_lane_error()
        out = self.finished()
        while len(self._pending) >= self.depth:
            self._wait([self._pending[0][1]], cf.ALL_COMPLETED)
            out += self.finished()
        self._pending.append((key, self._jobs.submit(fn, *args)))
        return out

    def ordered(self, fn: Callable, *args) -> None:
        """Run ``fn(*args)`` on the ordered lane: one call at a time, in the order of these calls."""
        self._raise_lane_error()
        while len(self._lane_futures) >= self.depth:
            self._wait([self._lane_futures[0]], cf.ALL_COMPLETED)
            self._lane_futures.popleft().result()
        self._lane_futures.append(self._lane.submit(fn, *args))

    def finished(self) -> list[tuple[Any, Any]]:
        """``(key, result)`` of the jobs finished so far that no earlier job still holds back, in order."""
        out = []
        while self._pending and self._pending[0][1].done():
            key, fut = self._pending.popleft()
            out.append((key, fut.result()))         # raises the job's error here, in the main thread
        return out

    def drain(self) -> list[tuple[Any, Any]]:
        """Wait for every job; the results not yet taken, in order (the ordered lane still takes calls)."""
        out = []
        while self._pending:
            self._wait([self._pending[0][1]], cf.ALL_COMPLETED)
            out += self.finished()
        return out

    def close(self) -> None:
        """Wait for every job and every ordered call, then stop the threads (leaving the ``with`` block does it);
        results not taken by then are dropped."""
        self.drain()
        self.drain_lane()
        self._jobs.shutdown(wait=True)
        self._lane.shutdown(wait=True)

    def drain_lane(self) -> None:
        """Wait until the ordered lane has run every call given to it (raising its first error)."""
        while self._lane_futures:
            self._wait([self._lane_futures[0]], cf.ALL_COMPLETED)
            self._lane_futures.popleft().result()

    def abort(self) -> None:
        """Drop the jobs not started, let the running ones end (their files are atomic); :meth:`salvaged` then
        names the jobs that finished."""
        for _, fut in self._pending:
            fut.cancel()
        for fut in self._lane_futures:
            fut.cancel()
        with interrupts.deferred():
            self._jobs.shutdown(wait=True, cancel_futures=True)
            self._lane.shutdown(wait=True, cancel_futures=True)
        self._salvaged = [(k, f.result()) for k, f in self._pending
                          if f.done() and not f.cancelled() and f.exception() is None]
        self._pending.clear()
        self._lane_futures.clear()

    def salvaged(self) -> list[tuple[Any, Any]]:
        """After :meth:`abort`: ``(key, result)`` of the jobs that finished but were not handed back (their work is
        done: a frame written), in submission order; gaps are the jobs dropped or failed."""
        return list(getattr(self, "_salvaged", []))

    def _raise_lane_error(self) -> None:
        while self._lane_futures and self._lane_futures[0].done():
            self._lane_futures.popleft().result()

    @staticmethod
    def _wait(futures, how) -> None:
        while True:
            interrupts.raise_if_interrupted()
            done, not_done = cf.wait(futures, timeout=_POLL_S, return_when=how)
            if (how == cf.FIRST_COMPLETED and done) or not not_done:
                return

"""skinrender.io.writer: frame jobs on background threads, bounded, in order, errors and Ctrl-C in the main thread."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from skinrender.io.writer import WriterPool


def test_results_come_back_in_submission_order_and_the_queue_is_bounded():
    rng = np.random.default_rng(5)
    delays = rng.uniform(0.0, 0.02, 40)            # jobs finish out of order
    running, peak, lock = [0], [0], threading.Lock()

    def job(i):
        with lock:
            running[0] += 1
            peak[0] = max(peak[0], running[0])
        time.sleep(delays[i])
        with lock:
            running[0] -= 1
        return i * i

    got, lane = [], []
    with WriterPool(workers=3, depth=4) as pool:
        for i in range(40):
            for key, r in pool.submit(i, job, i):
                got.append((key, r))
                pool.ordered(lane.append, key)
            assert pool.pending <= 4
        for key, r in pool.drain():
            got.append((key, r))
            pool.ordered(lane.append, key)
    assert got == [(i, i * i) for i in range(40)] and lane == list(range(40))
    assert 2 <= peak[0] <= 3


def test_a_job_error_reaches_the_main_thread_and_later_jobs_are_dropped():
    done = []

    def job(i):
        if i == 3:
            raise ValueError("disk full")
        time.sleep(0.01)
        done.append(i)

    with pytest.raises(ValueError, match="disk full"):
        with WriterPool(workers=1, depth=2) as pool:
            for i in range(50):
                pool.submit(i, job, i)
            pool.drain()
    assert 3 not in done and max(done) < 10


def test_an_ordered_lane_error_is_raised_too():
    def bad(_):
        raise OSError("encoder failed")

    with pytest.raises(OSError, match="encoder failed"):
        with WriterPool() as pool:
            pool.ordered(bad, 0)
            pool.drain_lane()


def test_ctrl_c_leaves_only_whole_files(tmp_path):
    """An interrupt while jobs run (the signal handler raises KeyboardInterrupt in the main thread): the running
    writes end (atomic: whole files under their final names), the queued ones are dropped, no temporary file is
    left."""
    from skinrender.io.exr import read_exr, write_exr

    img = {"R": np.random.default_rng(1).random((64, 64), np.float32)}

    def job(i):
        time.sleep(0.02)
        write_exr(tmp_path / f"f{i}.exr", img)

    with pytest.raises(KeyboardInterrupt):
        with WriterPool(workers=2, depth=4) as pool:
            for i in range(20):
                if i == 6:
                    raise KeyboardInterrupt
                pool.submit(i, job, i)
    files = sorted(tmp_path.iterdir())
    assert files and all(p.name.startswith("f") and p.suffix == ".exr" for p in files) and len(files) < 20
    assert all(np.array_equal(read_exr(p)[0]["R"], img["R"]) for p in files)


def test_jobs_that_finished_before_an_abort_are_salvaged():
    """After Ctrl-C, the finished jobs not yet handed back are named (their files are whole and can be recorded)."""
    release = threading.Event()

    def job(i):
        if i == 0:
            release.wait(5)                         # the oldest job holds the others back from finished()
        return i

    with pytest.raises(KeyboardInterrupt):
        with WriterPool(workers=3, depth=4) as pool:
            for i in range(3):
                pool.submit(i, job, i)
            time.sleep(0.2)                         # jobs 1 and 2 are done, 0 still runs
            release.set()
            raise KeyboardInterrupt
    assert [k for k, _ in pool.salvaged()] == [0, 1, 2]

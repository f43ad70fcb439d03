"""Ctrl-C that is never lost (skinrender.interrupts): a flag that stays set, and commits that Ctrl-C waits for."""

from __future__ import annotations

import os
import signal

import pytest

from skinrender import interrupts


@pytest.fixture
def handlers():
    """Install skinrender's SIGINT/SIGTERM handlers for the test; afterwards clear the flag, restore pytest's."""
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    interrupts.install()
    yield
    interrupts.install()                 # clears the flag for the tests that follow
    for s, h in old.items():
        signal.signal(s, h)


def test_the_flag_outlives_a_swallowed_interrupt(handlers):
    assert not interrupts.requested()
    interrupts.raise_if_interrupted()
    try:
        os.kill(os.getpid(), signal.SIGINT)
    except KeyboardInterrupt:
        pass                              # a library swallows it ...
    assert interrupts.requested()
    with pytest.raises(KeyboardInterrupt):
        interrupts.raise_if_interrupted()  # ... the next unit of work still stops


def test_sigterm_is_an_interrupt_too(handlers):
    with pytest.raises(KeyboardInterrupt):
        os.kill(os.getpid(), signal.SIGTERM)
    assert interrupts.requested()


def test_deferred_lets_the_block_finish_then_raises(handlers):
    done = []
    with pytest.raises(KeyboardInterrupt):
        with interrupts.deferred():
            os.kill(os.getpid(), signal.SIGINT)
            done.append("first rename")
            with interrupts.deferred():      # nested: the outer block decides
                os.kill(os.getpid(), signal.SIGINT)
                done.append("second rename")
            done.append("third rename")
    assert done == ["first rename", "second rename", "third rename"] and interrupts.requested()
    assert signal.getsignal(signal.SIGINT) is not signal.default_int_handler     # skinrender's handler is back


def test_deferred_without_an_interrupt_changes_nothing(handlers):
    before = signal.getsignal(signal.SIGINT)
    with interrupts.deferred():
        pass
    assert signal.getsignal(signal.SIGINT) is before and not interrupts.requested()
    with pytest.raises(ValueError):
        with interrupts.deferred():
            raise ValueError("an error inside goes on as it is")

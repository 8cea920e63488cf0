"""A Ctrl-C during sampling that lands in a finalizer (Python prints it and carries on) is raised
again at the sampling's next check, so the run stops instead of finishing as if never interrupted;
one that got out leaves no stale flag for the next run."""

from __future__ import annotations

import gc
import os
import signal
import sys

import pytest

from visreach.core.signals import check_terminated, polled


class _RaisesInItsFinalizer:
    def __del__(self):
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(10_000):  # the handler runs here, inside the finalizer, which swallows what it raises
            pass


def _drop_one():
    _RaisesInItsFinalizer()
    gc.collect()


def test_a_ctrl_c_swallowed_by_a_finalizer_is_raised_at_the_next_check(monkeypatch):
    swallowed = []
    monkeypatch.setattr(sys, "unraisablehook", lambda u: swallowed.append(u.exc_type))
    reached = False
    with pytest.raises(KeyboardInterrupt):
        with polled():
            _drop_one()
            reached = True  # the interrupt did not get out of the finalizer
            check_terminated()
    assert reached and swallowed == [KeyboardInterrupt]  # Python's "Exception ignored in" case


def test_without_polled_the_same_interrupt_is_lost(monkeypatch):
    # What happened before: the run carried on and finished with exit code 0.
    monkeypatch.setattr(sys, "unraisablehook", lambda u: None)
    _drop_one()
    check_terminated()


def test_an_interrupt_that_got_out_is_not_raised_again_by_the_next_run():
    with pytest.raises(KeyboardInterrupt):
        with polled():
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(10_000):
                pass
    with polled():
        check_terminated()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_process_that_ignores_ctrl_c_goes_on_ignoring_it():
    before = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with polled():
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
            os.kill(os.getpid(), signal.SIGINT)
            check_terminated()
    finally:
        signal.signal(signal.SIGINT, before)

"""SIGTERM (what `kill`, systemd and batch schedulers send) stops a run the way Ctrl-C does."""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from typing import Iterator


_received = threading.Event()
_polled = threading.Event()


class Terminated(KeyboardInterrupt):
    """Raised in the main thread on SIGTERM, so every `except KeyboardInterrupt` keeps finished work."""

    exit_code = 143


@contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        _received.set()
        if not _polled.is_set():
            raise Terminated()

    _received.clear()
    before = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, before)
        _received.clear()


@contextmanager
def polled() -> Iterator[None]:
    """Inside, SIGTERM only sets a flag that check_terminated() raises: an exception raised by the
    handler can land in a finalizer, where Python prints it and carries on."""
    _polled.set()
    try:
        yield
    finally:
        _polled.clear()
    check_terminated()


def check_terminated() -> None:
    if _received.is_set():
        _received.clear()
        raise Terminated()

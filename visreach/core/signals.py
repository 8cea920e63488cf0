"""SIGTERM (what `kill`, systemd and batch schedulers send) stops a run the way Ctrl-C does; and a
Ctrl-C during sampling is never lost."""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from typing import Iterator


_received = threading.Event()  # SIGTERM
_interrupted = threading.Event()  # SIGINT inside polled(), until it is seen to propagate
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


def _interrupt(signum, frame):
    _interrupted.set()
    raise KeyboardInterrupt


@contextmanager
def polled() -> Iterator[None]:
    """Inside, SIGTERM only sets a flag that check_terminated() raises, and a Ctrl-C is raised at once
    and also remembered until it propagates: an exception raised by a handler can land in a finalizer
    (a renderer's, a file's), where Python prints it and carries on, and the run would then finish as
    if never stopped. check_terminated() raises it again."""
    # Only over Python's own Ctrl-C handler: a process that ignores Ctrl-C (a worker whose parent
    # handles it) goes on ignoring it.
    main = (threading.current_thread() is threading.main_thread()
            and signal.getsignal(signal.SIGINT) is signal.default_int_handler)
    before = signal.signal(signal.SIGINT, _interrupt) if main else None
    _interrupted.clear()
    _polled.set()
    try:
        yield
    except KeyboardInterrupt:
        _interrupted.clear()  # it got out: whoever catches it decides, with no stale flag left behind
        raise
    finally:
        _polled.clear()
        if main:
            signal.signal(signal.SIGINT, before)
    check_terminated()


@contextmanager
def held(signums: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)) -> Iterator[None]:
    """Hold these signals over a step that must not be cut in half, then do what each would have done
    (its handler's raise). Only Python handlers are held: an ignored signal stays ignored, a default
    SIGTERM ends the process at once. Users: a SAPIEN frame in flight (a scene closed between
    take_picture and reading the picture crashed with SIGSEGV), a sampling worker's launch."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    before = {s: h for s in signums if callable(h := signal.getsignal(s))}
    caught: list[int] = []
    for s in before:
        signal.signal(s, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        for s, h in before.items():
            signal.signal(s, h)
    for s in dict.fromkeys(caught):
        before[s](s, None)


def check_terminated() -> None:
    if _interrupted.is_set():
        _interrupted.clear()
        raise KeyboardInterrupt
    if _received.is_set():
        _received.clear()
        raise Terminated()

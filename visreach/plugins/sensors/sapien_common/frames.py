"""A Ctrl-C is held while a frame is in flight and raised once it is read.

Interrupted between `take_picture` and reading the picture, a run that then closed its scene crashed
in SAPIEN's Scene.__del__ (SIGSEGV: 2 of 77 Ctrl-Cs sent to camera runs on a loaded machine, and 2
of 3 runs when the Ctrl-C is sent between the two): the clean stop, its message and its exit code
were lost. A frame takes milliseconds, so holding it costs
nothing a user notices.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from typing import Iterator


@contextmanager
def whole_frame() -> Iterator[None]:
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    before = signal.getsignal(signal.SIGINT)
    if not callable(before):  # ignored (a worker whose parent stops it) or the system default
        yield
        return
    held = []
    signal.signal(signal.SIGINT, lambda signum, frame: held.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, before)
    if held:
        before(signal.SIGINT, None)  # what a Ctrl-C would have done: raise KeyboardInterrupt

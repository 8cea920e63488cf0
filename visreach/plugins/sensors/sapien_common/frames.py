"""A Ctrl-C (or a SIGTERM that stops a run the same way) is held while a frame is in flight and
raised once it is read.

Interrupted between `take_picture` and reading the picture, a run that then closed its scene crashed
in SAPIEN's Scene.__del__ (SIGSEGV: 2 of 77 Ctrl-Cs sent to camera runs on a loaded machine, and 2
of 3 runs when the Ctrl-C is sent between the two): the clean stop, its message and its exit code
were lost. A frame takes milliseconds, so holding it costs nothing a user notices.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from typing import Iterator

_HELD = (signal.SIGINT, signal.SIGTERM)


@contextmanager
def whole_frame() -> Iterator[None]:
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    # Only Python handlers are held: an ignored signal stays ignored, and a default SIGTERM ends the
    # process at once, with no scene to close.
    before = {s: h for s in _HELD if callable(h := signal.getsignal(s))}
    held: list[int] = []
    for s in before:
        signal.signal(s, lambda signum, frame: held.append(signum))
    try:
        yield
    finally:
        for s, h in before.items():
            signal.signal(s, h)
    for s in dict.fromkeys(held):
        before[s](s, None)  # what the signal would have done: raise KeyboardInterrupt, or Terminated

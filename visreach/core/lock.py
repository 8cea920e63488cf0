"""One run at a time per output folder: a second one refuses with a clear message."""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

from .errors import UserError


class RunLock:
    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self._fh = None

    def __enter__(self) -> "RunLock":
        self.folder.mkdir(parents=True, exist_ok=True)
        path = self.folder / ".lock"
        self._fh = open(path, "a+")
        try:
            fcntl.flock(self._fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._fh.seek(0)
            holder = self._fh.read().strip() or "another process"
            self._fh.close()
            raise UserError(f"{self.folder} is in use by another visreach run ({holder}); "
                            "wait for it to finish or pass another --out") from None
        self._fh.seek(0)
        self._fh.truncate()
        self._fh.write(f"pid {os.getpid()}\n")
        self._fh.flush()
        return self

    def __exit__(self, *exc) -> None:
        if self._fh:
            fcntl.flock(self._fh, fcntl.LOCK_UN)
            self._fh.close()

"""One run at a time per output folder: a second one refuses with a clear message."""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

from .errors import UserError
from .files import os_reason


class RunLock:
    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self._fh = None

    def __enter__(self) -> "RunLock":
        path = self.folder / ".lock"
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            self._fh = open(path, "a+")
        except OSError as exc:
            raise _unwritable(exc, self.folder) from None
        try:
            fcntl.flock(self._fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._fh.seek(0)
            holder = self._fh.read().strip() or "another process"
            self._fh.close()
            raise UserError(f"{self.folder} is in use by another visreach run ({holder}); "
                            "wait for it to finish or pass another --out") from None
        try:
            self._fh.seek(0)
            self._fh.truncate()
            self._fh.write(f"pid {os.getpid()}\n")
            self._fh.flush()
        except OSError as exc:
            self.__exit__()
            raise _unwritable(exc, self.folder) from None
        return self

    def __exit__(self, *exc) -> None:
        if self._fh:
            fh, self._fh = self._fh, None
            fcntl.flock(fh, fcntl.LOCK_UN)
            try:
                fh.close()
            except OSError:  # the pid line could not be flushed (a full disk): nothing to keep
                pass


def _unwritable(exc: OSError, folder: Path) -> UserError:
    return UserError(f"--out {folder}: cannot write there ({os_reason(exc)})")

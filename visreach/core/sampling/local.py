"""Sampling on this machine: in this process for one worker, else one spawned process per worker.

A small pool of our own rather than concurrent.futures: the workers must die with the parent
(SIGKILL included), must leave Ctrl-C to the parent, and must be stopped at once on an interrupt;
a standard pool does none of these.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle
import queue
import signal
import threading
import traceback
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass
from typing import Callable

from ..errors import UserError
from ..signals import check_terminated, polled
from .worker import Recipe, Worker

OnResult = Callable[..., None]


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


@dataclass(frozen=True)
class LocalExecutor:
    """A process per worker on this machine (default: one per core this process may use)."""

    workers: int | None = None

    @property
    def n_workers(self) -> int:
        return self.workers or default_workers()

    @property
    def where(self) -> str:
        return ""

    def run(self, recipe: Recipe, batches: list[int], on_result: OnResult) -> list[float]:
        """Sample `batches`, calling on_result(batch, field, controls, diagnostics) as each finishes;
        returns each worker's peak resident memory in MB."""
        if not batches:
            return []
        with polled():
            return self._run(recipe, batches, on_result)

    def _run(self, recipe: Recipe, batches: list[int], on_result: OnResult) -> list[float]:
        if self.n_workers <= 1:
            worker = Worker(recipe, 0)
            try:
                for b in batches:
                    on_result(*worker.run(b))
                    check_terminated()
            finally:
                peak = worker.close()
            return [peak]
        return _run_pool(recipe, batches, min(self.n_workers, len(batches)), on_result)


def _run_pool(recipe: Recipe, batches: list[int], n: int, on_result: OnResult) -> list[float]:
    ctx = mp.get_context("spawn")
    tasks, results = ctx.Queue(), ctx.Queue()
    procs: list = []
    peaks: dict[int, float] = {}
    try:
        for b in batches:
            tasks.put(b)
        for _ in range(n):
            tasks.put(None)
        with _ctrl_c_held() as launching:
            for i in range(n):
                p = ctx.Process(target=_serve, args=(recipe, i, os.getpid(), tasks, results), daemon=True,
                                name=f"visreach-sampler-{i}")
                with launching():
                    p.start()
                procs.append(p)
        left = len(batches)
        while left or len(peaks) < n:
            try:
                kind, index, payload = results.get(timeout=0.5)
            except queue.Empty:
                check_terminated()
                _check_alive(procs, peaks)
                continue
            check_terminated()
            if kind == "done":
                on_result(*payload)
                left -= 1
            elif kind == "closed":
                peaks[index] = payload
            else:
                error, text = payload
                if isinstance(error, UserError):
                    raise error
                raise RuntimeError(f"sampling worker {index} failed:\n{text}")
        for p in procs:
            p.join(timeout=10)
    finally:
        for p in procs:
            if p.is_alive():
                p.terminate()
        for p in procs:
            p.join(timeout=5)
            if p.is_alive():
                p.kill()
        tasks.cancel_join_thread()
        results.cancel_join_thread()
    return [peaks[i] for i in sorted(peaks)]


@contextmanager
def _ctrl_c_held():
    """Launch workers that ignore Ctrl-C from their first instant; hold a Ctrl-C meanwhile.

    An ignored signal stays ignored across exec (and Python then installs no handler of its own),
    so a terminal's Ctrl-C, which goes to the whole process group, reaches only this process, which
    stops the workers: one line, not a traceback from each worker still importing. Here Ctrl-C is
    ignored only while a worker is launched (milliseconds; one pressed then is lost), and held, to
    be raised once all are launched, in between.
    """
    if threading.current_thread() is not threading.main_thread():
        yield nullcontext
        return
    held = []

    def hold(*_):
        held.append(1)

    @contextmanager
    def launching():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            yield
        finally:
            signal.signal(signal.SIGINT, hold)

    handler = signal.signal(signal.SIGINT, hold)
    try:
        yield launching
    finally:
        signal.signal(signal.SIGINT, handler)
    if held:
        raise KeyboardInterrupt


def _check_alive(procs, peaks) -> None:
    for i, p in enumerate(procs):
        if not p.is_alive() and i not in peaks:
            how = f"signal {-p.exitcode}" if p.exitcode and p.exitcode < 0 else f"exit code {p.exitcode}"
            raise RuntimeError(f"sampling worker {i} (pid {p.pid}) died ({how}) before finishing its batches")


def _serve(recipe: Recipe, index: int, parent: int, tasks, results) -> None:
    """A worker process: batches from `tasks` until a None, results and then its peak memory back.

    Ctrl-C is left to the parent (see _ctrl_c_held), which stops the workers.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # already, unless launched from another thread
    try:
        worker = Worker(recipe, index, parent=parent)
        while (batch := tasks.get()) is not None:
            results.put(("done", index, worker.run(batch)))
        results.put(("closed", index, worker.close()))
    except BaseException as exc:  # the parent decides what to show; this process just reports
        try:
            pickle.dumps(exc)
        except Exception:  # an exception that cannot travel: its text still does
            exc = None
        results.put(("error", index, (exc, traceback.format_exc())))

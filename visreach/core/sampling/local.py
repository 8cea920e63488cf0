"""Sampling on this machine: in this process for one worker, else one spawned process per worker.

A small pool of our own rather than concurrent.futures: the workers must die with the parent
(SIGKILL included), must leave Ctrl-C to the parent, and must be stopped at once on an interrupt;
a standard pool does none of these.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle
import shutil
import signal
import tempfile
import threading
import time
import traceback
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field, replace
from typing import Callable, Iterator

from ..errors import UserError
from ..signals import check_terminated, held, polled
from .worker import Recipe, Worker

OnResult = Callable[..., None]
# A light field (a state sensor's) is sampled in this process when the number of workers is not
# given, if it has at most LIGHT_IN_PROCESS states and its first task says the others will take at
# most LIGHT_IN_PROCESS_S here: about what starting two worker processes costs before they sample
# anything (benchmarks/sampling.py: 2.4-3.5 s at load 10; TaxiNet's law samples at 1.6-1.8 million
# states/s in process there). An expensive policy behind a state sensor (a planner) gets its workers.
LIGHT_IN_PROCESS = 1 << 22
LIGHT_IN_PROCESS_S = 3.0


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


@dataclass(frozen=True)
class LocalExecutor:
    """A process per worker on this machine (default: one per core this process may use).

    Workers start for each run, or, inside `session()`, once for every run with the same plugins
    (adaptive sampling's levels): a renderer's start (a second or more, shaders included) is then
    paid once, not at every level.
    """

    workers: int | None = None
    _state: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def n_workers(self) -> int:
        return self.workers or default_workers()

    @property
    def where(self) -> str:
        return ""

    def workers_for(self, recipe: Recipe, tasks: int) -> int:
        """How many workers a run of `tasks` tasks starts: `workers` (default: one per core), at most
        one per task; but with the default, a light field (a state sensor's) of at most
        LIGHT_IN_PROCESS states starts in this process (and `run` starts the workers after its first
        task if the rest would take longer than starting them)."""
        plan = recipe.plan
        if self.workers is None and plan.light:
            tiles = [t for task in recipe.tasks for t in task] if recipe.tasks else list(range(tasks))
            if int(plan.sizes(tiles).sum()) * plan.per_pose <= LIGHT_IN_PROCESS:
                return 1
        return self.n_workers if self._state.get("keep") else min(self.n_workers, tasks)

    @contextmanager
    def session(self) -> Iterator[None]:
        """Keep the workers between runs inside (they are rebuilt only if the plugins change)."""
        self._state["keep"] = self._state.get("keep", 0) + 1
        try:
            yield
        finally:
            self._state["keep"] -= 1
            if not self._state["keep"] and (pool := self._state.pop("pool", None)):
                pool.close()

    def run(self, recipe: Recipe, batches: list[int], on_result: OnResult,
            note: Callable[[str], None] | None = None) -> list[float]:
        """Sample `batches`, calling on_result(batch, field, controls, diagnostics) as each finishes;
        returns each worker's peak resident memory in MB (none inside a session: its workers live on).
        `note`: told when a light field started in this process moves to worker processes."""
        if not batches:
            return []
        peaks: list[float] = []
        with polled():
            pool = self._state.pop("pool", None)
            if pool is not None and not pool.serves(recipe):
                pool.close()
                pool = None
            if pool is None:
                pool = _Pool(recipe, self.workers_for(recipe, len(batches)))
                if pool.n == 1 and self.workers is None and recipe.plan.light and len(batches) > 1:
                    pool, batches, peaks = self._first_in_process(pool, recipe, batches, on_result, note)
            try:
                pool.run(recipe, batches, on_result)
            except BaseException:
                pool.close(graceful=False)
                raise
            if self._state.get("keep"):
                self._state["pool"] = pool
                return []
            return peaks + pool.close()

    def _first_in_process(self, pool: "_Pool", recipe: Recipe, batches: list[int], on_result: OnResult, note):
        """Run the first task in this process; if the others would take longer here than starting
        the workers, start them for the others. (pool, the batches left, peaks of workers closed)."""
        start = time.perf_counter()
        try:
            pool.run(recipe, batches[:1], on_result)
        except BaseException:
            pool.close(graceful=False)
            raise
        took, rest = time.perf_counter() - start, batches[1:]
        n = self.n_workers if self._state.get("keep") else min(self.n_workers, len(rest))
        if n <= 1 or took * len(rest) <= LIGHT_IN_PROCESS_S:
            return pool, rest, []
        peaks = pool.close()
        if note:
            note(f"the first task took {took:.2f} s in this process; starting {n} worker(s) for the other {len(rest)}")
        return _Pool(recipe, n), rest, peaks


class _Pool:
    """Live workers: this process itself for one, else spawned processes fed through one queue.

    A run's recipe travels to the processes as a file named in every task, so a worker that sees a
    new file takes the new grid and tasks but keeps its plugins.
    """

    def __init__(self, recipe: Recipe, n: int):
        self.key = _plugins(recipe)
        self.n = n
        self.procs: list = []
        self.peaks: dict[int, float] = {}
        self.jobs = 0
        if n <= 1:
            self.worker = Worker(recipe, 0, pin=not recipe.plan.light)
            return
        self.dir = tempfile.mkdtemp(prefix="visreach-jobs-")
        ctx = mp.get_context("spawn")
        self.tasks = ctx.Queue()
        # Each worker sends its results down a pipe of its own, whose write end only it holds: a worker
        # killed in the middle of a message (SIGKILL, the out-of-memory killer) is then an end of file
        # here, not a shared queue's stream cut halfway that a read waits on for ever.
        self.conns: list = []
        # Only the plugins go with the launch; the tasks (and copied nodes) of a run come in its job
        # file. A launch's arguments go through a pipe the new process reads only as it imports:
        # large ones would hold this process (ignoring Ctrl-C) until then.
        plugins = replace(recipe, tasks=(), known={})
        try:
            with _ctrl_c_held() as launching, _callers_script_left_out(plugins):
                for i in range(n):
                    reader, writer = ctx.Pipe(duplex=False)
                    p = ctx.Process(target=_serve, args=(plugins, i, os.getpid(), self.tasks, writer), daemon=True,
                                    name=f"visreach-sampler-{i}")
                    with launching():
                        p.start()
                    writer.close()
                    self.procs.append(p)
                    self.conns.append(reader)
        except BaseException:
            self.close(graceful=False)
            raise

    def _receive(self, timeout: float) -> list[tuple]:
        """The messages the workers have sent, waiting at most `timeout` for one; a worker whose pipe
        ended (it died, mid-message or not) gives ("gone", index, None)."""
        from multiprocessing.connection import wait

        live = [c for c in self.conns if c is not None]
        out = []
        for conn in wait(live, timeout) if live else []:
            index = self.conns.index(conn)
            try:
                out.append(conn.recv())
            except (EOFError, OSError):
                self.conns[index] = None
                conn.close()
                out.append(("gone", index, None))
        if not live:
            time.sleep(timeout)
        return out

    def serves(self, recipe: Recipe) -> bool:
        return _plugins(recipe) == self.key

    def run(self, recipe: Recipe, batches: list[int], on_result: OnResult) -> None:
        if self.n <= 1:
            self.worker.pipeline.recipe = recipe
            for b in batches:
                on_result(*self.worker.run(b))
                check_terminated()
            return
        self.jobs += 1
        job = os.path.join(self.dir, f"job-{self.jobs}.pickle")
        with open(job, "wb") as fh:
            pickle.dump(recipe, fh)
        # A Ctrl-C in the middle of the first put could leave the queue's feeder thread registered to
        # be joined at exit, blocked on a pipe no worker reads any more: the run then never ends.
        # So it is held until the tasks are queued (they go into a buffer: milliseconds).
        with _ctrl_c_held():
            for b in batches:
                self.tasks.put((job, b))
        left = len(batches)
        while left:
            messages = self._receive(0.5)
            check_terminated()
            if not messages:
                _check_alive(self.procs, self.peaks)
            for kind, index, payload in messages:
                if kind == "done":
                    on_result(*payload)
                    left -= 1
                elif kind == "gone":  # its pipe ended before its batches did
                    proc = self.procs[index]
                    proc.join(timeout=5)  # its exit code says how it died
                    _check_alive([proc], {}, index)
                    raise UserError(f"sampling worker {index} (pid {proc.pid}) stopped answering before "
                                    "finishing its batches; the batches finished so far are kept in the run's "
                                    "fields/ folder: run the same command again to resume")
                else:
                    self._failed(index, payload)

    def _failed(self, index: int, payload) -> None:
        error, text = payload
        if isinstance(error, UserError):
            raise error
        raise RuntimeError(f"sampling worker {index} failed:\n{text}")

    def close(self, graceful: bool = True) -> list[float]:
        """Stop the workers (at once unless `graceful`); each one's peak resident memory in MB, of
        those that stopped in time."""
        if self.n <= 1:
            return [self.worker.close()]
        try:
            alive = [i for i, p in enumerate(self.procs) if p.is_alive()] if graceful else []
            for _ in alive:
                self.tasks.put(None)
            deadline = time.monotonic() + 10
            while any(i not in self.peaks for i in alive) and time.monotonic() < deadline:
                messages = self._receive(0.5)
                if not messages and all(i in self.peaks or not self.procs[i].is_alive() for i in alive):
                    break
                for kind, index, payload in messages:
                    if kind == "closed":
                        self.peaks[index] = payload
            for i in alive:
                self.procs[i].join(timeout=10)
        finally:
            for p in self.procs:
                if p.is_alive():
                    p.terminate()
            for p in self.procs:
                p.join(timeout=5)
                if p.is_alive():
                    p.kill()
            self.tasks.cancel_join_thread()
            for conn in self.conns:
                if conn is not None:
                    conn.close()
            self.conns = [None] * len(self.conns)
            shutil.rmtree(self.dir, ignore_errors=True)
        return [self.peaks[i] for i in sorted(self.peaks)]


def _plugins(recipe: Recipe) -> bytes:
    """What building a worker's plugins depends on: equal bytes, the same plugins."""
    return pickle.dumps((recipe.system, recipe.dynamics, recipe.sensor, recipe.policy))


@contextmanager
def _callers_script_left_out(launched) -> Iterator[None]:
    """Spawned workers that do not import the caller's script.

    A spawned process runs the parent's `__main__` file again (as `__mp_main__`) before it starts:
    a script that calls visreach without an `if __name__ == "__main__":` guard would start its own
    run in every worker, which then fight over the run's files. The workers need only visreach and
    the plugins, which they import by name; so the script is left out of their start-up, unless
    what they are sent names something defined in it (a plugin class written in the script).
    """
    import multiprocessing.spawn as spawn

    if b"__main__" in pickle.dumps(launched):
        yield
        return
    original = spawn.get_preparation_data

    def preparation(name):
        data = original(name)
        data.pop("init_main_from_path", None)
        data.pop("init_main_from_name", None)
        return data

    spawn.get_preparation_data = preparation
    try:
        yield
    finally:
        spawn.get_preparation_data = original


@contextmanager
def _ctrl_c_held():
    """Launch workers that ignore Ctrl-C from their first instant; hold a Ctrl-C meanwhile.

    An ignored signal stays ignored across exec (and Python then installs no handler of its own),
    so a terminal's Ctrl-C, which goes to the whole process group, reaches only this process, which
    stops the workers: one line, not a traceback from each worker still importing. Here Ctrl-C is
    ignored only while a worker is launched (milliseconds; one pressed then is lost), and held
    (signals.held), to be raised once all are launched, in between.
    """
    if threading.current_thread() is not threading.main_thread():
        yield nullcontext
        return

    @contextmanager
    def launching():
        holding = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            yield
        finally:
            signal.signal(signal.SIGINT, holding)

    with held((signal.SIGINT,)):
        yield launching


def _check_alive(procs, peaks, first: int = 0) -> None:
    """A worker that died is a UserError (not a traceback): killed from outside (the out-of-memory
    killer, a `kill -9`) it says nothing itself. The batches finished before are stored already.
    `first`: the index of procs[0] among the workers."""
    for i, p in enumerate(procs, first):
        if not p.is_alive() and i not in peaks:
            if p.exitcode and p.exitcode < 0:
                try:
                    name = signal.Signals(-p.exitcode).name
                except ValueError:
                    name = f"signal {-p.exitcode}"
                how = f"was killed by {name}" + (" (often the system's out-of-memory killer: try fewer --workers)"
                                             if -p.exitcode == signal.SIGKILL else "")
            else:
                how = f"ended with exit code {p.exitcode}"
            raise UserError(f"sampling worker {i} (pid {p.pid}) {how} before finishing its batches; "
                            "the batches finished so far are kept in the run's fields/ folder: run the same "
                            "command again to resume")


def _serve(recipe: Recipe, index: int, parent: int, tasks, results) -> None:
    """A worker process: (job file, task) pairs from `tasks` until a None, each result and then its
    peak memory back down `results` (this worker's own pipe). A new job file brings a new grid and
    tasks for the same plugins.

    Ctrl-C is left to the parent (see _ctrl_c_held), which stops the workers.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # already, unless launched from another thread
    try:
        worker = Worker(recipe, index, pin=not recipe.plan.light, parent=parent)
        current = None
        while (message := tasks.get()) is not None:
            job, task = message
            if job != current:
                with open(job, "rb") as fh:
                    worker.pipeline.recipe = pickle.load(fh)
                current = job
            results.send(("done", index, worker.run(task)))
        results.send(("closed", index, worker.close()))
    except BaseException as exc:  # the parent decides what to show; this process just reports
        try:
            pickle.dumps(exc)
        except Exception:  # an exception that cannot travel: its text still does
            exc = None
        try:
            results.send(("error", index, (exc, traceback.format_exc())))
        except OSError:  # the parent is gone: nobody to tell
            pass

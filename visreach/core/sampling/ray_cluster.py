"""Sampling (and rollouts) on a Ray cluster: one actor per worker, each the same `Worker` a local process runs.

Batches stream back to the caller, which writes them into the same HDF5 store as the local
executor does, so a Ray run resumes a local one and the other way round. Ray is optional:
`pip install visreach[ray]`.

A cluster loses nodes (spot machines), so the scheduling here assumes it will:
- every node that may host a worker is checked first (`ray_preflight`): a node that lacks the
  spec's files or cannot start its sensor is named before any work is handed out;
- a worker is given tasks only once it has started (an actor that Ray cannot place, because its
  node is gone or the cluster is full, holds no tasks), and one that is not placed within
  `place_timeout_s` is given up, said in a line;
- a worker that dies (its node lost, its process killed) gives its tasks back to the queue and is
  replaced, `retries` times per worker at most; a task that has killed `max_attempts` workers stops
  the run with its tiles named;
- the head going away (its GCS no longer answers for `head_timeout_s`) stops the run with a clear
  error; every batch finished by then is already in the caller's store, so the same command resumes;
- no task finishing for `stall_timeout_s` stops the run too: never a silent hang.
"""

from __future__ import annotations

import os
import pickle
import socket
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

from ..errors import UserError
from .local import OnResult, default_workers
from .worker import Recipe, Worker


def _ray():
    try:
        import ray
    except ImportError:
        raise UserError("--executor ray needs Ray: pip install 'visreach[ray]' (or pip install 'ray[default]')") from None
    return ray


def _stderr(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


@dataclass(frozen=True)
class RayExecutor:
    """Actors on a Ray cluster at `address` (default: a local Ray started for the run)."""

    workers: int | None = None
    address: str | None = None
    gpus_per_worker: float = 0.0
    retries: int = 3  # replacements per worker slot
    max_attempts: int = 3  # workers a single task may take down with it
    place_timeout_s: float = 60.0
    head_timeout_s: float = 10.0
    stall_timeout_s: float = 900.0
    preflight: bool = True  # on a cluster given by `address`; a local Ray is this machine
    log: Callable[[str], None] | None = None
    _state: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def n_workers(self) -> int:
        return self.workers or default_workers()

    @property
    def where(self) -> str:
        return f" on Ray{' at ' + self.address if self.address else ''}"

    @property
    def placements(self) -> list[dict]:
        """The last run's workers: {"worker", "node", "host", "rank"} for each that started."""
        return list(self._state.get("placements", []))

    def run(self, recipe: Recipe, batches: list[int], on_result: OnResult) -> list[float]:
        """Sample `batches`, calling on_result(batch, field, controls, diagnostics) for each; each
        worker's peak resident memory in MB."""
        return self.map(recipe, batches, on_result)

    def map(self, job, tasks: list, on_result: OnResult) -> list[float]:
        """Run `tasks` on workers built from `job` (a sampling `Recipe`, or any object with
        `worker(rank)` giving something with `run(task)` and `close()`), on_result(*result) each."""
        if not tasks:
            return []
        ray = _ray()
        started_here = not ray.is_initialized()
        head_lost = False
        if started_here:
            try:
                if self.address:
                    ray.init(address=self.address, include_dashboard=False, log_to_driver=False)
                else:
                    ray.init(num_cpus=self.n_workers, include_dashboard=False, log_to_driver=False)
            except ConnectionError as exc:
                raise UserError(f"cannot reach the Ray cluster at {self.address}: {exc}") from None
        try:
            if self.address and self.preflight:
                from .ray_preflight import preflight
                # once per node for the same plugins: adaptive sampling's levels run one after another.
                # A job of several closed loops (`RolloutJobs`) has each checked, all before any work.
                for one in getattr(job, "jobs", (job,)):
                    key = pickle.dumps((one.system, one.dynamics, one.sensor, one.policy))
                    preflight(ray, one, self.gpus_per_worker, checked=self._state.setdefault(("checked", key), set()))
            elif self.gpus_per_worker:
                from .ray_preflight import usable_nodes
                usable_nodes(ray, self.gpus_per_worker)
            return _Stream(self, ray, job, list(tasks), on_result).run()
        except HeadLost:
            head_lost = True
            raise
        finally:
            # With the head gone, disconnecting waits on it: leave that to the process's exit.
            if started_here and not head_lost:
                ray.shutdown()


class HeadLost(UserError):
    """The cluster's head stopped answering mid-run."""


class _Actor:
    """One worker as a Ray actor: placed first (`hello`), then pinned and built (`start`), so that
    its renderer starts on the core it keeps."""

    def __init__(self, job, index: int):
        self.job, self.index, self.worker, self.error = job, index, None, None

    def hello(self) -> tuple[str, str]:
        import ray

        return socket.gethostname(), ray.get_runtime_context().get_node_id()

    def start(self, rank: int | None) -> None:
        try:
            if isinstance(self.job, Recipe):
                self.worker = Worker(self.job, rank or 0, pin=rank is not None)
            else:
                self.worker = self.job.worker(rank)
        except BaseException as exc:  # said by the first task, whose result the driver reads
            self.error = exc

    def run(self, task):
        if self.error is not None:
            raise self.error
        return self.worker.run(task)

    def close(self) -> float:
        return self.worker.close() if self.worker is not None else 0.0

    def pid(self) -> int:
        return os.getpid()


@dataclass
class _Slot:
    index: int
    actor: object
    hello: object  # the ref that answers once the actor is placed; None once it has
    since: float
    restarts: int = 0
    host: str | None = None
    node: str | None = None
    rank: int | None = None
    running: int = 0


LOST = ("RayActorError", "ActorDiedError", "ActorUnavailableError", "WorkerCrashedError", "NodeDiedError",
        "ObjectLostError", "OwnerDiedError", "ObjectReconstructionFailedError", "LocalRayletDiedError")


def _lost(exc: BaseException) -> bool:
    """A worker or node gone (not an error the task itself raised)."""
    return any(type(exc).__name__ == n or n in {c.__name__ for c in type(exc).__mro__} for n in LOST)


class _Stream:
    """The scheduling loop of one run."""

    IN_FLIGHT = 2  # tasks per worker: one running, one waiting, so a worker never idles while a result travels back

    def __init__(self, ex: RayExecutor, ray, job, tasks: list, on_result: OnResult):
        self.ex, self.ray, self.job, self.on_result = ex, ray, job, on_result
        self.queue = deque(range(len(tasks)))
        self.tasks = tasks
        self.attempts = [0] * len(tasks)
        self.left = len(tasks)
        self.log = ex.log or _stderr
        # Pinning is for the cores a machine shares between its workers: a worker takes the lowest
        # rank free on its host (not its node: nodes of one machine share its cores).
        self.pin = True
        self.ranks: dict[str, set[int]] = {}
        self.cls = ray.remote(num_cpus=1, num_gpus=ex.gpus_per_worker, max_restarts=0, max_task_retries=0)(_Actor)
        self.slots = [self._spawn(i) for i in range(ex.n_workers)]
        self.running: dict = {}  # ref -> (slot, task)
        self.peaks: list[float] = []
        self.placements: list[dict] = []
        ex._state["placements"] = self.placements
        self.head = _gcs_address(ray)
        self.head_down_since: float | None = None
        self.last_result = time.monotonic()
        self.last_head_check = 0.0

    def _spawn(self, index: int, restarts: int = 0) -> _Slot:
        actor = self.cls.remote(self.job, index)
        return _Slot(index, actor, actor.hello.remote(), time.monotonic(), restarts)

    # -- the loop ------------------------------------------------------------------------------
    def run(self) -> list[float]:
        try:
            while self.left:
                # placements first: a worker that has just been placed gets its tasks at once
                waiting = [s.hello for s in self.slots if s.hello is not None] + list(self.running)
                if not waiting and self.head_down_since is not None:  # held back: until it answers or is lost
                    time.sleep(0.5)
                    self._watch()
                    continue
                if not waiting:
                    self._no_workers()
                ready, _ = self.ray.wait(waiting, num_returns=1, timeout=1.0)
                if ready:
                    self._handle(ready[0])
                self._watch()
        except HeadLost:  # every call below would wait on the head (Ray's calls block while its GCS is away)
            raise
        except BaseException:
            self._kill_all()
            raise
        return self._close()

    def _handle(self, ref) -> None:
        slot = next((s for s in self.slots if s.hello is not None and s.hello == ref), None)
        if slot is not None:
            return self._placed(slot)
        slot, task = self.running.pop(ref)
        slot.running -= 1
        try:
            result = self.ray.get(ref)
        except Exception as exc:  # noqa: BLE001 - sorted below: the task's own error, or a lost worker
            self._failed(slot, task, exc)
            return
        self.left -= 1
        self.last_result = time.monotonic()
        self.on_result(*result)
        self._feed(slot)

    def _placed(self, slot: _Slot) -> None:
        try:
            slot.host, slot.node = self.ray.get(slot.hello)
        except Exception as exc:  # noqa: BLE001
            slot.hello = None
            self._raise_task_error(exc)
            self._replace(slot, f"worker {slot.index} could not start ({type(exc).__name__})")
            return
        slot.hello = None
        used = self.ranks.setdefault(slot.host, set())
        slot.rank = min(set(range(len(used) + 1)) - used)
        used.add(slot.rank)
        slot.actor.start.remote(slot.rank if self.pin else None)  # runs before its tasks: actor calls keep their order
        self.placements.append({"worker": slot.index, "node": slot.node, "host": slot.host, "rank": slot.rank})
        self._feed(slot)

    def _feed(self, slot: _Slot) -> None:
        if self.head_down_since is not None:  # no new work while the head does not answer: if it is gone,
            return  # the survivors would otherwise finish the run without it, and its loss go unsaid
        while self.queue and slot.running < self.IN_FLIGHT:
            task = self.queue.popleft()
            self.running[slot.actor.run.remote(self.tasks[task])] = (slot, task)
            slot.running += 1

    def _failed(self, slot: _Slot, task: int, exc: BaseException) -> None:
        self._raise_task_error(exc)
        if not _lost(exc):
            raise exc
        # The worker is gone: its other tasks come back too (their results will not).
        back = [task]
        for ref, (s, t) in list(self.running.items()):
            if s is slot:
                del self.running[ref]
                back.append(t)
        for t in back:
            self.attempts[t] += 1
            if self.attempts[t] >= self.ex.max_attempts:
                raise UserError(f"task {self.tasks[t]!r} was running on {self.attempts[t]} workers that died "
                                f"(the last: {type(exc).__name__}); it may crash its worker itself. Every batch "
                                "finished is stored: run the same command again to resume.") from None
        self.queue.extendleft(sorted(back, reverse=True))
        # A node lost may be the head: then every call below waits on it (Ray's own calls block while
        # its GCS is away), so that is ruled out first.
        self._head_alive_or_raise()
        self._replace(slot, f"worker {slot.index} on {slot.host or '?'} (node {(slot.node or '?')[:8]}) was lost "
                            f"({type(exc).__name__}); its {len(back)} task(s) go back to the queue")

    def _raise_task_error(self, exc: BaseException) -> None:
        """A UserError raised inside a worker: the user's to read, as it would be locally."""
        cause = getattr(exc, "cause", None)
        if isinstance(cause, UserError):
            raise cause from None
        if isinstance(exc, self.ray.exceptions.RayTaskError) and not _lost(exc):
            raise exc

    def _replace(self, slot: _Slot, why: str) -> None:
        self.slots.remove(slot)
        if slot.rank is not None:
            self.ranks.get(slot.host, set()).discard(slot.rank)
        self.ray.kill(slot.actor, no_restart=True)
        if slot.restarts < self.ex.retries:
            self.slots.append(self._spawn(slot.index, slot.restarts + 1))
            self.log(f"{why}; starting a replacement ({slot.restarts + 1} of {self.ex.retries})")
        else:
            self.log(f"{why}; no replacement (it was replaced {self.ex.retries} times already)")
        for s in self.slots:  # the queue may have grown: the live workers take what they can
            if s.hello is None:
                self._feed(s)

    def _watch(self) -> None:
        now = time.monotonic()
        if now - self.last_head_check >= 1.0:
            self.last_head_check = now
            self._check_head(now)
        working = [s for s in self.slots if s.hello is None]
        # (not while the head does not answer: killing an actor and reading the free resources wait on it)
        for s in [s for s in self.slots if s.hello is not None and self.head_down_since is None]:
            if now - s.since > self.ex.place_timeout_s and (working or len(self.slots) > 1):
                self.slots.remove(s)
                self.ray.kill(s.actor, no_restart=True)
                self.log(f"worker {s.index} was not placed within {self.ex.place_timeout_s:g} s ({_free(self.ray)}); "
                         f"going on with {len(self.slots)} worker(s)")
            elif now - s.since > self.ex.place_timeout_s:
                self._no_workers()
        if self.running and now - self.last_result > self.ex.stall_timeout_s:
            raise UserError(f"no task finished on the Ray cluster in {self.ex.stall_timeout_s:g} s "
                            f"({len(self.running)} running on {len(working)} worker(s)); stopped. Every batch "
                            "finished is stored: run the same command again to resume.")

    def _head_alive_or_raise(self) -> None:
        while self.head is not None and not _answers(*self.head, self.ray):
            now = time.monotonic()
            self._check_head(now)
            time.sleep(0.5)

    def _check_head(self, now: float) -> None:
        if self.head is None:
            return
        if _answers(*self.head, self.ray):
            if self.head_down_since is not None:  # back: the placed workers take work again
                self.head_down_since = None
                for s in self.slots:
                    if s.hello is None:
                        self._feed(s)
            return
        self.head_down_since = self.head_down_since or now
        if now - self.head_down_since >= self.ex.head_timeout_s:
            done = len(self.tasks) - self.left
            raise HeadLost(f"lost the Ray cluster's head: {self.head[0]}:{self.head[1]} has not answered for "
                           f"{self.ex.head_timeout_s:g} s. {done} of {len(self.tasks)} task(s) had finished and "
                           "are stored; once the cluster is back, run the same command again and it resumes.")

    def _no_workers(self) -> None:
        raise UserError(f"no Ray worker is running and none could be placed within {self.ex.place_timeout_s:g} s "
                        f"({_free(self.ray)}; each worker needs 1 CPU"
                        + (f" and {self.ex.gpus_per_worker:g} GPU" if self.ex.gpus_per_worker else "")
                        + f"); {self.left} task(s) not done. Every batch finished is stored: run the same command "
                        "again, with nodes to spare, to resume.")

    def _close(self) -> list[float]:
        live = [s for s in self.slots if s.hello is None]
        for s in [s for s in self.slots if s.hello is not None]:
            self.ray.kill(s.actor, no_restart=True)
        peaks = []
        refs = {s.actor.close.remote(): s for s in live}
        ready, _ = self.ray.wait(list(refs), num_returns=len(refs), timeout=60)
        for ref in ready:
            try:
                peaks.append(self.ray.get(ref))
            except Exception:  # noqa: BLE001 - a worker lost at the very end still did its work
                pass
        for s in live:
            self.ray.kill(s.actor, no_restart=True)
        return peaks

    def _kill_all(self) -> None:
        for s in self.slots:
            try:
                self.ray.kill(s.actor, no_restart=True)
            except Exception:  # noqa: BLE001 - the cluster may be gone already
                pass


def _gcs_address(ray) -> tuple[str, int] | None:
    try:
        host, _, port = ray.get_runtime_context().gcs_address.rpartition(":")
        return host, int(port)
    except Exception:  # noqa: BLE001 - a Ray client connection has none: the client's own errors say it
        return None


def _answers(host: str, port: int, ray=None, timeout: float = 2.0) -> bool:
    """Whether the head's GCS answers: its port takes a connection and, where this process is joined
    to it (`ray`), it answers a call of its own (a key lookup) within `timeout`. The port alone is not
    enough: once the GCS is gone, another process may listen on it."""
    try:
        with socket.create_connection((host, port), timeout=1.0):
            pass
    except OSError:
        return False
    client = getattr(getattr(getattr(ray, "_private", None), "worker", None), "global_worker", None)
    client = getattr(client, "gcs_client", None)
    if client is None:
        return True
    got: list[bool] = []

    def ask() -> None:
        try:
            client.internal_kv_exists(b"visreach-head-check", b"visreach", timeout=timeout)
            got.append(True)
        except Exception:  # noqa: BLE001 - any failure of the call is a head that does not answer
            got.append(False)

    # in a thread of its own: a call to a GCS that has gone may outlast its timeout inside Ray
    asker = threading.Thread(target=ask, daemon=True, name="visreach-head-check")
    asker.start()
    asker.join(timeout + 1.0)
    return bool(got) and got[0]


def _free(ray) -> str:
    try:
        free, total = ray.available_resources(), ray.cluster_resources()
        return f"{free.get('CPU', 0):g} of {total.get('CPU', 0):g} CPU free" + (
            f", {free.get('GPU', 0):g} of {total.get('GPU', 0):g} GPU" if total.get("GPU") else "")
    except Exception:  # noqa: BLE001
        return "the cluster's resources unknown"

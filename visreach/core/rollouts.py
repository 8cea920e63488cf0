"""Rollouts as tasks: a batch of start states in, their outcomes out, on whatever executor runs them.

The closed loop (real sensor, real policy, RK4 with the control held per frame) is the one
`ClosedLoop` runs in this process; here it is cut into tasks so that an executor can spread them:
`rollout_batches(job, batches, executor)` rolls each batch out, on the executor's workers when it
can run jobs (`RayExecutor.map`), else in this process, and gives the outcomes in batch order. A
batch is a task and is rolled out together, exactly as it would be here, so a cluster's outcomes
are the local ones. Anything that needs many rollouts (falsify, a certificate's sample, the report's
agreement) uses this. `rollout_many` does the same for batches of several closed loops (variants) at
once, so that one set of workers takes them all (each builds a variant's loop when it first needs it).
"""

from __future__ import annotations

import copy
import sys
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .sampling.worker import peak_rss_mb, pin_to_core
from .simulate import ClosedLoop
from .variant import Variant


@dataclass(frozen=True)
class Outcomes:
    """How each rollout of a batch ended."""

    failed: np.ndarray  # [B] bool
    failure_time: np.ndarray  # [B] s, NaN where it did not fail
    times: np.ndarray  # [T] s, the steps the batch took (it stops once every rollout has ended)
    renders: int  # observations made for the batch
    wall_s: float
    hits: tuple = ()  # brat: the named obstacle part each rollout crashed into (None where none), as `simulate` says

    @property
    def steps(self) -> int:
        return len(self.times) - 1


@dataclass(frozen=True)
class RolloutJob:
    """What a worker needs to roll out `variant`: picklable, no live objects."""

    variant: Variant
    horizon: float
    dt: float
    hold: bool = True  # one observation per step, the control held in between (a camera at 1/dt Hz)
    live_only: bool = False  # with hold: observe only the rollouts still running (certify's chunks), same outcomes

    # what a cluster's pre-flight check builds on each node
    system = property(lambda self: self.variant.system)
    dynamics = property(lambda self: self.variant.dynamics)
    sensor = property(lambda self: self.variant.sensor)
    policy = property(lambda self: self.variant.policy)

    def worker(self, rank: int | None = None) -> "RolloutWorker":
        return RolloutWorker(self, rank)


class _Counted:
    def __init__(self, inner):
        self.inner, self.renders = inner, 0

    def observe(self, states):
        self.renders += int(np.asarray(states).shape[0])
        return self.inner.observe(states)

    def close(self) -> None:
        self.inner.close()

    def __getattr__(self, name):
        return getattr(self.inner, name)


class RolloutWorker:
    """One closed loop, built once; `run((index, x0))` -> (index, Outcomes)."""

    def __init__(self, job: RolloutJob, rank: int | None = None):
        if rank is not None:  # a worker among others on this machine: its own core, before the renderer starts
            pin_to_core(rank)
        self.job = job
        self.loop = ClosedLoop(job.variant)
        if rank is not None and "torch" in sys.modules:  # one thread: the other workers fill the other cores
            sys.modules["torch"].set_num_threads(1)
        self.loop.sensor = self.counter = _Counted(self.loop.sensor)

    def run(self, task: tuple[int, np.ndarray]) -> tuple[int, Outcomes]:
        index, x0 = task
        before, t0 = self.counter.renders, time.perf_counter()
        ro = self.loop.rollout(np.atleast_2d(np.asarray(x0, dtype=np.float64)), self.job.horizon, self.job.dt,
                               keep_observations=False, hold=self.job.hold, live_only=self.job.live_only)
        wall = time.perf_counter() - t0
        return index, Outcomes(np.asarray(ro.failed, bool), np.asarray(ro.failure_time, np.float64),
                               np.asarray(ro.times, np.float64), self.counter.renders - before, wall, self._hits(ro))

    def _hits(self, ro) -> tuple:
        if self.job.variant.spec.analysis.type != "brat":
            return ()
        return tuple(self.loop.sets.hits(ro))

    def close(self) -> float:
        self.loop.close()
        return peak_rss_mb()


@dataclass(frozen=True)
class RolloutJobs:
    """Several closed loops as one job: a task is (index, (job number, start states)), so one set of
    workers rolls out the batches of every variant. A cluster's pre-flight checks each job's plugins."""

    jobs: tuple[RolloutJob, ...]

    def worker(self, rank: int | None = None) -> "_ManyWorker":
        return _ManyWorker(self, rank)


class _ManyWorker:
    """A `RolloutWorker` per job, each built when its first batch comes (a renderer starts only where needed)."""

    def __init__(self, jobs: RolloutJobs, rank: int | None):
        self.jobs, self.rank, self.workers = jobs, rank, {}

    def run(self, task: tuple[int, tuple[int, np.ndarray]]) -> tuple[int, Outcomes]:
        index, (j, x0) = task
        if j not in self.workers:
            self.workers[j] = RolloutWorker(self.jobs.jobs[j], self.rank)
        return self.workers[j].run((index, x0))

    def close(self) -> float:
        peak = 0.0
        for w in self.workers.values():
            peak = max(peak, w.close())
        self.workers = {}
        return peak


def rollout_batches(job: RolloutJob, batches: list[np.ndarray], executor=None,
                    on_result: Callable[[int, Outcomes], None] | None = None) -> list[Outcomes]:
    """Roll out each batch of start states [b, n]; the outcomes in batch order. `executor`: one that
    runs jobs (`map(job, tasks, on_result)`, as `RayExecutor` does), else this process."""
    return rollout_many([job], [(0, b) for b in batches], executor, on_result)


def rollout_many(jobs: list[RolloutJob], batches: list[tuple[int, np.ndarray]], executor=None,
                 on_result: Callable[[int, Outcomes], None] | None = None) -> list[Outcomes]:
    """Roll out each batch (job number, start states [b, n]) with its job's closed loop; the outcomes
    in batch order, on `executor`'s workers when it runs jobs, else in this process."""
    results: list[Outcomes | None] = [None] * len(batches)
    on_executor = executor is not None and hasattr(executor, "map")

    def done(index: int, outcomes: Outcomes) -> None:
        if on_executor:  # owned arrays: Ray hands large ones back as views of its store, reused once it disconnects
            outcomes = copy.deepcopy(outcomes)
        results[index] = outcomes
        if on_result is not None:
            on_result(index, outcomes)

    if on_executor:
        if len(jobs) == 1:  # the job itself, as falsify has always sent it
            executor.map(jobs[0], [(i, np.asarray(b, dtype=np.float64)) for i, (_, b) in enumerate(batches)], done)
        else:
            executor.map(RolloutJobs(tuple(jobs)),
                         [(i, (j, np.asarray(b, dtype=np.float64))) for i, (j, b) in enumerate(batches)], done)
    else:
        workers: dict[int, RolloutWorker] = {}
        try:
            for i, (j, b) in enumerate(batches):
                if j not in workers:
                    workers[j] = RolloutWorker(jobs[j])
                done(*workers[j].run((i, np.asarray(b, dtype=np.float64))))
        finally:
            for w in workers.values():
                w.close()
    return results

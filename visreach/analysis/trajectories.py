"""Closed-loop trajectories with the real sensor and policy, and the images seen along them."""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field

import numpy as np

from ..core.simulate import ClosedLoop

DEFAULT_DT = 0.1  # one camera frame per 0.1 s, the control held in between


@dataclass
class Trajectory:
    variant: str
    states_names: tuple[str, ...]
    times: np.ndarray  # [T]
    states: np.ndarray  # [T, n]
    controls: np.ndarray  # [T, m]
    failed: bool
    failure_time: float | None
    frames: list = field(default_factory=list)  # (time, image) every k-th observation, when images
    renders: int = 0
    wall_s: float = 0.0
    hit: str | None = None  # the named part of the obstacle set it ended on (SetSource.parts), if any

    @property
    def x0(self) -> dict[str, float]:
        return {n: float(x) for n, x in zip(self.states_names, self.states[0])}

    @property
    def end(self) -> dict[str, float]:
        last = self.index_end
        return {n: float(x) for n, x in zip(self.states_names, self.states[last])}

    @property
    def index_end(self) -> int:
        if self.failure_time is None:
            return len(self.times) - 1
        return int(np.searchsorted(self.times, self.failure_time - 1e-9))

    @property
    def timed_out(self) -> bool:
        """Failed without entering the failure set or an obstacle: a brat run that never reached its goal."""
        return bool(self.failed) and self.failure_time is None

    def outcome(self, long: bool = False) -> str:
        """How the rollout ended, in words; a brat run that times out has no failure time."""
        return outcome_words(self.failed, self.failure_time, float(self.times[-1]), self.hit, long)

    def to_json(self, points: bool = False) -> dict:
        out = {"variant": self.variant, "x0": self.x0, "failed": bool(self.failed),
               "failure_time_s": self.failure_time, "timed_out": self.timed_out, "end_state": self.end, "hit": self.hit,
               "renders": self.renders,
               "wall_s": round(self.wall_s, 3)}
        if points:
            out["times"] = self.times.tolist()
            out["states"] = self.states.tolist()
            out["controls"] = self.controls.tolist()
        return out


def outcome_words(failed: bool, failure_time: float | None, end: float, hit: str | None = None,
                  long: bool = False) -> str:
    """A rollout's end in words (`end`: the time of its last step); failed without a failure time is
    a brat run that timed out."""
    if failed and failure_time is None:
        return f"does not reach the goal within {end:.1f} s"
    if failed:
        return f"fails at t={failure_time:.1f} s" + (f" ({hit})" if hit else "")
    return "stays safe" if long else "safe"


def is_image(obs) -> bool:
    a = np.asarray(obs)
    return (a.ndim == 3 and a.shape[-1] in (1, 3, 4) and a.shape[0] >= 8 and a.shape[1] >= 8) or \
        (a.ndim == 2 and min(a.shape) >= 8)


def to_rgb(obs) -> np.ndarray:
    a = np.asarray(obs)
    if a.dtype != np.uint8:
        a = np.clip(a * (255.0 if a.max() <= 1.0 else 1.0), 0, 255).astype(np.uint8)
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, axis=-1)
    if a.shape[-1] == 1:
        a = np.repeat(a, 3, axis=-1)
    return a[..., :3]


class CountingSensor:
    """Wraps a sensor: counts the observations it renders and optionally modifies each one."""

    def __init__(self, inner, modify=None):
        self.inner, self.modify, self.renders = inner, modify, 0
        self.removed: tuple[str, ...] = ()  # scene parts left out of every render (contracts.SceneParts)
        self.images: bool | None = None  # whether its observations are images (known from the first)

    def observe(self, states: np.ndarray) -> np.ndarray:
        if self.removed:
            obs = self.inner.scene_parts().observe_without(states, self.removed)
        else:
            obs = self.inner.observe(states)
        self.renders += int(np.asarray(states).shape[0])
        if self.images is None and len(obs):
            self.images = is_image(np.asarray(obs)[0])
        if self.modify is not None:
            obs = self.modify(obs, states)
        return obs

    def close(self) -> None:
        self.inner.close()

    def __getattr__(self, name):
        return getattr(self.inner, name)


def open_loop(variant, modify=None) -> tuple[ClosedLoop, CountingSensor]:
    loop = ClosedLoop(variant)
    counter = CountingSensor(loop.sensor, modify)
    loop.sensor = counter
    return loop, counter


def simulate(variant, x0: np.ndarray, horizon: float | None = None, dt: float = DEFAULT_DT, frames: int = 8,
             modify=None, loop: tuple | None = None, keep_all_frames: bool = False) -> list[Trajectory]:
    """One rollout per row of x0 [K, n] with `variant`'s sensor and policy (control held per frame).

    Keeps `frames` evenly spaced camera images per trajectory (all of them with keep_all_frames)."""
    horizon = variant.spec.analysis.horizon if horizon is None else horizon
    x0 = np.atleast_2d(np.asarray(x0, dtype=np.float64))
    own = loop is None
    cl, counter = open_loop(variant, modify) if own else loop
    before = counter.renders
    t0 = time.perf_counter()
    try:
        ro = cl.rollout(x0, horizon, dt, keep_observations=True, hold=True)
        hits = cl.sets.hits(ro)
    finally:
        if own:
            cl.close()
    wall = time.perf_counter() - t0
    renders = counter.renders - before
    names = tuple(variant.system.states)
    out = []
    for b in range(x0.shape[0]):
        ft = float(ro.failure_time[b]) if np.isfinite(ro.failure_time[b]) else None
        traj = Trajectory(variant.name, names, ro.times, ro.states[:, b], ro.controls[:, b], bool(ro.failed[b]), ft,
                          renders=renders // x0.shape[0], wall_s=wall / x0.shape[0], hit=hits[b])
        obs = ro.observations or []
        if obs and is_image(np.asarray(obs[0])[b]):
            last = min(len(obs) - 1, traj.index_end)
            if keep_all_frames:
                pick = range(last + 1)
            else:
                pick = sorted(set(np.linspace(0, last, max(1, min(frames, last + 1))).round().astype(int).tolist()))
            traj.frames = [(float(ro.times[i]), to_rgb(np.asarray(obs[i])[b])) for i in pick]
        out.append(traj)
    return out


@dataclass(frozen=True)
class SimulateJob:
    """`simulate` as an executor's job (`RayExecutor.map`): a task is (index, (variant number, x0)),
    one batch rolled out whole with the variant's closed loop on a worker, as `simulate` does here;
    its result (index, (trajectories, renders)). A cluster's pre-flight checks each variant."""

    jobs: tuple  # the Variants (each has the system and plugins a node check builds)
    dt: float = DEFAULT_DT
    frames: int = 8

    def worker(self, rank: int | None = None) -> "_SimulateWorker":
        return _SimulateWorker(self, rank)


class _SimulateWorker:
    def __init__(self, job: SimulateJob, rank: int | None):
        from ..core.sampling.worker import settle_rollout_worker

        settle_rollout_worker(rank)
        self.job, self.loops = job, {}

    def run(self, task):
        index, (j, x0) = task
        if j not in self.loops:
            self.loops[j] = open_loop(self.job.jobs[j])
        before = self.loops[j][1].renders
        trajs = simulate(self.job.jobs[j], x0, dt=self.job.dt, frames=self.job.frames, loop=self.loops[j])
        return index, (trajs, self.loops[j][1].renders - before)

    def close(self) -> float:
        from ..core.sampling.worker import peak_rss_mb

        for loop, _ in self.loops.values():
            loop.close()
        self.loops = {}
        return peak_rss_mb()


def simulate_on(executor, batches: list[tuple], dt: float = DEFAULT_DT, frames: int = 8) -> tuple[list, int]:
    """`simulate` for each (variant, x0) of `batches`, each batch one task on `executor`'s workers:
    the trajectories of each, in order, and the renders they made."""
    variants = list({id(v): v for v, _ in batches}.values())
    job = SimulateJob(tuple(variants), dt, frames)
    tasks = [(i, (next(k for k, u in enumerate(variants) if u is v), np.atleast_2d(np.asarray(x0, np.float64))))
             for i, (v, x0) in enumerate(batches)]
    out: list = [None] * len(batches)
    renders = [0]

    def done(i, result) -> None:
        # a copy: Ray hands back large arrays (the frames) as views of its object store, which are
        # overwritten once the executor disconnects (seen: a first round's states became the second's)
        out[i], r = copy.deepcopy(result)
        renders[0] += r

    executor.map(job, tasks, done)
    return out, renders[0]


def topdown_axes(variant=None, grid=None) -> tuple[str, str]:
    """The plane to draw trajectories on: the sensor's pose position (its `pose_states()`, x and y),
    else the first two states with the same unit, else the first two."""
    names = tuple(grid.names if grid is not None else variant.system.states)
    if variant is not None:
        pose = tuple(variant.sensor.registration.cls.pose_states(variant.sensor.config))
        if len(pose) >= 2 and pose[0] in names and pose[1] in names:
            return pose[0], pose[1]
    if grid is not None:
        for i, a in enumerate(grid.axes):
            for b in grid.axes[i + 1:]:
                if a.unit and a.unit == b.unit:
                    return a.name, b.name
    if len(names) < 2:  # a one-state system: its state against itself (time is not a state)
        return names[0], names[0]
    return names[0], names[1]

"""Sampling the closed-loop field: observe -> encode -> act -> f(x, u) at every node of the sample grid.

States are grouped by the sensor's `depends_on` dimensions (the "pose"), so each distinct pose is
rendered once and its features serve every state that shares it. Work is cut into batches of whole
poses; workers each own their sensor, policy and dynamics, pinned to a core of their own.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import multiprocessing.util as mp_util
import os
import sys
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .contracts import System
from .errors import UserError
from .grid import Grid


@dataclass(frozen=True)
class Plan:
    """How the sample grid is cut: pose dims (rendered) x rest dims (reusing the pose's image)."""

    grid: Grid
    pose_dims: tuple[str, ...]
    rest_dims: tuple[str, ...]
    poses_per_batch: int

    @classmethod
    def make(cls, grid: Grid, depends_on: tuple[str, ...], batch_size: int) -> "Plan":
        pose = tuple(n for n in grid.names if n in depends_on)
        rest = tuple(n for n in grid.names if n not in depends_on)
        per_pose = math.prod(grid.axis(n).points for n in rest)
        return cls(grid, pose, rest, max(1, batch_size // per_pose))

    @property
    def pose_grid(self) -> Grid:
        return self.grid.sub(self.pose_dims)

    @property
    def rest_grid(self) -> Grid:
        return self.grid.sub(self.rest_dims)

    @property
    def n_poses(self) -> int:
        return self.pose_grid.size if self.pose_dims else 1

    @property
    def per_pose(self) -> int:
        return self.rest_grid.size if self.rest_dims else 1

    @property
    def n_batches(self) -> int:
        return math.ceil(self.n_poses / self.poses_per_batch)

    def rows(self, batch: int) -> slice:
        start = batch * self.poses_per_batch
        return slice(start, min(start + self.poses_per_batch, self.n_poses))

    def batch_states(self, batch: int) -> tuple[np.ndarray, np.ndarray]:
        """(pose states [b, k], full states [b * per_pose, n] in the grid's state order)."""
        rows = self.rows(batch)
        poses = self.pose_grid.states(rows.start, rows.stop) if self.pose_dims else np.zeros((1, 0))
        rest = self.rest_grid.states() if self.rest_dims else np.zeros((1, 0))
        b, r = poses.shape[0], rest.shape[0]
        full = np.empty((b * r, self.grid.ndim))
        for d, name in enumerate(self.grid.names):
            if name in self.pose_dims:
                full[:, d] = np.repeat(poses[:, self.pose_dims.index(name)], r)
            else:
                full[:, d] = np.tile(rest[:, self.rest_dims.index(name)], b)
        return poses, full

    def to_grid(self, values: np.ndarray) -> np.ndarray:
        """[poses, per_pose, ...] in pose-major order -> grid-shaped [*grid.shape, ...]."""
        pose_shape = tuple(self.grid.axis(n).points for n in self.pose_dims)
        rest_shape = tuple(self.grid.axis(n).points for n in self.rest_dims)
        trailing = values.shape[2:]
        arr = values.reshape(pose_shape + rest_shape + trailing)
        order = self.pose_dims + self.rest_dims
        perm = [order.index(n) for n in self.grid.names] + list(range(len(order), arr.ndim))
        return np.ascontiguousarray(np.transpose(arr, perm))


@dataclass(frozen=True)
class Recipe:
    """What a worker needs to build its own plugins: picklable, no live objects."""

    system: System
    dynamics: object
    sensor: object
    policy: object
    plan: Plan


class Pipeline:
    """One worker's sensor, policy and dynamics."""

    def __init__(self, recipe: Recipe):
        self.recipe = recipe
        self.sensor = recipe.sensor.create(recipe.system)
        self.policy = recipe.policy.create(recipe.system)
        self.dynamics = recipe.dynamics.create(recipe.system)

    def run(self, batch: int):
        plan, system = self.recipe.plan, self.recipe.system
        poses, states = plan.batch_states(batch)
        observations = self.sensor.observe(poses)
        features = self.policy.encode(observations)
        if plan.per_pose > 1:
            features = np.repeat(np.asarray(features), plan.per_pose, axis=0)
        action = self.policy.act(features, states)
        controls = np.asarray(action.controls, dtype=np.float64).reshape(states.shape[0], len(system.controls))
        field = np.asarray(self.dynamics.f(states, controls), dtype=np.float64).reshape(states.shape)
        _check_finite(states, system, controls=controls, field=field)
        b = poses.shape[0]
        diagnostics = {k: np.asarray(v, dtype=np.float64).reshape(b, plan.per_pose) for k, v in action.diagnostics.items()}
        return (batch, field.reshape(b, plan.per_pose, -1), controls.reshape(b, plan.per_pose, -1), diagnostics)

    def close(self) -> None:
        for plugin in (self.sensor, self.policy, self.dynamics):
            plugin.close()


def _check_finite(states: np.ndarray, system: System, **arrays: np.ndarray) -> None:
    for what, values in arrays.items():
        bad = ~np.isfinite(values).all(axis=1)
        if bad.any():
            shown = "; ".join(
                ", ".join(f"{n}={v:g}" for n, v in zip(system.states, s)) for s in states[bad][:3]
            )
            source = "the policy" if what == "controls" else "the dynamics"
            raise UserError(
                f"{source} returned NaN or infinity at {int(bad.sum())} state(s), e.g. at {shown}; "
                "check the expressions and the grid's ranges there"
            )


# --- workers -------------------------------------------------------------------------------

_pipeline: Pipeline | None = None


def pin_to_core(index: int) -> None:
    """Pin this process to one core: renderers sharing cores ran several times slower."""
    try:
        cores = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cores[index % len(cores)]})
    except (AttributeError, OSError):
        pass


def _init_worker(recipe: Recipe, counter) -> None:
    global _pipeline
    with counter.get_lock():
        index = counter.value
        counter.value += 1
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    pin_to_core(index)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)
    _pipeline = Pipeline(recipe)
    # Close the worker's plugins (renderers, files) when the pool shuts the process down.
    mp_util.Finalize(None, _pipeline.close, exitpriority=10)


def _run_batch(batch: int):
    assert _pipeline is not None
    return _pipeline.run(batch)


def run_batches(recipe: Recipe, batches: list[int], workers: int, on_result: Callable) -> None:
    """Sample `batches`, calling on_result(batch, field, controls, diagnostics) as each finishes."""
    if not batches:
        return
    if workers <= 1:
        before = _affinity()
        pin_to_core(0)
        try:
            import torch

            threads = torch.get_num_threads()
            torch.set_num_threads(1)
        except ImportError:  # pragma: no cover - torch is a dependency
            threads = None
        pipeline = Pipeline(recipe)
        try:
            for b in batches:
                on_result(*pipeline.run(b))
        finally:
            pipeline.close()
            if threads:
                torch.set_num_threads(threads)
            if before:
                os.sched_setaffinity(0, before)
        return
    ctx = mp.get_context("spawn")
    counter = ctx.Value("i", 0)
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker, initargs=(recipe, counter)) as pool:
        pending = iter(batches)
        running = set()
        try:
            for b in pending:
                running.add(pool.submit(_run_batch, b))
                if len(running) >= 2 * workers:
                    break
            while running:
                finished, running = wait(running, return_when=FIRST_COMPLETED)
                for fut in finished:
                    on_result(*fut.result())
                    nxt = next(pending, None)
                    if nxt is not None:
                        running.add(pool.submit(_run_batch, nxt))
        except BaseException:
            for fut in running:
                fut.cancel()
            raise


def _affinity():
    try:
        return os.sched_getaffinity(0)
    except (AttributeError, OSError):
        return None

"""One sampling worker: its own sensor, policy and dynamics, set up the same way wherever it runs.

The same `Worker` runs in this process (one worker), in a local worker process, and as a Ray actor;
only what the set-up may touch differs (pinning, the parent-death guard, Ctrl-C), and that is told
by arguments, not by copies of the set-up.
"""

from __future__ import annotations

import ctypes
import os
import resource
import signal
import sys
import threading
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from .. import plugin_outputs as outputs
from ..contracts import System
from ..errors import UserError
from .plan import Plan

PR_SET_PDEATHSIG = 1


@dataclass(frozen=True)
class Known:
    """A batch's poses that were sampled already (a coarser level's nodes): not rendered again."""

    mask: np.ndarray  # [b] bool, in the batch's pose order
    field: np.ndarray  # [k, per_pose, n] for the k poses of the mask
    controls: np.ndarray  # [k, per_pose, m]
    diagnostics: dict[str, np.ndarray]  # name -> [k, per_pose]


@dataclass(frozen=True)
class Recipe:
    """What a worker needs to build its own plugins: picklable, no live objects."""

    system: System
    dynamics: object
    sensor: object
    policy: object
    plan: Plan
    tasks: tuple[tuple[int, ...], ...] = ()  # task -> its tiles (none: task b is tile b)
    known: Mapping[int, Known] = field(default_factory=dict)  # tile -> its poses sampled already


class Pipeline:
    """One worker's sensor, policy and dynamics."""

    def __init__(self, recipe: Recipe):
        self.recipe = recipe
        self.sensor = recipe.sensor.create(recipe.system)
        self.policy = recipe.policy.create(recipe.system)
        self.dynamics = recipe.dynamics.create(recipe.system)

    def run(self, task: int):
        """(task, field, controls, diagnostics) for the task's tiles, their poses in tile order."""
        plan, recipe = self.recipe.plan, self.recipe
        tiles = recipe.tasks[task] if recipe.tasks else (task,)
        poses, states = plan.task_states(tiles)  # all the task's tiles at once
        known = [recipe.known[t] for t in tiles if t in recipe.known]
        if not known:
            return (task, *self.compute(poses, states))
        sizes = plan.sizes(tiles).tolist()
        mask = np.concatenate([recipe.known[t].mask if t in recipe.known else np.zeros(n, bool)
                               for t, n in zip(tiles, sizes)])
        todo = ~mask
        b, n = poses.shape[0], states.shape[1]
        field_ = np.empty((b, plan.per_pose, n))
        controls = np.empty((b, plan.per_pose, known[0].controls.shape[-1]))
        diagnostics = {k: np.empty((b, plan.per_pose)) for k in known[0].diagnostics}
        field_[mask] = np.concatenate([k.field for k in known])
        controls[mask] = np.concatenate([k.controls for k in known])
        for name in diagnostics:
            diagnostics[name][mask] = np.concatenate([k.diagnostics[name] for k in known])
        if todo.any():
            f, u, d = self.compute(poses[todo], states.reshape(b, plan.per_pose, n)[todo].reshape(-1, n))
            field_[todo], controls[todo] = f, u
            for k, v in d.items():
                diagnostics[k][todo] = v
        return task, field_, controls, diagnostics

    def compute(self, poses: np.ndarray, states: np.ndarray):
        """(field [b, per_pose, n], controls [b, per_pose, m], diagnostics {name: [b, per_pose]})."""
        plan, system, recipe = self.recipe.plan, self.recipe.system, self.recipe
        b, n = poses.shape[0], states.shape[0]
        sensor, policy = f"sensor {recipe.sensor.name!r}", f"policy {recipe.policy.name!r}"
        observations = outputs.batch(self.sensor.observe(poses), b, f"{sensor} observe()", "observations")
        features = outputs.batch(self.policy.encode(observations), b, f"{policy} encode()", "features")
        del observations  # the images are the largest thing a batch holds; do not carry them to the next
        if plan.per_pose > 1:
            features = np.repeat(np.asarray(features), plan.per_pose, axis=0)
        controls, diagnostics = outputs.controls(self.policy.act(features, states), n, len(system.controls), policy)
        field = outputs.derivatives(self.dynamics.f(states, controls), n, states.shape[1],
                                    f"dynamics {recipe.dynamics.name!r}")
        _check_finite(states, system, controls=controls, field=field)
        diagnostics = {k: v.reshape(b, plan.per_pose) for k, v in diagnostics.items()}
        return field.reshape(b, plan.per_pose, -1), controls.reshape(b, plan.per_pose, -1), diagnostics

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


class Worker:
    """Set-up (core pinning, one thread) and the pipeline; close() undoes what set-up changed.

    `pin`: pin to core `index` (renderers sharing cores ran several times slower). Not on the light
    path (`Plan.light`): nothing renders, and on a shared machine every run's worker 0 pinned to
    the same core made a state sensor's field several times slower.
    `parent`: the pid of the process that waits for this one: exit when it dies, so a killed run
    leaves no worker behind.
    """

    def __init__(self, recipe: Recipe, index: int = 0, pin: bool = True, parent: int | None = None):
        if parent is not None:
            exit_with_parent(parent)
        self._affinity = _affinity()
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        if pin:
            pin_to_core(index)
        self.pipeline = Pipeline(recipe)
        # One thread per worker: the workers already fill the cores. Only if a plugin uses torch,
        # which costs a second to import where nothing needs it.
        self._threads = _torch_threads(1) if "torch" in sys.modules else None

    def run(self, batch: int):
        return self.pipeline.run(batch)

    def close(self) -> float:
        """Close the plugins, restore threads and affinity; the peak resident memory in MB."""
        try:
            self.pipeline.close()
        finally:
            if self._threads:
                _torch_threads(self._threads)
            if self._affinity:
                os.sched_setaffinity(0, self._affinity)
        return peak_rss_mb()


def exit_with_parent(parent: int) -> None:
    """Die with `parent`: the kernel's parent-death signal where there is one, else a watching thread."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl")
        guarded = True
    except (OSError, AttributeError):
        guarded = False
    if os.getppid() != parent:  # it died before the signal was asked for
        os._exit(1)
    if not guarded:
        def watch() -> None:
            while os.getppid() == parent:
                threading.Event().wait(1.0)
            os._exit(1)

        threading.Thread(target=watch, daemon=True, name="visreach-parent-watch").start()


def pin_to_core(index: int) -> None:
    """Pin this process to one core of those it may use."""
    try:
        cores = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cores[index % len(cores)]})
    except (AttributeError, OSError):
        pass


def settle_rollout_worker(rank: int | None) -> None:
    """A rollout worker among others on this machine (`rank` not None): its own core before a renderer
    starts, and one torch thread where torch is loaded (the other workers fill the other cores)."""
    if rank is None:
        return
    pin_to_core(rank)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)
    else:  # torch imported later (by a policy plugin) reads this once, at import, and keeps to one thread
        os.environ["OMP_NUM_THREADS"] = "1"


def peak_rss_mb() -> float:
    """This process's peak resident set size, in MB (Linux reports kB, macOS bytes)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (1 << 20) if sys.platform == "darwin" else peak / 1024


def _torch_threads(n: int) -> int:
    """Set torch's intra-op threads to n; the number it had."""
    torch = sys.modules["torch"]
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    return before


def _affinity():
    try:
        return os.sched_getaffinity(0)
    except (AttributeError, OSError):
        return None

"""The main job: resolved spec -> sampled fields -> solved tubes -> results on disk."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .errors import UserError
from .grid import Grid
from .loader import LoadedSpec, Variant
from .problem import Problem, Solution
from .progress import Reporter
from .sampling import Plan, Recipe, run_batches
from .sets import ProblemSets
from .store import FieldStore, field_key

Log = Callable[[str], None]


@dataclass
class VariantResult:
    variant: Variant
    sampled: dict[str, np.ndarray]  # grid-shaped on the sample grid
    target: np.ndarray
    obstacle: np.ndarray | None
    solution: Solution
    failing: np.ndarray
    timings: dict[str, float] = field(default_factory=dict)
    reused_field: bool = False
    store_path: Path | None = None

    @property
    def volume_fraction(self) -> float:
        return float(self.failing.mean())


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def field_material(variant: Variant) -> dict:
    """Everything the sampled field depends on, and nothing it does not (horizon, solver, sets)."""
    plugins = {}
    for kind in ("dynamics", "sensor", "policy"):
        choice = variant.plugins[kind]
        plugins[kind] = {"type": choice.name, "version": choice.registration.version,
                         "config": choice.config.model_dump(mode="json")}
    s = variant.system
    return {
        "grid": [(a.name, a.lo, a.hi, a.points, a.periodic) for a in variant.sample_grid.axes],
        "states": s.states, "controls": s.controls, "parameters": dict(s.parameters),
        "dynamics_expressions": dict(s.dynamics), "depends_on": s.depends_on,
        **plugins,
    }


@dataclass(frozen=True)
class Executor:
    """Where sampling runs: `local` (a process pool on this machine) or `ray` (a Ray cluster)."""

    kind: str = "local"
    workers: int | None = None
    address: str | None = None
    gpus_per_worker: float = 0.0

    def run(self, recipe: Recipe, batches: list[int], on_result) -> None:
        if self.kind == "ray":
            from .ray_executor import run_batches_ray

            run_batches_ray(recipe, batches, self.n_workers, on_result, self.address, self.gpus_per_worker)
        else:
            run_batches(recipe, batches, self.n_workers, on_result)

    @property
    def n_workers(self) -> int:
        return self.workers or default_workers()


def sample_field(variant: Variant, out: Path, executor: "Executor | int", reporter: Reporter, log: Log) -> tuple[dict, bool, Path]:
    executor = executor if isinstance(executor, Executor) else Executor(workers=executor)
    plan = Plan.make(variant.sample_grid, variant.system.depends_on, variant.spec.analysis.batch_size)
    # The batch layout is part of the key: it fixes how the store file is cut.
    material = dict(field_material(variant), layout=(plan.poses_per_batch, plan.n_batches))
    key, material = field_key(material, variant.system.spec_dir)
    diagnostics = variant.policy.registration.cls.diagnostics_for(variant.policy.config)
    store = FieldStore.open(out / "fields", key, material, plan.n_batches, (plan.n_poses, plan.per_pose),
                            variant.grid.ndim, len(variant.system.controls), diagnostics)
    done = store.done()
    todo = [b for b in range(plan.n_batches) if not done[b]]
    reused = not todo
    if reused:
        log(f"[{variant.name}] field reused from {store.path}")
    else:
        if done.any():
            log(f"[{variant.name}] resuming: {int(done.sum())} of {plan.n_batches} batches already stored")
        renders = plan.n_poses
        where = f" on Ray{' at ' + executor.address if executor.address else ''}" if executor.kind == "ray" else ""
        log(f"[{variant.name}] sampling {variant.sample_grid.size:,} states ({renders:,} observations) "
            f"with {executor.n_workers} worker(s){where}")
        recipe = Recipe(variant.system, variant.dynamics, variant.sensor, variant.policy, plan)
        total = variant.sample_grid.size
        with reporter.task(f"sampling {variant.name}", total=total, unit="states",
                           completed=int(done.sum()) * plan.poses_per_batch * plan.per_pose) as advance, \
                store.writer() as fh:
            def on_result(batch, f, u, diag):
                rows = plan.rows(batch)
                store.write(fh, batch, rows, f, u, diag)
                advance(f.shape[0] * f.shape[1])

            executor.run(recipe, todo, on_result)
    raw = store.read()
    return {k: plan.to_grid(v) for k, v in raw.items()}, reused, store.path


def level_functions(variant: Variant, grid: Grid) -> tuple[np.ndarray, np.ndarray | None]:
    sets = ProblemSets.of(variant)
    target = ProblemSets.on_grid(sets.target, grid)
    return target, ProblemSets.on_grid(sets.obstacle, grid) if sets.obstacle else None


def solve_variant(variant: Variant, sampled: dict, reporter: Reporter) -> tuple[Solution, np.ndarray, np.ndarray | None]:
    grid = variant.grid
    field_on_grid = variant.sample_grid.resample(sampled["field"], grid)
    target, obstacle = level_functions(variant, grid)
    analysis = variant.spec.analysis
    if not (target <= 0).any():
        which, text = ("goal", variant.spec.goal) if analysis.type == "brat" else ("failure", variant.spec.failure)
        raise UserError(f"{which}: the set {text!r} holds no node of the grid, so the tube would be "
                        "empty; check the condition and the grid's ranges (system.states)")
    problem = Problem(grid=grid, field=field_on_grid, mode=analysis.type, target=target, horizon=analysis.horizon,
                      obstacle=obstacle, output_times=tuple(analysis.output_times))
    solver = variant.solver.create(variant.system)
    try:
        with reporter.task(f"solving {variant.name}", total=analysis.horizon, unit="s") as advance:
            reached = [0.0]

            def progress(t: float) -> None:
                advance(t - reached[0])
                reached[0] = t

            solution = solver.solve(problem, progress)
    finally:
        solver.close()
    return solution, target, obstacle


def verify(loaded: LoadedSpec, out: Path, workers: int | None = None, variants: list[str] | None = None,
           reporter: Reporter | None = None, log: Log = print,
           executor: Executor | None = None) -> list[VariantResult]:
    """Sample, solve and write results.h5 and summary.json; figures and the report are applications'."""
    from .results import write_results

    reporter = reporter or Reporter(enabled=False)
    executor = executor or Executor(workers=workers)
    out.mkdir(parents=True, exist_ok=True)
    chosen = [loaded.variants[v] for v in (variants or loaded.variants)]
    results = []
    for variant in chosen:
        t0 = time.perf_counter()
        sampled, reused, store_path = sample_field(variant, out, executor, reporter, log)
        t1 = time.perf_counter()
        solution, target, obstacle = solve_variant(variant, sampled, reporter)
        t2 = time.perf_counter()
        failing = solution.failing(variant.spec.analysis.type)
        result = VariantResult(variant, sampled, target, obstacle, solution, failing,
                               {"sampling_s": t1 - t0, "solve_s": t2 - t1}, reused, store_path)
        log(f"[{variant.name}] tube volume {result.volume_fraction:.2%} of the grid; solve stopped at "
            f"t={solution.time:g} s ({solution.stop_reason}, {solution.steps} steps) "
            f"in {t2 - t1:.1f} s; sampling {t1 - t0:.1f} s")
        results.append(result)
    write_results(loaded, results, out)
    return results

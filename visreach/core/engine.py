"""The main job: resolved spec -> sampled fields -> solved tubes -> results on disk."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .errors import UserError
from .files import disk_errors
from .grid import Grid
from .loader import LoadedSpec, Variant
from .problem import Problem, Solution
from .progress import Reporter
from .sampling import Executor, LocalExecutor, Plan, Recipe
from .sampling.identity import FieldId
from .sets import ProblemSets
from .store import FieldStore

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


def sample_field(variant: Variant, out: Path, executor: "Executor | int | None", reporter: Reporter,
                 log: Log) -> tuple[dict, bool, Path]:
    if not hasattr(executor, "run"):
        executor = LocalExecutor(workers=executor)
    plan = Plan.make(variant.sample_grid, variant.system.depends_on, variant.spec.analysis.batch_size)
    fid = FieldId.of(variant, plan)
    diagnostics = variant.policy.registration.cls.diagnostics_for(variant.policy.config)
    note = lambda m: log(f"[{variant.name}] {m}")  # noqa: E731
    store = FieldStore.open(out / "fields", fid, plan, variant.grid.ndim, len(variant.system.controls),
                            diagnostics, note)
    done = store.done(note)
    todo = [b for b in range(plan.n_batches) if not done[b]]
    reused = not todo
    if reused:
        note(f"field reused from {store.path}")
    else:
        if done.any():
            note(f"resuming: {int(done.sum())} of {plan.n_batches} batches already stored")
        note(f"sampling {variant.sample_grid.size:,} states ({plan.n_poses:,} observations) "
             f"with {executor.n_workers} worker(s){executor.where}")
        if getattr(variant.sensor.registration.cls, "renders", False):
            note("starting renderer (first picture compiles shaders)")
        recipe = Recipe(variant.system, variant.dynamics, variant.sensor, variant.policy, plan)
        stored = sum(plan.rows(b).stop - plan.rows(b).start for b in np.flatnonzero(done)) * plan.per_pose
        with reporter.task(f"sampling {variant.name}", total=variant.sample_grid.size, unit="states",
                           completed=stored) as advance, store.writer() as fh:
            def on_result(batch, f, u, diag):
                store.write(fh, batch, f, u, diag)
                advance(f.shape[0] * f.shape[1])

            executor.run(recipe, todo, on_result)
    raw = store.read()
    return {k: plan.to_grid(v) for k, v in raw.items()}, reused, store.path


def level_functions(variant: Variant, grid: Grid) -> tuple[np.ndarray, np.ndarray | None]:
    with ProblemSets.of(variant) as sets:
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
    executor = executor or LocalExecutor(workers=workers)
    with disk_errors(out):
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

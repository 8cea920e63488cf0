"""The main job: resolved spec -> sampled fields -> solved tubes -> results on disk."""

from __future__ import annotations

import time
from contextlib import nullcontext
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from .errors import UserError
from .files import disk_errors
from .grid import Grid
from .horizon import describe as describe_horizon
from .horizon import extension, horizon_check
from .loader import LoadedSpec, Variant
from .problem import Problem, Solution, checked
from .progress import Reporter
from .sampling import Executor, LocalExecutor, Plan, Recipe
from .sampling.plan import is_light
from .sampling.adaptive import Levels, batches_near, boundary, combine, jumps, known_poses, marked_states
from .sampling.identity import FieldId
from .sets import ProblemSets
from .store import FieldStore

Log = Callable[[str], None]
# Solves per adaptive level at most: the band follows the boundary this many times within a level.
MAX_ROUNDS = 4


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
    levels: list[dict] = field(default_factory=list)  # adaptive sampling: one entry per level

    @property
    def volume_fraction(self) -> float:
        return float(self.failing.mean())


def make_plan(variant: Variant, grid: Grid) -> Plan:
    """How `grid` is cut for this variant's sensor (the light path for one that renders nothing)."""
    sensor, analysis = variant.sensor, variant.spec.analysis
    return Plan.make(grid, variant.system.depends_on, analysis.batch_size,
                     light=is_light(sensor.registration.cls, sensor.config, variant.system),
                     bands=analysis.sampling.mode == "adaptive")


def sample_field(variant: Variant, out: Path, executor: "Executor | int | None", reporter: Reporter,
                 log: Log) -> tuple[dict, bool, Path]:
    """The whole field on the variant's sample grid: (grid-shaped arrays, reused, store path)."""
    sampled = sample_batches(variant, variant.sample_grid, None, out, executor, reporter, log)
    return sampled.arrays, sampled.rendered == 0, sampled.store


@dataclass(frozen=True)
class Sampled:
    arrays: dict[str, np.ndarray]  # grid-shaped; NaN where a batch was not asked for
    store: Path
    rendered: int  # observations made now
    stored: int  # observations stored for this grid in all
    copies: int = 0  # of the stored, how many are a coarser level's nodes (copied, not rendered)


def sample_batches(variant: Variant, grid: Grid, wanted: list[int] | None, out: Path, executor, reporter: Reporter,
                   log: Log, coarser: list | None = None, first: bool = True) -> Sampled:
    """Sample the `wanted` batches (all: None) of `grid`, with the store's reuse and resume; poses
    that are nodes of a `coarser` level's grid (grid, arrays) it sampled are copied, not rendered.
    `first`: the variant's first call (later ones, adaptive levels, reuse its workers)."""
    if not hasattr(executor, "run"):
        executor = LocalExecutor(workers=executor)
    plan = make_plan(variant, grid)
    fid = FieldId.of(variant, plan)
    diagnostics = variant.policy.registration.cls.diagnostics_for(variant.policy.config)
    note = lambda m: log(f"[{variant.name}] {m}")  # noqa: E731
    store = FieldStore.open(out / "fields", fid, plan, variant.grid.ndim, len(variant.system.controls),
                            diagnostics, note)
    done = store.done(note)
    wanted = list(range(plan.n_batches)) if wanted is None else list(wanted)
    todo = [b for b in wanted if not done[b]]
    held = sorted(set(np.flatnonzero(done).tolist()) | set(todo))
    poses = lambda batches: int(plan.sizes(batches).sum())  # noqa: E731
    # The coarser nodes in every held batch: those of the batches to sample are copied now, those of
    # the others were copied when they were sampled.
    nested = known_poses(plan, coarser, held) if coarser else {}
    known = {b: nested[b] for b in todo if b in nested}
    copied = sum(int(k.mask.sum()) for k in known.values())
    observe = poses(todo) - copied
    states = observe * plan.per_pose
    total = poses(wanted) * plan.per_pose
    if not todo:
        note(f"field reused from {store.path}")
    else:
        if done[wanted].any() and first:
            note(f"resuming: {int(done[wanted].sum())} of {len(wanted)} batches already stored")
        tasks = plan.tasks(todo)
        recipe = Recipe(variant.system, variant.dynamics, variant.sensor, variant.policy, plan, tasks, known)
        workers = executor.workers_for(recipe, len(tasks)) if hasattr(executor, "workers_for") else executor.n_workers
        note(f"sampling {states:,} states ({observe:,} observations"
             + (f"; {copied:,} more copied from the coarser level" if copied else "")
             + f") with {workers} worker(s){executor.where}")
        if first and getattr(variant.sensor.registration.cls, "renders", False):
            note("starting renderer (first picture compiles shaders)")
        with reporter.task(f"sampling {variant.name}", total=total, unit="states", completed=total - states) as advance, \
                store.writer() as fh:
            def on_result(task, f, u, diag):
                store.write(fh, tasks[task], f, u, diag)
                advance((f.shape[0] - sum(int(known[b].mask.sum()) for b in tasks[task] if b in known)) * f.shape[1])

            if isinstance(executor, LocalExecutor):  # it may move a light field to its workers: it says so
                executor.run(recipe, list(range(len(tasks))), on_result, note=note)
            else:
                executor.run(recipe, list(range(len(tasks))), on_result)
    raw = store.read(complete=len(wanted) == plan.n_batches)
    copies = sum(int(k.mask.sum()) for k in nested.values())
    return Sampled({k: plan.to_grid(v) for k, v in raw.items()}, store.path, observe, poses(held), copies)


def verify_adaptive(variant: Variant, out: Path, executor, reporter: Reporter, log: Log) -> VariantResult:
    """Sample a coarse level, solve, refine near the boundary, solve again, until the tube settles.

    Within a level, the band is grown around the boundary of the latest solve until the level has
    sampled all of it (the boundary moves as the finer samples come in): so the final tube's
    boundary always lies in the finest level's samples, never where a coarse level's boundary was.
    """
    s = variant.spec.analysis.sampling
    mode = variant.spec.analysis.type
    levels = Levels.make(variant.grid, variant.sample_grid, s.start, s.max_levels)
    # The hierarchy is combined onto the finest level's grid (the spec's sample grid), which the
    # solve then interpolates onto its own grid as it does a uniform field.
    hierarchy, info, before, timings = [], [], None, {"sampling_s": 0.0, "solve_s": 0.0}
    with getattr(executor, "session", nullcontext)():  # the workers (and renderers) live through the levels
        for level, grid in enumerate(levels.grids):
            plan = make_plan(variant, grid)
            wanted: set[int] = set()
            rendered = rounds = 0
            while True:
                t0 = time.perf_counter()
                if level == 0:
                    new = set(range(plan.n_batches))
                else:
                    near = marked_states(boundary(solution.value, variant.grid), variant.grid)
                    coarser, arrays = hierarchy[level - 1]
                    if s.control_jump is not None and arrays["controls"].shape[-1]:
                        # Between neighbours of the level that sampled them: interpolation smooths a jump out.
                        jumped = jumps(arrays["controls"], coarser, s.control_jump)
                        near = np.concatenate([near, marked_states(jumped, coarser)])
                    new = set(batches_near(near, plan, s.band)) - wanted
                    if rounds and not new:
                        break
                wanted |= new
                sampled = sample_batches(variant, grid, sorted(wanted), out, executor, reporter, log, hierarchy[:level],
                                         first=not (level or rounds))
                hierarchy[level:] = [(grid, sampled.arrays)]
                field_ = combine(hierarchy, variant.sample_grid)
                t1 = time.perf_counter()
                solution, target, obstacle = solve_variant(variant, field_, reporter, check=False)
                timings["sampling_s"] += t1 - t0
                timings["solve_s"] += time.perf_counter() - t1
                rendered += sampled.rendered
                rounds += 1
                if level == 0 or rounds >= MAX_ROUNDS:
                    break
            failing = solution.failing(mode)
            changed = None if before is None else int((failing != before).sum())
            info.append({"level": level, "sample_grid": dict(zip(grid.names, grid.shape)),
                         "batches": len(wanted), "of_batches": plan.n_batches, "solves": rounds,
                         "observations": sampled.stored, "copies": sampled.copies, "rendered": rendered,
                         "tube_cells": int(failing.sum()), "tube_change_cells": changed,
                         "store": str(sampled.store)})
            log(f"[{variant.name}] level {level}: {' x '.join(map(str, grid.shape))} sample grid, "
                f"{sampled.stored:,} observations stored ({rendered:,} new, {len(wanted)} of {plan.n_batches} "
                f"tiles, {rounds} solve(s)); tube {failing.mean():.2%}"
                + ("" if changed is None else f", {changed:,} cells changed"))
            before = failing
            if changed == 0:
                break
    t1 = time.perf_counter()
    solution = check_horizon(variant, field_, solution, reporter)
    timings["solve_s"] += time.perf_counter() - t1
    result = VariantResult(variant, field_, target, obstacle, solution, failing, timings,
                           all(level["rendered"] == 0 for level in info), sampled.store, info)
    log(f"[{variant.name}] tube volume {result.volume_fraction:.2%} of the grid after {len(info)} level(s); "
        f"solves {timings['solve_s']:.1f} s; sampling {timings['sampling_s']:.1f} s")
    warning = describe_horizon(solution.info["horizon_check"], variant.name)
    if warning:
        log(warning)
    return result


def level_functions(variant: Variant, grid: Grid) -> tuple[np.ndarray, np.ndarray | None]:
    with ProblemSets.of(variant) as sets:
        target = ProblemSets.on_grid(sets.target, grid)
        return target, ProblemSets.on_grid(sets.obstacle, grid) if sets.obstacle else None


def _problem(variant: Variant, sampled: dict) -> Problem:
    grid = variant.grid
    field_on_grid = variant.sample_grid.resample(sampled["field"], grid)
    target, obstacle = level_functions(variant, grid)
    analysis = variant.spec.analysis
    if not (target <= 0).any():
        which, text = ("goal", variant.spec.goal) if analysis.type == "brat" else ("failure", variant.spec.failure)
        raise UserError(f"{which}: the set {text!r} holds no node of the grid, so the tube would be "
                        "empty; check the condition and the grid's ranges (system.states)")
    return Problem(grid=grid, field=field_on_grid, mode=analysis.type, target=target, horizon=analysis.horizon,
                   obstacle=obstacle, output_times=tuple(analysis.output_times))


def _solve(solver, problem: Problem, title: str, reporter: Reporter) -> Solution:
    with reporter.task(title, total=problem.horizon, unit="s") as advance:
        reached = [0.0]

        def progress(t: float) -> None:
            advance(t - reached[0])
            reached[0] = t

        return solved(solver, problem, progress)


def solved(solver, problem: Problem, progress=None) -> Solution:
    """The solver's answer, checked against the contract; an error raised inside it says whose it is."""
    name = getattr(type(solver), "name", type(solver).__name__)
    try:
        solution = solver.solve(problem, progress)
    except Exception as exc:
        if not isinstance(exc, UserError):
            exc.add_note(f"(raised inside solver plugin {name!r}, {type(solver).__module__})")
        raise
    return checked(solution, problem, name)


def solve_variant(variant: Variant, sampled: dict, reporter: Reporter,
                  check: bool = True) -> tuple[Solution, np.ndarray, np.ndarray | None]:
    """Solve the variant's problem on a sampled field; with `check`, the horizon check too (core.horizon),
    its record in the solution's info."""
    problem = _problem(variant, sampled)
    solver = variant.solver.create(variant.system)
    try:
        solution = _solve(solver, problem, f"solving {variant.name}", reporter)
        if check:
            solution = _checked(variant, solver, problem, solution, reporter)
    finally:
        solver.close()
    return solution, problem.target, problem.obstacle


def _checked(variant: Variant, solver, problem: Problem, solution: Solution, reporter: Reporter) -> Solution:
    fraction = variant.spec.analysis.horizon_check
    more = extension(problem, solution, fraction)
    extended = _solve(solver, more, f"checking {variant.name}'s horizon", reporter) if more is not None else None
    return replace(solution, info={**solution.info, "horizon_check": horizon_check(problem, solution, fraction, extended)})


def check_horizon(variant: Variant, sampled: dict, solution: Solution, reporter: Reporter) -> Solution:
    """`solution` (solved on `sampled`) with the horizon check's record added."""
    solver = variant.solver.create(variant.system)
    try:
        return _checked(variant, solver, _problem(variant, sampled), solution, reporter)
    finally:
        solver.close()


def verify(loaded: LoadedSpec, out: Path, workers: int | None = None, variants: list[str] | None = None,
           reporter: Reporter | None = None, log: Log = print,
           executor: Executor | None = None) -> list[VariantResult]:
    """Sample, solve and write results.h5 and summary.json; figures and the report are applications'."""
    from .results import kept_variants, write_results

    reporter = reporter or Reporter(enabled=False)
    executor = executor or LocalExecutor(workers=workers)
    names = list(dict.fromkeys(variants or loaded.variants))  # a variant named twice is solved once
    unknown = [v for v in names if v not in loaded.variants]
    if unknown:
        raise UserError(f"variants: no variant named {', '.join(map(str, unknown))} "
                        f"(variants: {', '.join(loaded.variants)})")
    # A verify of some variants into a run keeps the others: check now that they can be kept, not
    # after the sampling.
    kept_variants(loaded, out, names)
    with disk_errors(out):
        out.mkdir(parents=True, exist_ok=True)
    chosen = [loaded.variants[v] for v in names]
    results = []
    for variant in chosen:
        if variant.spec.analysis.sampling.mode == "adaptive":
            results.append(verify_adaptive(variant, out, executor, reporter, log))
            continue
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
        warning = describe_horizon(solution.info["horizon_check"], variant.name)
        if warning:
            log(warning)
        results.append(result)
    write_results(loaded, results, out)
    return results

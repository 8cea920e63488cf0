"""Conformance of solvers: `solve(problem, progress)` gives a Solution whose value, time, stop
reason, snapshots and progress make sense for the problem."""

from __future__ import annotations

import math
from typing import Iterable, Mapping

import numpy as np

from visreach.core.contracts import Solver, System
from visreach.core.problem import Problem, Solution

from .inputs import make_problem, make_system
from .report import Report
from .runner import ContractError, Kind, Run, as_array


class SolverKind(Kind):
    name = "solvers"
    method = "solve()"
    batched = False

    def run(self, plugin, inputs):
        problem: Problem = inputs["problem"]
        seen: list[float] = []
        solution = plugin.solve(problem, seen.append) if inputs.get("progress", True) else plugin.solve(problem)
        if not isinstance(solution, Solution):
            raise ContractError(f"solve() returned a {type(solution).__name__}, not a visreach.core.problem.Solution")
        out = {"value": as_array(solution.value, "the solution's value is"),
               "failing": np.asarray(solution.failing(problem.mode)),
               "time": np.asarray(float(solution.time)), "steps": np.asarray(int(solution.steps)),
               "stop_reason": np.asarray(str(solution.stop_reason)),
               "progress": np.asarray(seen, dtype=np.float64)}
        for t, snap in solution.snapshots.items():
            out[f"snapshots/{float(t)!r}"] = as_array(snap, f"the snapshot at t={t} is")
        return out

    def check_outputs(self, run: Run, out: dict, plugin) -> None:
        problem: Problem = run.inputs["problem"]
        value = out["value"]
        if value.shape != problem.grid.shape:
            run.fail("shapes", f"value has shape {value.shape}; expected the grid's {problem.grid.shape}")
        for t in problem.output_times:
            hit = [k for k in out if k.startswith("snapshots/") and math.isclose(float(k[10:]), t, abs_tol=1e-9)]
            if not hit:
                run.fail("semantics", f"no snapshot at output time {t} (snapshots: "
                         f"{sorted(k[10:] for k in out if k.startswith('snapshots/'))})")
            if out[hit[0]].shape != problem.grid.shape:
                run.fail("shapes", f"the snapshot at t={t} has shape {out[hit[0]].shape}")
        run.ok("shapes")
        if value.dtype.kind != "f":
            run.fail("dtypes", f"value has dtype {value.dtype}; give floating point")
        run.ok("dtypes")
        if not np.isfinite(value).all():
            run.fail("finite", f"value has {int((~np.isfinite(value)).sum())} non-finite node(s)")
        run.ok("finite")
        time, steps, reason = float(out["time"]), int(out["steps"]), str(out["stop_reason"])
        h = problem.horizon
        if reason not in ("horizon", "converged"):
            run.fail("semantics", f"stop_reason is {reason!r}; expected 'horizon' or 'converged'")
        if not 0 <= time <= h * (1 + 1e-9) + 1e-12:
            run.fail("semantics", f"time reached {time} lies outside [0, horizon={h}]")
        if reason == "horizon" and not math.isclose(time, h, rel_tol=1e-6, abs_tol=1e-9):
            run.fail("semantics", f"stop_reason 'horizon' but time reached is {time}, not {h}")
        if steps < 0:
            run.fail("semantics", f"steps is {steps}")
        progress = out["progress"]
        if progress.size and (np.any(np.diff(progress) < -1e-12) or progress.min() < -1e-12 or progress.max() > h * (1 + 1e-9)):
            run.fail("semantics", f"progress(t) was called with {progress.tolist()[:8]}...; t must grow "
                     f"within [0, {h}]")
        if problem.mode in ("brt",):
            failing = out["failing"].astype(bool)
            inside = problem.target <= 0
            if not failing[inside].all():
                run.fail("semantics", f"the tube misses {int((inside & ~failing).sum())} node(s) of the failure "
                         "set itself; a brt's value must stay <= the target level function")
        run.ok("semantics")


SOLVERS = SolverKind()


def check_solver(cls: type, config: Mapping | None, system: System | None = None, problem: Problem | None = None, *,
                 invalid: Iterable[Mapping] = (), instance: Solver | None = None, spawn: bool = True,
                 descriptions: bool = True, timeout: float = 600.0) -> Report:
    """Check a Solver class on `problem` (default `make_problem()`, whose System is the default here)."""
    problem = problem if problem is not None else make_problem()
    system = system if system is not None else make_system(states=problem.grid.names, controls=())
    return Run(SOLVERS, cls, config, system, {"problem": problem}, invalid, instance, spawn, descriptions,
               0.0, 0.0, timeout).go()

"""The doomed set: the states from which no control at all succeeds.

A closed-loop tube says where one controller fails; part of that may be lost for any controller
(a robot too fast, too close to a wall to stop). This solves the same problem (goal, obstacles,
horizon, grid) with an optimal-control Hamiltonian instead of the sampled field: for control-affine
dynamics with box bounds on the controls, min over the box of grad V . f(x, u) is attained at a
vertex, so the candidate fields are f(x, u) at the 2^m vertices, and the solver takes the best one at
every node (`Problem.choose`, docs/solver.md). For a brat the doomed states are those from which no
control reaches the goal without touching an obstacle; for a brt those from which none avoids the
failure set. Failures inside it are no controller's fault, vision's included.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from visreach.core.engine import solved
from visreach.core.errors import UserError
from visreach.core.grid import Grid
from visreach.core.loader import Variant
from visreach.core.problem import Problem
from visreach.core.sets import ProblemSets


@dataclass(frozen=True)
class DoomedSet:
    grid: Grid
    value: np.ndarray  # the optimal-control value on the grid
    mode: str
    info: Mapping = field(default_factory=dict)

    @property
    def mask(self) -> np.ndarray:
        """True where no control succeeds."""
        return self.value > 0 if self.mode == "brat" else self.value <= 0


def box_vertices(bounds: Sequence[tuple[float, float]]) -> np.ndarray:
    """The 2^m corners [2^m, m] of a box of controls (a bound with lo == hi counts once)."""
    sides = [sorted({float(lo), float(hi)}) for lo, hi in bounds]
    return np.array(list(itertools.product(*sides)), dtype=np.float64)


def candidate_fields(variant: Variant, bounds: Mapping[str, tuple[float, float]], grid: Grid | None = None,
                     saturate: Sequence[str] = ()) -> np.ndarray:
    """f(x, u) at every node for each vertex u of the box: [K, *grid.shape, n].

    States named in `saturate` are held in their grid range, as a clipped speed is: at the lower
    (upper) end their derivative cannot be negative (positive)."""
    grid = grid or variant.grid
    system = variant.system
    missing = [c for c in system.controls if c not in bounds]
    if missing or set(bounds) - set(system.controls):
        raise UserError(f"doomed set: give bounds for exactly the controls {', '.join(system.controls)} "
                        f"(got {', '.join(bounds) or 'none'})")
    for name, (lo, hi) in bounds.items():
        if not lo <= hi:
            raise UserError(f"doomed set: the bounds of {name} are [{lo}, {hi}]; the lower must not exceed the upper")
    vertices = box_vertices([bounds[c] for c in system.controls])
    nodes = np.stack([c.reshape(-1) for c in np.meshgrid(*grid.coordinates, indexing="ij")], axis=1)
    dynamics = variant.dynamics.create(system)
    try:
        out = np.empty((len(vertices),) + grid.shape + (len(system.states),))
        for k, u in enumerate(vertices):
            f = np.asarray(dynamics.f(nodes, np.broadcast_to(u, (len(nodes), len(u)))), dtype=np.float64)
            for name in saturate:
                i = system.states.index(name)
                axis = grid.axes[i]
                f[:, i] = np.where(nodes[:, i] <= axis.lo, np.maximum(f[:, i], 0.0), f[:, i])
                f[:, i] = np.where(nodes[:, i] >= axis.hi, np.minimum(f[:, i], 0.0), f[:, i])
            out[k] = f.reshape(grid.shape + (len(system.states),))
    finally:
        dynamics.close()
    return out


def doomed_set(variant: Variant, bounds: Mapping[str, tuple[float, float]], saturate: Sequence[str] = (),
               grid: Grid | None = None, progress=None, avoid_only: bool = False,
               horizon: float | None = None) -> DoomedSet:
    """Solve the variant's problem for the best control in `bounds` (one [lo, hi] per control).

    avoid_only (brat): the states from which no control avoids the obstacles for the horizon (too
    fast towards a wall), a BRT of the obstacles that needs no goal; the full question (no control
    reaches the goal) also loses every state that the grid cannot resolve a path from. `horizon`
    replaces the spec's (a robot that has stopped stays safe, so the avoid set settles early)."""
    grid = grid or variant.grid
    sets = ProblemSets.of(variant)
    analysis = variant.spec.analysis
    mode = analysis.type
    target = ProblemSets.on_grid(sets.target, grid)
    obstacle = ProblemSets.on_grid(sets.obstacle, grid) if sets.obstacle else None
    if avoid_only:
        if mode != "brat" or obstacle is None:
            raise UserError("doomed set: avoid_only needs a brat with obstacles")
        mode, target, obstacle = "brt", obstacle, None
    fields = candidate_fields(variant, bounds, grid, saturate)
    # a brat asks whether some control reaches the goal; a brt of a failure set whether some avoids it
    choose = "min" if mode == "brat" else "max"
    problem = Problem(grid=grid, field=fields, mode=mode, target=target,
                      horizon=analysis.horizon if horizon is None else float(horizon),
                      obstacle=obstacle, choose=choose)
    del fields
    solver = variant.solver.create(variant.system)
    try:
        solution = solved(solver, problem, progress)
    finally:
        solver.close()
    return DoomedSet(grid, solution.value, mode, {**solution.info, "bounds": dict(bounds), "steps": solution.steps})

"""What a solver is given and what it gives back."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import math

import numpy as np

from .errors import UserError
from .grid import Grid

Mode = Literal["brt", "brs", "brat"]


@dataclass(frozen=True)
class Problem:
    """A closed-loop reachability problem on a grid.

    `field` is f(x, pi(x)) at every node, shape grid.shape + (ndim,), already on the solve grid.
    `target` is the level function of the failure set (brt/brs) or of the goal (brat): <= 0 inside.
    `obstacle` (brat only) is <= 0 inside the obstacles.
    `choose` ("min" or "max") makes it an optimal-control problem: `field` then holds K candidate
    fields, shape (K,) + grid.shape + (ndim,) (e.g. f(x, u) at the vertices of a box of controls,
    which is exact for control-affine dynamics), and the Hamiltonian is min_k (max_k) grad V . f_k:
    "min" asks whether some control reaches the target, "max" whether some control avoids it.
    """

    grid: Grid
    field: np.ndarray
    mode: Mode
    target: np.ndarray
    horizon: float
    obstacle: np.ndarray | None = None
    output_times: tuple[float, ...] = ()
    choose: Literal["min", "max"] | None = None

    def check(self) -> None:
        """Raise a UserError naming what is wrong: shapes that do not fit the grid, non-finite values, a bad
        mode or choice, output times outside the horizon. Every solver calls it before it solves."""
        grid = self.grid
        if self.mode not in ("brt", "brs", "brat"):
            raise UserError(f"unknown solve mode {self.mode!r}; expected brt, brs or brat")
        if self.choose not in (None, "min", "max"):
            raise UserError(f"unknown choice {self.choose!r} over the candidate fields; expected min or max")
        if self.choose is None and self.field.shape != grid.shape + (grid.ndim,):
            raise UserError(f"the field has shape {self.field.shape}, expected {grid.shape + (grid.ndim,)}")
        if self.choose is not None and (self.field.ndim != grid.ndim + 2 or self.field.shape[0] < 1
                                        or self.field.shape[1:] != grid.shape + (grid.ndim,)):
            raise UserError(f"the candidate fields have shape {self.field.shape}, expected "
                            f"(K,) + {grid.shape + (grid.ndim,)}")
        if self.target.shape != grid.shape:
            raise UserError(f"the target has shape {self.target.shape}, expected {grid.shape}")
        if self.obstacle is not None and self.obstacle.shape != grid.shape:
            raise UserError(f"the obstacle has shape {self.obstacle.shape}, expected {grid.shape}")
        if not (self.horizon >= 0 and math.isfinite(self.horizon)):
            raise UserError(f"the horizon must be finite and >= 0, got {self.horizon}")
        for name, arr in (("field", self.field), ("target", self.target), ("obstacle", self.obstacle)):
            if arr is not None and not np.all(np.isfinite(arr)):
                raise UserError(f"the {name} has non-finite values (NaN or inf) on the grid")
        for t in self.output_times:
            if not (0 <= t <= self.horizon):
                raise UserError(f"output time {t} is outside [0, horizon={self.horizon}]")
        for a in grid.axes:
            if a.points < 2 and a.periodic:
                raise UserError(f"periodic axis {a.name!r} needs at least 2 points")


@dataclass(frozen=True)
class Solution:
    """The value function at the end of the solve; its zero sublevel set is the tube (brt) or the
    reach-avoid set (brat)."""

    value: np.ndarray
    time: float
    steps: int
    stop_reason: Literal["horizon", "converged"]
    snapshots: dict[float, np.ndarray] = field(default_factory=dict)
    info: dict = field(default_factory=dict)

    def failing(self, mode: Mode) -> np.ndarray:
        """Grid-shaped mask, True where the system fails."""
        if mode == "brat":
            return self.value > 0
        return self.value <= 0


def checked(solution: object, problem: Problem, solver: str) -> Solution:
    """`solution` as returned by `solver` for `problem`, refused with a UserError that names the solver
    where it breaks the contract: a wrong type or shape, a non-finite or non-float value, a time or
    stop reason that does not fit the horizon, a snapshot off the grid. A NaN would otherwise be read
    as a verdict (NaN <= 0 is False: 'safe') and a wrong shape would fail far from its cause."""
    def refuse(what: str) -> UserError:
        return UserError(f"solver {solver!r} {what}; a solver must return a visreach.core.problem.Solution "
                         "whose value is a float array of the grid's shape (check the plugin with "
                         "visreach.testing.conformance)")

    if not isinstance(solution, Solution):
        raise refuse(f"returned a {type(solution).__name__}, not a Solution")
    shape, horizon = problem.grid.shape, problem.horizon

    def grid_array(values, what: str) -> np.ndarray:
        try:
            values = np.asarray(values)
        except Exception as exc:  # a GPU tensor, say
            raise refuse(f"gave {what} that is not an array ({type(values).__name__}: {exc})") from None
        if values.shape != shape:
            raise refuse(f"gave {what} of shape {values.shape}, not the grid's {shape}")
        if values.dtype.kind != "f":
            raise refuse(f"gave {what} of dtype {values.dtype}, not floating point")
        bad = int((~np.isfinite(values)).sum())
        if bad:
            raise refuse(f"gave {what} with {bad} non-finite node(s) (NaN or infinity)")
        return values

    value = grid_array(solution.value, "a value")
    snapshots = {}
    for t, snap in dict(solution.snapshots).items():
        if not (isinstance(t, (int, float, np.floating)) and -1e-12 <= float(t) <= horizon * (1 + 1e-9) + 1e-12):
            raise refuse(f"gave a snapshot at t={t!r}, outside [0, horizon={horizon:g}]")
        snapshots[float(t)] = grid_array(snap, f"the snapshot at t={float(t):g}")
    try:
        time, steps = float(solution.time), int(solution.steps)
    except (TypeError, ValueError):
        raise refuse(f"gave time {solution.time!r} and steps {solution.steps!r}, not numbers") from None
    if solution.stop_reason not in ("horizon", "converged"):
        raise refuse(f"gave stop reason {solution.stop_reason!r}, not 'horizon' or 'converged'")
    if not (0 <= time <= horizon * (1 + 1e-9) + 1e-12) or steps < 0:
        raise refuse(f"reached t={time:g} in {steps} steps, outside [0, horizon={horizon:g}]")
    if solution.stop_reason == "horizon" and not math.isclose(time, horizon, rel_tol=1e-6, abs_tol=1e-9):
        raise refuse(f"stopped at t={time:g} for 'horizon', which is {horizon:g}")
    return Solution(value=value, time=time, steps=steps, stop_reason=solution.stop_reason, snapshots=snapshots,
                    info=dict(solution.info or {}))

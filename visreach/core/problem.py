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

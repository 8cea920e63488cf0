"""What a solver is given and what it gives back."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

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

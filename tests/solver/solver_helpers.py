"""Helpers for the levelset solver's tests: problems built straight from numpy arrays.

A module of its own, not conftest.py: `from conftest import` finds whichever test folder's conftest
was imported first."""

from __future__ import annotations

import numpy as np

from visreach.core.grid import Axis, Grid
from visreach.core.problem import Problem
from visreach.plugins.solvers.levelset import LevelSetConfig, LevelSetSolver

SCHEMES = ("upwind1", "eno2", "weno3", "weno5")
PRESET_OF = {"upwind1": "low", "eno2": "medium", "weno3": "high", "weno5": "very_high"}


def run(problem: Problem, progress=None, **config):
    return LevelSetSolver(LevelSetConfig(**config), None).solve(problem, progress)


def grid2(n: int, lo=-1.0, hi=1.0) -> Grid:
    return Grid((Axis("x", lo, hi, n), Axis("y", lo, hi, n)))


def mesh(grid: Grid):
    return np.meshgrid(*grid.coordinates, indexing="ij")


def constant_field(grid: Grid, velocity) -> np.ndarray:
    return np.broadcast_to(np.asarray(velocity, float), grid.shape + (grid.ndim,)).copy()


def problem(grid, field, mode, target, horizon, **kw) -> Problem:
    return Problem(grid=grid, field=field, mode=mode, target=target, horizon=horizon, **kw)


def run_sl(problem: Problem, progress=None, **config):
    """The same problem through the semi-Lagrangian solver."""
    from visreach.plugins.solvers.semilagrangian import SemiLagrangianConfig, SemiLagrangianSolver

    return SemiLagrangianSolver(SemiLagrangianConfig(**config), None).solve(problem, progress)

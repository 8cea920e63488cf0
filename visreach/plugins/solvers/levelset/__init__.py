"""The built-in `levelset` solver: upwind ENO/WENO finite differences with TVD Runge-Kutta steps."""

from visreach.core.hookspecs import hookimpl

from .solver import LevelSetConfig, LevelSetSolver

__all__ = ["LevelSetConfig", "LevelSetSolver", "register_solvers"]


@hookimpl
def register_solvers(register):
    register(LevelSetSolver)

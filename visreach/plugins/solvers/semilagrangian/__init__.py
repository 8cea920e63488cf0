"""The built-in `semi-lagrangian` solver: the value carried back along the closed loop's characteristics."""

from visreach.core.hookspecs import hookimpl

from .solver import SemiLagrangianConfig, SemiLagrangianSolver

__all__ = ["SemiLagrangianConfig", "SemiLagrangianSolver", "register_solvers"]


@hookimpl
def register_solvers(register):
    register(SemiLagrangianSolver)

"""The default dynamics: the spec's own expressions, compiled with CasADi."""

from __future__ import annotations

import numpy as np

from ...core.contracts import Dynamics, System
from ...core.errors import UserError
from ...core.expr import BatchFunction
from ...core.hookspecs import hookimpl


class CasadiDynamics(Dynamics):
    name = "casadi"

    def __init__(self, config, system: System):
        super().__init__(config, system)
        self._f = self.compile(system)

    @classmethod
    def compile(cls, system: System) -> BatchFunction:
        missing = [s for s in system.states if s not in system.dynamics]
        if missing:
            raise UserError(f"system.dynamics: no expression for state(s) {', '.join(missing)}")
        exprs = [system.dynamics[s] for s in system.states]
        where = [f"system.dynamics.{s}" for s in system.states]
        return BatchFunction(exprs, system.states + system.controls, system.parameters, where=where)

    @classmethod
    def check(cls, config, system: System) -> None:
        cls.compile(system)

    def f(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        return self._f(np.concatenate([states, controls], axis=1))


@hookimpl
def register_dynamics(register):
    register(CasadiDynamics)

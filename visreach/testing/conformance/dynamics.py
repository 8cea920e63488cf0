"""Conformance of dynamics: `f(states, controls)` gives one derivative row per state."""

from __future__ import annotations

from typing import Any, Iterable, Mapping

import numpy as np

from visreach.core.contracts import Dynamics, System

from .inputs import sample_array
from .report import Report
from .runner import Kind, Run, as_array


class DynamicsKind(Kind):
    name = "dynamics"
    method = "f()"
    floating = ("derivatives",)

    def run(self, plugin, inputs):
        return {"derivatives": as_array(plugin.f(inputs["states"], inputs["controls"]), "f() returned")}

    def expected(self, cls, plugin, system, n):
        return {"derivatives": (n, len(system.states))}


DYNAMICS = DynamicsKind()


def check_dynamics(cls: type, config: Mapping | None, system: System, states: Any, controls: Any = None, *,
                   invalid: Iterable[Mapping] = (), instance: Dynamics | None = None, spawn: bool = True,
                   descriptions: bool = True, rtol: float = 1e-5, atol: float = 1e-8,
                   timeout: float = 600.0) -> Report:
    """Check a Dynamics class. `states`: [B, n] (B >= 2); `controls`: [B, m] (default zeros)."""
    states = sample_array(states, len(system.states), "states", "system.states")
    if controls is None:
        controls = np.zeros((states.shape[0], len(system.controls)))
    controls = sample_array(controls, len(system.controls), "controls", "system.controls", rows=states.shape[0])
    return Run(DYNAMICS, cls, config, system, {"states": states, "controls": controls}, invalid, instance,
               spawn, descriptions, rtol, atol, timeout).go()

"""Conformance of set sources: `level(states)` gives one level value per state, <= 0 inside."""

from __future__ import annotations

from typing import Any, Iterable, Mapping

from visreach.core.contracts import SetSource, System

from .inputs import sample_array
from .report import Report
from .runner import ContractError, Kind, Run, as_array


class SetSourceKind(Kind):
    name = "set_sources"
    method = "level()"
    floating = ("level",)

    def run(self, plugin, inputs):
        states = inputs["states"]
        names = plugin.parts(states)  # optional: None, or one name per state
        if names is not None and (not isinstance(names, (list, tuple)) or len(names) != len(states)
                                  or not all(isinstance(x, str) for x in names)):
            raise ContractError(f"parts() returned {type(names).__name__} "
                                f"{list(names)[:3] if isinstance(names, (list, tuple)) else ''} for a batch of "
                                f"{len(states)}; give a list of one str per state, or None")
        return {"level": as_array(plugin.level(states), "level() returned")}

    def expected(self, cls, plugin, system, n):
        return {"level": (n,)}


SET_SOURCES = SetSourceKind()


def check_set_source(cls: type, config: Mapping | None, system: System, states: Any, *,
                     invalid: Iterable[Mapping] = (), instance: SetSource | None = None, spawn: bool = True,
                     descriptions: bool = True, rtol: float = 1e-5, atol: float = 1e-8,
                     timeout: float = 600.0) -> Report:
    """Check a SetSource class. `states`: sample states [B, n] (B >= 2) over `system.states`."""
    states = sample_array(states, len(system.states), "states", "system.states")
    return Run(SET_SOURCES, cls, config, system, {"states": states}, invalid, instance, spawn, descriptions,
               rtol, atol, timeout).go()

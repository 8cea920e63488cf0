"""Conformance of sensors: `observe(states)` gives one observation per state."""

from __future__ import annotations

from typing import Any, Iterable, Mapping

from visreach.core.contracts import Sensor, System

from .inputs import sample_array
from .report import Report
from .runner import Kind, Run, as_array


class SensorKind(Kind):
    name = "sensors"
    method = "observe()"

    def run(self, plugin, inputs):
        return {"observations": as_array(plugin.observe(inputs["states"]), "observe() returned")}

    def check_config(self, run: Run, model) -> None:
        try:
            pose = tuple(run.cls.pose_states(model))
        except Exception as exc:  # noqa: BLE001
            run.fail("class", f"pose_states(config) raised {type(exc).__name__}: {exc}")
        columns = run.system.depends_on or run.system.states
        if pose and (len(set(pose)) != len(pose) or not set(pose) <= set(columns)):
            run.fail("class", f"pose_states(config) must name distinct states of depends_on {list(columns)} "
                     f"(x, y, heading), or none; got {list(pose)}")


SENSORS = SensorKind()


def check_sensor(cls: type, config: Mapping | None, system: System, states: Any, *,
                 invalid: Iterable[Mapping] = (), instance: Sensor | None = None, spawn: bool = True,
                 descriptions: bool = True, rtol: float = 1e-5, atol: float = 1e-8,
                 timeout: float = 600.0) -> Report:
    """Check a Sensor class. `states`: sample states [B, k] (B >= 2) over `system.depends_on`.

    `instance`: an already-created sensor built from the same config, used instead of creating one
    (for slow plugins); the kit then leaves closing it to you, and checks close() in the spawned
    worker only.
    """
    states = sample_array(states, len(system.depends_on or system.states), "states", "system.depends_on")
    return Run(SENSORS, cls, config, system, {"states": states}, invalid, instance, spawn, descriptions,
               rtol, atol, timeout).go()

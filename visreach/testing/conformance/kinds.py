"""The plugin kinds the kit checks, dispatching on a class's kind, and checking a registration."""

from __future__ import annotations

import os
from typing import Any, Mapping

import numpy as np

from visreach.core.contracts import Plugin, System
from visreach.core.errors import UserError

from .dynamics import DYNAMICS, check_dynamics
from .policies import POLICIES, check_policy
from .report import ConformanceError, Report
from .runner import Kind, label
from .sensors import SENSORS, check_sensor
from .set_sources import SET_SOURCES, check_set_source
from .solvers import SOLVERS, check_solver

# The kinds of `contracts.KINDS` the kit checks, with their check functions.
KIT: dict[str, tuple[Kind, Any]] = {
    k.name: (k, fn)
    for k, fn in ((SENSORS, check_sensor), (POLICIES, check_policy), (DYNAMICS, check_dynamics), (SOLVERS, check_solver),
                  (SET_SOURCES, check_set_source))
}
BASES = {name: kind.base for name, (kind, _) in KIT.items()}


def kind_of(cls) -> Kind:
    for kind, _ in KIT.values():
        if isinstance(cls, type) and issubclass(cls, kind.base):
            return kind
    raise ConformanceError("class", repr(cls), "not a subclass of Dynamics, Sensor, Policy, Solver or SetSource")


def check_plugin(cls: type, config: Mapping | None, system: System | None = None, *args, **kwargs) -> Report:
    """Dispatch on the class's kind to check_sensor / check_policy / check_dynamics / check_solver /
    check_set_source."""
    return KIT[kind_of(cls).name][1](cls, config, system, *args, **kwargs)


def run_plugin(kind: str, plugin: Plugin, inputs: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """Run a plugin as the engine does and return its outputs as named arrays."""
    return KIT[kind][0].run(plugin, inputs)


def check_registered(cls: type, entry_point: str | None = None) -> None:
    """The class is what the registry finds under its kind and name, with only the entry point
    `entry_point` enabled (None: the built-ins only), and that entry point loaded without errors."""
    from visreach.core.registry import build_registry

    kind = kind_of(cls).name
    name = label(cls)
    saved = os.environ.get("VISREACH_PLUGINS")
    os.environ["VISREACH_PLUGINS"] = entry_point or ""
    try:
        registry = build_registry()
    finally:
        if saved is None:
            os.environ.pop("VISREACH_PLUGINS", None)
        else:
            os.environ["VISREACH_PLUGINS"] = saved
    broken = [b for b in registry.broken if entry_point and repr(entry_point) in b]
    if broken:
        raise ConformanceError("registration", name, "; ".join(broken))
    try:
        reg = registry.get(kind, cls.name)
    except UserError as exc:
        where = f"the entry point {entry_point!r}" if entry_point else "the built-ins"
        raise ConformanceError("registration", name, f"not registered through {where}: {exc}. Is the "
                               "package installed (pip install -e .) with [project.entry-points.visreach] in "
                               "its pyproject.toml, and does its hookimpl call register(cls)?") from None
    if reg.cls is not cls:
        raise ConformanceError("registration", name, f"the registry's {kind} {cls.name!r} is {reg.qualname}, "
                               f"not {cls.__module__}.{cls.__qualname__}")

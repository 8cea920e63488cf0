"""Conformance of policies: `encode(observations)` then `act(features, states)` give controls and
the diagnostics the class declares for its config."""

from __future__ import annotations

from typing import Any, Iterable, Mapping

import numpy as np
from pydantic import BaseModel

from visreach.core.contracts import Action, Policy, System

from .inputs import sample_array
from .report import Report
from .runner import ContractError, Kind, Run, as_array


def declared_diagnostics(cls: type, config: BaseModel) -> tuple[str, ...]:
    """The diagnostics a policy class declares for a config, as the engine reads them."""
    fn = getattr(cls, "diagnostics_for", None)
    return tuple(fn(config)) if fn is not None else tuple(getattr(cls, "diagnostics", ()))


class PolicyKind(Kind):
    name = "policies"
    method = "encode()/act()"
    floating = ("controls",)

    def run(self, plugin, inputs):
        features = plugin.encode(inputs["observations"])
        features = as_array(features, "encode() returned")
        action = plugin.act(features, inputs["states"])
        if not isinstance(action, Action):
            raise ContractError(f"act() returned a {type(action).__name__}; return "
                                "visreach.core.contracts.Action(controls, diagnostics)")
        out = {"features": features, "controls": as_array(action.controls, "act() returned controls that are")}
        declared = declared_diagnostics(type(plugin), plugin.config)
        if set(action.diagnostics) != set(declared):
            raise ContractError(f"act() returned diagnostics {sorted(action.diagnostics)}, but the class declares "
                                f"{declared} for this config (diagnostics_for(config), by default the class "
                                "attribute `diagnostics`); the engine sizes its store from that before any "
                                "policy exists, so they must match exactly")
        for name, value in action.diagnostics.items():
            out[f"diagnostics/{name}"] = as_array(value, f"the diagnostic {name!r} is")
        return out

    def expected(self, cls, plugin, system, n):
        shapes = {"controls": (n, len(system.controls))}
        for name in declared_diagnostics(cls, plugin.config):
            shapes[f"diagnostics/{name}"] = (n,)
        return shapes

    def check_class(self, run: Run) -> None:
        diag = getattr(run.cls, "diagnostics", ())
        if not (isinstance(diag, tuple) and all(isinstance(d, str) and d for d in diag)):
            run.fail("class", f"`diagnostics` must be a tuple of names, got {diag!r}")

    def check_config(self, run: Run, model: BaseModel) -> None:
        try:
            names = declared_diagnostics(run.cls, model)
        except Exception as exc:  # noqa: BLE001
            run.fail("class", f"diagnostics_for(config) raised {type(exc).__name__}: {exc}")
        if not all(isinstance(d, str) and d for d in names) or len(set(names)) != len(names):
            run.fail("class", f"diagnostics_for(config) must give distinct non-empty names, got {names!r}")
        try:
            estimates = dict(run.cls.state_estimates(model))
        except Exception as exc:  # noqa: BLE001
            run.fail("class", f"state_estimates(config) raised {type(exc).__name__}: {exc}")
        unknown = sorted(d for d in estimates if d not in names)
        if unknown:
            run.fail("class", f"state_estimates(config) names {unknown}, which are not diagnostics of this config "
                     f"({list(names)}); it maps diagnostics to the states they estimate")
        states = sorted(s for s in estimates.values() if s not in run.system.states)
        if states:
            run.fail("class", f"state_estimates(config) maps to {states}, which are not states of the system "
                     f"({list(run.system.states)})")


POLICIES = PolicyKind()


def check_policy(cls: type, config: Mapping | None, system: System, states: Any, observations: Any = None, *,
                 invalid: Iterable[Mapping] = (), instance: Policy | None = None, spawn: bool = True,
                 descriptions: bool = True, rtol: float = 1e-5, atol: float = 1e-8,
                 timeout: float = 600.0) -> Report:
    """Check a Policy class. `states`: true states [B, n] (B >= 2); `observations`: what the sensor
    gives at them, [B, ...] (default: the `depends_on` columns of `states`, as the `state` sensor
    observes them)."""
    states = sample_array(states, len(system.states), "states", "system.states")
    if observations is None:
        cols = [system.states.index(s) for s in (system.depends_on or system.states)]
        observations = states[:, cols].copy()
    observations = np.asarray(observations)
    if observations.ndim < 1 or observations.shape[0] != states.shape[0]:
        raise ValueError(f"observations must be [B, ...] with B = {states.shape[0]} (one per state), "
                         f"got shape {observations.shape}")
    return Run(POLICIES, cls, config, system, {"observations": observations, "states": states}, invalid,
               instance, spawn, descriptions, rtol, atol, timeout).go()

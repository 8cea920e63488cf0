"""The indoor navigation case study's policy (after LB-WayPtNav): a CNN waypoint predictor
(`network.py`), a third-order spline planner (`spline.py`), the map-aware expert that labels the
training data (`expert.py`), the training command (`train.py`) and its closed-loop data aggregation
(`dagger.py`: the network's own rollouts in the training buildings, labelled by the expert).

Registers the `waypoint-nav` policy and `expert-waypoint`, its ideal reference, by import path, so
that registration does not import torch. Retrain the shipped weights with
`python -m visreach.plugins.policies.waypoint_nav.train --out specs/models/waypoint_nav.pt`.
"""

import importlib

from visreach.core.hookspecs import hookimpl
from visreach.core.registry import Deferred

_EXPORTS = {"ExpertWaypointPolicy": ".expert_policy", "WaypointNet": ".network", "WaypointNavConfig": ".policy",
            "WaypointNavPolicy": ".policy"}


@hookimpl
def register_policies(register):
    register(Deferred("waypoint-nav", f"{__name__}.policy:WaypointNavPolicy"))
    register(Deferred("expert-waypoint", f"{__name__}.expert_policy:ExpertWaypointPolicy"))


def __getattr__(name):  # the names below, imported on first use (they import torch)
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [*_EXPORTS, "register_policies"]

"""The indoor navigation case study's policy (after LB-WayPtNav): a CNN waypoint predictor
(`network.py`), a third-order spline planner (`spline.py`), the map-aware expert that labels the
training data (`expert.py`) and the training command (`train.py`).

Registers the `waypoint-nav` policy and `expert-waypoint`, its ideal reference. Retrain the shipped weights with
`python -m visreach.plugins.policies.waypoint_nav.train --out specs/models/waypoint_nav.pt`.
"""

from visreach.core.hookspecs import hookimpl

from .expert_policy import ExpertWaypointPolicy
from .network import WaypointNet
from .policy import WaypointNavConfig, WaypointNavPolicy


@hookimpl
def register_policies(register):
    register(WaypointNavPolicy)
    register(ExpertWaypointPolicy)


__all__ = ["ExpertWaypointPolicy", "WaypointNet", "WaypointNavConfig", "WaypointNavPolicy", "register_policies"]

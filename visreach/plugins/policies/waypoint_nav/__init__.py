"""The indoor navigation case study's policy (after LB-WayPtNav): a CNN waypoint predictor
(`network.py`), a third-order spline planner (`spline.py`), the map-aware expert that labels the
training data (`expert.py`) and the training command (`train.py`).

Registers the `waypoint-nav` policy. Retrain the shipped weights with
`python -m visreach.plugins.policies.waypoint_nav.train --out specs/models/waypoint_nav.pt`.
"""

from visreach.core.hookspecs import hookimpl

from .network import WaypointNet
from .policy import WaypointNavConfig, WaypointNavPolicy


@hookimpl
def register_policies(register):
    register(WaypointNavPolicy)


__all__ = ["WaypointNet", "WaypointNavConfig", "WaypointNavPolicy", "register_policies"]

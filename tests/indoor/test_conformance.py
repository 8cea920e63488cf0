"""Both plugins pass the plugin conformance kit (visreach.testing)."""

from __future__ import annotations

import numpy as np

from visreach.plugins.policies.waypoint_nav import WaypointNavPolicy
from visreach.plugins.sensors.sapien_indoor import IndoorSensor
from visreach.testing import check_policy, check_sensor, make_system

from indoor_helpers import SPECS, STATES, WEIGHTS

POSES = [[11.0, 9.5, 0.0], [8.0, 8.5, -2.0], [13.5, 12.0, 1.0]]


def test_sensor_conforms(sensor):
    system = make_system(states=STATES, controls=("a", "alpha"), depends_on=("x", "y", "theta"), spec_dir=SPECS)
    config = {"layout": "layouts/office.yaml", "camera": {"width": 64, "height": 64}}
    # the shared session sensor stands in for a fresh one: no second shader compilation
    check_sensor(IndoorSensor, config, system, POSES, instance=sensor, spawn=False,
                 invalid=[{"layout": "layouts/office.yaml", "camera": {"fov_deg": 300}}])


def test_policy_conforms(sensor):
    system = make_system(states=STATES, controls=("a", "alpha"), depends_on=("x", "y", "theta"), spec_dir=SPECS)
    states = np.array([[11.0, 9.5, 0.0, 0.0, 0.0], [8.0, 8.5, -2.0, 0.3, 0.5], [13.5, 12.0, 1.0, 0.6, -1.1]])
    images = sensor.observe(states[:, :3])
    check_policy(WaypointNavPolicy, {"weights": str(WEIGHTS), "goal": [11.0, 9.5]}, system, states, images,
                 spawn=False, invalid=[{"weights": str(WEIGHTS)}])

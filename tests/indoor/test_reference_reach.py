"""The indoor yardstick works: the expert-waypoint reference, rolled out in the real closed loop
(the spline planner's accelerations held for 0.1 s, RK4), reaches the goal from most of the open
floor. With the shortest path (clearance 0) it cut the corners of doorways and furniture and
crashed from most of it (on this grid, 292 starts: 92.8% against 34.2%)."""

from __future__ import annotations

import numpy as np
import pytest

from indoor_helpers import SPECS
from visreach.core.loader import load_spec
from visreach.core.simulate import ClosedLoop
from visreach.plugins.policies.waypoint_nav.expert import Expert


@pytest.fixture(scope="module")
def loop():
    loop = ClosedLoop(load_spec(SPECS / "waypoint-nav.yaml").variants["ideal"])
    yield loop
    loop.close()


def open_floor(expert: Expert, spacing=0.75, clearance=0.25):
    """Grid positions in the office region, clear of the inflated obstacles by `clearance`, that
    the expert's cost-to-go connects to the goal, with four headings each, at v = 0.3, omega = 0."""
    xs, ys = np.arange(6.25, 16.0, spacing), np.arange(4.75, 14.5, spacing)
    xy = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)
    keep = (expert.layout.signed_distance(xy) - 0.18 > clearance) & np.isfinite(expert.cost(xy))
    keep &= np.hypot(xy[:, 0] - 11.0, xy[:, 1] - 9.5) > 0.3
    xy = xy[keep]
    th = np.array([0.0, 0.5, 1.0, 1.5]) * np.pi
    n = len(xy)
    return np.column_stack([np.repeat(xy, 4, 0), np.tile(th, n), np.full(4 * n, 0.3), np.zeros(4 * n)])


def reach(loop, x0):
    r = loop.rollout(x0, horizon=25.0, dt=0.1, hold=True)
    return float((~r.failed).mean())


def test_the_reference_reaches_the_goal_from_the_open_floor(loop):
    x0 = open_floor(loop.policy.expert)
    assert len(x0) > 200
    assert reach(loop, x0) >= 0.85


def test_the_shortest_path_expert_crashes_where_the_reference_does_not(loop):
    expert = loop.policy.expert
    x0 = open_floor(expert)
    try:
        loop.policy.expert = Expert(expert.layout, expert.goal, clearance=0.0)
        shortest = reach(loop, x0)
    finally:
        loop.policy.expert = expert
    assert shortest < 0.6

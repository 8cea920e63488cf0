"""The map-aware expert: cost-to-go by fast marching, waypoints down it and clear of obstacles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from visreach.plugins.policies.waypoint_nav.expert import Expert

GOAL = (11.0, 9.5)


@pytest.fixture(scope="module")
def expert(layout):
    return Expert(layout, GOAL, inflate=0.18, lookahead=1.0)


@pytest.fixture(scope="module")
def shortest(layout):
    return Expert(layout, GOAL, inflate=0.18, lookahead=1.0, clearance=0.0)


def test_cost_to_go_is_path_length(shortest, layout):
    expert = shortest
    # in the open, in sight of the goal: the straight-line distance to the goal disc
    p = np.array([[11.0, 11.0 - 1e-9], [10.2, 8.8]])
    straight = np.hypot(p[:, 0] - GOAL[0], p[:, 1] - GOAL[1]) - 0.3
    np.testing.assert_allclose(expert.cost(p), straight, atol=0.08)
    # in the corridor, the path goes round the glass partition through the doorway at x = 13
    c = expert.cost(np.array([[9.0, 6.8]]))[0]
    assert c > np.hypot(9.0 - 11.0, 6.8 - 9.5) + 1.0
    # ... past its inflated left jamb at x = 12.5 + 0.18: no shorter path exists
    via_door = np.hypot(12.68 - 9.0, 7.6 - 6.8) + np.hypot(12.68 - 11.0, 9.5 - 7.6) - 0.3
    assert via_door - 0.05 < c < via_door + 0.6
    # inside the inflated obstacles: unreachable
    assert not np.isfinite(expert.cost(np.array([[12.6, 11.0], [16.5, 9.0]]))).any()


def test_the_path_keeps_its_distance_where_the_floor_allows(expert, shortest, layout):
    # in the open the clearance costs nothing: the cost-to-go is still the distance
    p = np.array([[11.0, 11.0 - 1e-9], [10.2, 8.8]])
    np.testing.assert_allclose(expert.cost(p), shortest.cost(p), atol=0.02)
    # from the corridor through the 1 m doorway at x = 12.5 ... 13.5 the shortest path grazes the
    # jamb's inflated corner; the expert's path passes the doorway near its middle
    crossing = {}
    for name, e in (("shortest", shortest), ("expert", expert)):
        pts, _ = e.path(np.array([[9.0, 6.8]]), 8.0)
        on = pts[0][np.abs(pts[0, :, 1] - 7.6) < 0.03]
        crossing[name] = on[:, 0].mean()
    assert crossing["shortest"] < 12.5 + 0.18 + 0.06
    assert abs(crossing["expert"] - 13.0) < 0.2
    assert (layout.signed_distance(np.array([[crossing["expert"], 7.6]])) > 0.18 + 0.25).all()


def test_waypoints_move_down_the_cost_to_go_and_avoid_obstacles(expert, layout):
    rng = np.random.default_rng(0)
    xy = rng.uniform([6.5, 5.0], [15.5, 13.5], size=(600, 2))
    xy = xy[layout.signed_distance(xy) > 0.25]
    c0 = expert.cost(xy)
    xy, c0 = xy[np.isfinite(c0) & (c0 > 1.5)], c0[np.isfinite(c0) & (c0 > 1.5)]
    # face along the optimal path so that no turning waypoint is used
    pts, _ = expert.path(xy, 0.3)
    d = pts[:, -1] - pts[:, 0]
    poses = np.column_stack([xy, np.arctan2(d[:, 1], d[:, 0])])
    world, robot, valid = expert.waypoints(poses)
    assert valid.all() and len(poses) > 200
    c1 = expert.cost(world[:, :2])
    assert np.isfinite(c1).all()
    assert (layout.signed_distance(world[:, :2]) > 0.18 - 0.05).all()  # clear of the inflated obstacles
    assert (c1 < c0 - 0.4).all()  # down the cost-to-go
    chord = np.hypot(robot[:, 0], robot[:, 1])
    # 1 m of raster path ahead (a chord of it; the robot is up to half a cell off its cell centre)
    assert (chord < 1.0 + 0.12).all() and (chord > 0.4).all()
    assert np.median(np.hypot(robot[:, 0], robot[:, 1])) > 0.8
    assert (robot[:, 0] > 0).all()


def test_near_the_goal_the_waypoint_is_the_goal(expert):
    world, robot, valid = expert.waypoints(np.array([[11.6, 9.5, math.pi]]))
    assert valid[0]
    np.testing.assert_allclose(world[0, :2], GOAL)
    np.testing.assert_allclose(robot[0, :2], [0.6, 0.0], atol=1e-9)


def test_facing_away_gives_a_turning_waypoint(expert):
    # at (11, 12) the goal is straight south; facing north the path is behind the robot
    _, robot, valid = expert.waypoints(np.array([[11.0, 12.0, math.pi / 2]]))
    assert valid[0]
    bearing = math.atan2(robot[0, 1], robot[0, 0])
    assert abs(bearing) == pytest.approx(math.radians(75), abs=1e-9)
    assert robot[0, 2] == pytest.approx(2 * bearing)


def test_goal_inside_an_obstacle_is_refused(layout):
    with pytest.raises(ValueError, match="inside"):
        Expert(layout, (12.6, 11.0))

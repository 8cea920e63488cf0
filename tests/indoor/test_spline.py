"""The third-order spline planner: limits respected, endpoint reached, first-step accelerations."""

from __future__ import annotations

import numpy as np

from visreach.plugins.policies.waypoint_nav.spline import Limits, choose_duration, first_controls, plan

LIM = Limits()
WAYPOINTS = np.array([
    [1.0, 0.0, 0.0], [1.2, 0.5, 0.6], [0.8, -0.6, -1.0], [2.5, 1.0, 0.3], [0.6, 0.2, 0.5], [2.5, -1.2, -0.8],
])


def _follow(p, k):
    """Integrate the unicycle with the plan's (v, omega) from the robot's pose (0, 0, 0)."""
    x = y = th = 0.0
    t, v, om = p.t[k], p.v[k], p.omega[k]
    for i in range(len(t) - 1):
        dt = t[i + 1] - t[i]
        vm, omm = (v[i] + v[i + 1]) / 2, (om[i] + om[i + 1]) / 2
        thm = th + omm * dt / 2
        x += vm * np.cos(thm) * dt
        y += vm * np.sin(thm) * dt
        th += omm * dt
    return x, y, th


def test_plans_respect_the_limits_and_durations():
    for v0 in (0.0, 0.3, 0.6):
        p = plan(np.full(len(WAYPOINTS), v0), WAYPOINTS, LIM, samples=201)
        assert p.feasible.all(), (v0, p.duration)
        assert ((p.duration >= LIM.t_min) & (p.duration <= LIM.t_max)).all()
        assert p.v.min() >= 0 and p.v.max() <= LIM.v_max + 1e-3
        assert np.abs(p.omega).max() <= LIM.omega_max + 2e-2


def test_plans_reach_the_waypoint_position_and_heading():
    p = plan(np.full(len(WAYPOINTS), 0.3), WAYPOINTS, LIM, samples=4001)
    np.testing.assert_allclose(p.x[:, -1], WAYPOINTS[:, 0], atol=1e-9)
    np.testing.assert_allclose(p.y[:, -1], WAYPOINTS[:, 1], atol=1e-9)
    np.testing.assert_allclose(p.theta[:, -1], WAYPOINTS[:, 2], atol=1e-6)
    for k in range(len(WAYPOINTS)):  # the (v, omega) profile drives the unicycle there
        x, y, th = _follow(p, k)
        assert abs(x - WAYPOINTS[k, 0]) < 5e-3 and abs(y - WAYPOINTS[k, 1]) < 5e-3, k
        assert abs(th - WAYPOINTS[k, 2]) < 5e-3, k
    assert np.allclose(p.theta[:, 0], 0.0) and np.allclose(p.v[:, 0], 0.3)  # leaves along the heading at v0


def test_the_shortest_feasible_duration_is_chosen():
    far = np.array([[3.0, 0.0, 0.0]])
    T, ok = choose_duration(np.array([0.6]), far, LIM)
    assert ok[0] and T[0] > LIM.t_min
    shorter = Limits(t_min=LIM.t_min, t_max=float(T[0]) - 0.25, durations=2)
    p = plan(np.array([0.6]), far, shorter, samples=201)
    assert p.v.max() > LIM.v_max or not p.feasible[0]
    near = np.array([[0.5, 0.0, 0.0]])
    T, ok = choose_duration(np.array([0.3]), near, LIM)
    assert ok[0] and T[0] == LIM.t_min


def test_impossible_plans_are_marked_and_controls_stay_bounded():
    behind = np.array([[-0.3, 0.05, np.pi]])
    a, alpha, T, ok = first_controls(np.array([0.6]), np.array([1.1]), behind, LIM)
    assert not ok[0] and T[0] == LIM.t_max
    assert abs(a[0]) <= LIM.a_max and abs(alpha[0]) <= LIM.alpha_max


def test_first_step_accelerations():
    # cruising at the speed limit towards a far waypoint straight ahead: keep going, do not turn
    a, alpha, _, ok = first_controls(np.array([0.5]), np.array([0.0]), np.array([[3.0, 0.0, 0.0]]), LIM)
    assert ok[0] and abs(alpha[0]) < 1e-6 and a[0] > -0.5
    # standing still with a waypoint to the left: accelerate and turn left
    a, alpha, _, _ = first_controls(np.array([0.0]), np.array([0.0]), np.array([[1.0, 1.0, 1.5]]), LIM)
    assert a[0] > 0 and alpha[0] > 0
    # turning right fast with the waypoint to the left: angular acceleration to the left, clipped
    a, alpha, _, _ = first_controls(np.array([0.3]), np.array([-1.1]), np.array([[1.0, 0.8, 1.2]]), LIM)
    assert alpha[0] == LIM.alpha_max

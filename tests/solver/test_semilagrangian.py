"""The semi-Lagrangian solver on cases with a closed form, against the flow of the field it is given,
and on the contract every solver keeps (snapshots, convergence, progress, bad input)."""

from __future__ import annotations

import numpy as np
import pytest
from solver_helpers import constant_field, grid2, mesh, problem, run, run_sl
from test_levels import car_through_a_door

from visreach.core.errors import UserError
from visreach.core.grid import Axis, Grid


@pytest.mark.parametrize("velocity", [0.5, -0.5])
def test_1d_interval_brt_is_exact_outside_and_ends_within_a_cell(velocity):
    n, r, T = 201, 0.2, 1.0
    grid = Grid((Axis("x", -1.0, 1.0, n),))
    x = grid.coordinates[0]
    sol = run_sl(problem(grid, constant_field(grid, [velocity]), "brt", np.abs(x) - r, T), dtype="float64")
    lo, hi = (-r - velocity * T, r) if velocity > 0 else (-r, r - velocity * T)
    inside = x[sol.value <= 0]
    dx = grid.spacing[0]
    assert abs(inside.min() - lo) <= dx and abs(inside.max() - hi) <= dx
    far = ((x < lo - 2 * dx) | (x > hi + 2 * dx)) & (np.abs(x) < 1 - 4 * dx)
    np.testing.assert_allclose(sol.value[far], np.maximum(lo - x, x - hi)[far], atol=1e-9)
    assert sol.time == T and sol.stop_reason == "horizon" and sol.info["solver"] == "semi-lagrangian"


def test_2d_disk_brt_constant_velocity():
    # the points within r of the segment from 0 to -vT
    n, r, T = 101, 0.25, 1.0
    v = np.array([0.6, -0.3])
    grid = grid2(n)
    X, Y = mesh(grid)
    sol = run_sl(problem(grid, constant_field(grid, v), "brt", np.hypot(X, Y) - r, T))
    px, py = -v[0] * T, -v[1] * T
    t = np.clip((X * px + Y * py) / (px * px + py * py), 0.0, 1.0)
    exact = np.hypot(X - t * px, Y - t * py) - r
    sure = np.abs(exact) > grid.spacing[0]
    assert np.array_equal((sol.value <= 0)[sure], (exact <= 0)[sure])


def test_rotating_field_brs_within_a_fraction_of_a_cell():
    # x' = (-y, x): V(x, T) = l(R(T) x)
    grid = grid2(101)
    X, Y = mesh(grid)
    T = np.pi / 2
    target = np.hypot(X - 0.5, Y) - 0.3
    sol = run_sl(problem(grid, np.stack([-Y, X], -1), "brs", target, T), dtype="float64")
    RX, RY = np.cos(T) * X - np.sin(T) * Y, np.sin(T) * X + np.cos(T) * Y
    exact = np.hypot(RX - 0.5, RY) - 0.3
    band = np.abs(exact) < 0.1
    assert np.max(np.abs(sol.value - exact)[band]) < 0.3 * grid.spacing[0]


def test_reach_avoid_circular_obstacle():
    # x' = (1, 0): reach the goal disc at (0.5, 0) within T without passing the obstacle disc at the origin
    grid = grid2(121)
    X, Y = mesh(grid)
    goal = np.hypot(X - 0.5, Y) - 0.2
    obstacle = np.hypot(X, Y) - 0.1
    sol = run_sl(problem(grid, constant_field(grid, [1.0, 0.0]), "brat", goal, 1.0, obstacle=obstacle))
    s = np.linspace(0.0, 1.0, 2001)
    px = X[..., None] + s
    avoid = np.maximum.accumulate(-(np.hypot(px, Y[..., None]) - 0.1), axis=-1)
    exact = np.min(np.maximum(np.hypot(px - 0.5, Y[..., None]) - 0.2, avoid), axis=-1)
    sure = np.abs(exact) > 1.5 * grid.spacing[0]
    assert np.array_equal((sol.value <= 0)[sure], (exact <= 0)[sure])
    assert sol.value[grid.nearest_index({"x": -0.4, "y": 0.0})] > 0  # the obstacle's shadow
    assert sol.value[grid.nearest_index({"x": -0.2, "y": 0.15})] <= 0  # passes it
    assert np.all(sol.value[obstacle <= 0] > 0)


@pytest.mark.parametrize("levels", ["raw", "scaled"])
def test_transport_keeps_the_edge_of_a_lopsided_goal(levels):
    # x' = 1 reaches [c - r, c + r] within T from [c - r - T, c + r]; the levelset scheme loses 4 cells
    # here with raw levels (test_levels.py)
    grid = Grid((Axis("x", -3.0, 1.0, 81),))
    x = grid.coordinates[0]
    sol = run_sl(problem(grid, np.ones((81, 1)), "brat", (x - 0.5) ** 2 - 0.01, 2.0, obstacle=np.ones(81)),
                 levels=levels)
    inside = x[sol.value <= 0]
    assert abs(inside.min() - (0.4 - 2.0)) <= 1.01 * grid.spacing[0]
    assert sol.info["levels"] == levels


def flow_of_the_field(grid, field, goal, obstacle, horizon, dt=0.01):
    """Reach-avoid by rolling out every node through the interpolated field (RK4): the set the solver
    would give without any interpolation of the value. A path may touch the obstacle's boundary (the
    value max(l, -g) <= 0 allows g = 0), as it does along this test's outer walls."""
    x = grid.states()
    done = grid.interpolate(obstacle, x) < 0
    reached = np.zeros(len(x), bool)
    reached |= (grid.interpolate(goal, x) <= 0) & ~done
    done |= reached
    for _ in range(int(round(horizon / dt))):
        k1 = grid.interpolate(field, x)
        k2 = grid.interpolate(field, x + 0.5 * dt * k1)
        k3 = grid.interpolate(field, x + 0.5 * dt * k2)
        k4 = grid.interpolate(field, x + dt * k3)
        x = np.where(done[:, None], x, x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4))
        done |= grid.interpolate(obstacle, x) < 0
        hit = (grid.interpolate(goal, x) <= 0) & ~done
        reached |= hit
        done |= hit
    return reached.reshape(grid.shape)


def test_a_discontinuous_closed_loop_keeps_its_reach_set():
    # a unicycle steering for a door in a wall: headings that pass the door lie beside headings that hit
    # the wall. The flow of the very field the solvers get is the answer they approximate; the
    # finite-difference scheme smears the value across those jumps at every step and loses part of the set
    grid, field, goal, obstacle = car_through_a_door(n=31, nt=16)
    exact = flow_of_the_field(grid, field, goal, obstacle, 10.0)
    sl = run_sl(problem(grid, field, "brat", goal, 10.0, obstacle=obstacle), cells=32, levels="scaled").value <= 0
    fd = run(problem(grid, field, "brat", goal, 10.0, obstacle=obstacle), accuracy="medium",
             levels="scaled").value <= 0
    agree_sl, agree_fd = (sl == exact).mean(), (fd == exact).mean()
    assert agree_sl > 0.97, agree_sl
    assert agree_sl > agree_fd
    assert exact.sum() > 0.1 * exact.size  # a real set, not an empty one


def test_a_longer_horizon_never_loses_a_state():
    grid, field, goal, obstacle = car_through_a_door()
    sol = run_sl(problem(grid, field, "brat", goal, 30.0, obstacle=obstacle, output_times=(10.0, 30.0)),
                 levels="scaled")
    early, late = sol.snapshots[10.0] <= 0, sol.snapshots[30.0] <= 0
    assert early.any() and not (early & ~late).any()
    assert np.array_equal(sol.snapshots[30.0], sol.value)


def test_braking_before_a_wall_with_a_choice_of_controls():
    # p' = v, v' = a, |a| <= 1: the robot avoids the wall p >= 0 iff p + v^2 / 2 < 0 (v > 0)
    grid = Grid((Axis("p", -1.5, 0.5, 161), Axis("v", -1.0, 1.0, 81)))
    P, V = np.meshgrid(*grid.coordinates, indexing="ij")
    fields = np.stack([np.stack([V, np.full_like(V, a)], -1) for a in (-1.0, 1.0)])
    sol = run_sl(problem(grid, fields, "brt", -P, 2.0, choose="max"))
    curve = P + np.maximum(V, 0) ** 2 / 2
    sure = (np.abs(curve) > 2 * grid.spacing[0]) & (P > -1.5 + 4 * grid.spacing[0])
    assert np.array_equal((sol.value <= 0)[sure], (curve >= 0)[sure])
    assert sol.info["choose"] == "max" and sol.info["choices"] == 2


def test_reaching_an_interval_as_fast_as_possible():
    r, T = 0.1, 0.5
    grid = Grid((Axis("x", -1.0, 1.0, 201),))
    x = grid.coordinates[0]
    fields = np.stack([np.full((201, 1), -1.0), np.full((201, 1), 1.0)])
    fast = run_sl(problem(grid, fields, "brt", np.abs(x) - r, T, choose="min"), dtype="float64")
    away = (np.abs(x) < 1 - 4 * grid.spacing[0]) & (np.abs(np.abs(x) - r - T) > grid.spacing[0])
    assert np.array_equal((fast.value <= 0)[away], (np.abs(x) <= r + T)[away])
    slow = run_sl(problem(grid, fields, "brt", np.abs(x) - r, T, choose="max"))
    assert np.array_equal((slow.value <= 0)[away], (np.abs(x) <= r)[away])


def test_periodic_axis_wraps():
    # theta' = 1 on a periodic axis: the target at theta = pi - 0.3 is reached from just below it and,
    # across the seam, from nowhere else within 0.5 s
    grid = Grid((Axis("theta", -np.pi, np.pi, 64, periodic=True),))
    th = grid.coordinates[0]
    target = np.abs(np.angle(np.exp(1j * (th - (-np.pi + 0.2))))) - 0.1
    sol = run_sl(problem(grid, np.ones((64, 1)), "brt", target, 0.5), dtype="float64")
    inside = sol.value <= 0
    d = np.angle(np.exp(1j * (th - (-np.pi + 0.2))))
    sure = (np.abs(d + 0.25) > 0.3) | (np.abs(d + 0.25) < 0.2)
    assert np.array_equal(inside[sure], ((d >= -0.6) & (d <= 0.1))[sure])
    assert inside[np.argmin(np.abs(np.angle(np.exp(1j * (th - (np.pi - 0.15))))))]  # across the seam


def test_snapshots_convergence_and_progress():
    grid = grid2(41)
    X, Y = mesh(grid)
    target = np.hypot(X, Y) - 0.3
    field = constant_field(grid, [0.0, 0.0])  # nothing moves: the value is the target at all times
    seen = []
    sol = run_sl(problem(grid, field, "brt", target, 5.0, output_times=(1.0, 5.0)), seen.append, converge=1e-6)
    assert sol.stop_reason == "converged" and sol.time < 5.0
    assert set(sol.snapshots) == {1.0, 5.0} and np.allclose(sol.value, target, atol=1e-6)
    moving = constant_field(grid, [0.5, 0.0])
    seen = []
    sol = run_sl(problem(grid, moving, "brt", target, 2.0, output_times=(0.0, 0.7)), seen.append)
    assert seen == sorted(seen) and seen[-1] == 2.0 and 0.7 in seen
    assert set(sol.snapshots) == {0.0, 0.7}
    alone = run_sl(problem(grid, moving, "brt", target, 0.7))
    np.testing.assert_allclose(sol.snapshots[0.7], alone.value, atol=1e-6)


def test_threads_and_precision_give_the_same_set():
    grid, field, goal, obstacle = car_through_a_door()
    p = problem(grid, field, "brat", goal, 10.0, obstacle=obstacle)
    one = run_sl(p, threads=1).value
    assert np.array_equal(one, run_sl(p).value)
    assert ((run_sl(p, dtype="float64").value <= 0) != (one <= 0)).mean() < 1e-3


@pytest.mark.parametrize("solve", [run, run_sl], ids=["levelset", "semi-lagrangian"])
@pytest.mark.parametrize("bad,words", [
    ("nan", "non-finite"), ("shape", "the field has shape"), ("mode", "unknown solve mode"),
    ("time", "outside [0, horizon"),
])
def test_bad_problems_are_user_errors(solve, bad, words):
    grid = grid2(11)
    X, Y = mesh(grid)
    field = constant_field(grid, [1.0, 0.0])
    kw = {"mode": "brt", "output_times": ()}
    if bad == "nan":
        field[3, 4, 0] = np.nan
    elif bad == "shape":
        field = field[:, :5]
    elif bad == "mode":
        kw["mode"] = "forward"
    else:
        kw["output_times"] = (3.0,)
    with pytest.raises(UserError, match=words.replace("[", r"\[")):
        solve(problem(grid, field, kw["mode"], np.hypot(X, Y) - 0.3, 1.0, output_times=kw["output_times"]))

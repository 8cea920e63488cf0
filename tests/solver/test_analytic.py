"""Tubes with a closed form: constant advection in 1-D and 2-D, a rotating field, reach-avoid."""

from __future__ import annotations

import numpy as np
import pytest
from solver_helpers import PRESET_OF, SCHEMES, constant_field, grid2, mesh, problem, run

from visreach.core.grid import Axis, Grid


def _segment_distance(px, py, ax, ay, bx, by):
    """Distance from points (px, py) to the segment a-b."""
    vx, vy = bx - ax, by - ay
    t = np.clip(((px - ax) * vx + (py - ay) * vy) / (vx * vx + vy * vy), 0.0, 1.0)
    return np.hypot(px - ax - t * vx, py - ay - t * vy)


@pytest.mark.parametrize("velocity", [0.5, -0.5])
@pytest.mark.parametrize("scheme", SCHEMES)
def test_1d_interval_brt(scheme, velocity):
    # BRT of |x| <= r under x' = v over T: x + v s in [-r, r] for some s in [0, T]; the value is exact:
    # V(x) = min_s |x + v s| - r = distance to the interval [-r - vT, r] (v > 0), signed (<= 0 inside).
    n, r, T = 201, 0.2, 1.0
    grid = Grid((Axis("x", -1.0, 1.0, n),))
    x = grid.coordinates[0]
    sol = run(problem(grid, constant_field(grid, [velocity]), "brt", np.abs(x) - r, T), accuracy=PRESET_OF[scheme])
    lo, hi = (-r - velocity * T, r) if velocity > 0 else (-r, r - velocity * T)
    exact = np.maximum(lo - x, x - hi)
    exact = np.where((x >= lo) & (x <= hi), np.maximum(exact, -r), exact)  # inside: min over s reaches -r
    exact = np.where((x >= lo) & (x <= hi), np.minimum(exact, 0), exact)
    # the tube's end points: within a cell for every scheme
    inside = sol.value <= 0
    dx = grid.spacing[0]
    assert np.all(inside[x < lo - dx] == False)  # noqa: E712
    assert np.all(inside[x > hi + dx] == False)  # noqa: E712
    assert np.all(inside[(x > lo + dx) & (x < hi - dx)])
    # outside the tube V is the distance to it; the exact value is reproduced to a fraction of a cell
    far = (x < lo - 3 * dx) | (x > hi + 3 * dx)
    far &= np.abs(x) < 1 - 4 * dx
    assert np.max(np.abs(sol.value[far] - (np.maximum(lo - x, x - hi))[far])) < 0.25 * dx
    assert sol.stop_reason == "horizon" and sol.time == T and sol.steps > 0


@pytest.mark.parametrize("scheme", SCHEMES)
def test_2d_disk_brt_constant_velocity(scheme):
    # BRT of a disk under a constant velocity v: the points within r of the segment from 0 to -vT.
    n, r, T = 101, 0.25, 1.0
    v = np.array([0.6, -0.3])
    grid = grid2(n)
    X, Y = mesh(grid)
    target = np.hypot(X, Y) - r
    sol = run(problem(grid, constant_field(grid, v), "brt", target, T), accuracy=PRESET_OF[scheme])
    exact = _segment_distance(X, Y, 0.0, 0.0, -v[0] * T, -v[1] * T) - r
    dx = grid.spacing[0]
    sure = np.abs(exact) > dx
    assert np.array_equal((sol.value <= 0)[sure], (exact <= 0)[sure])
    # the value near the tube's boundary (outside) is the distance to it
    band = (exact > 0) & (exact < 0.15)
    err = np.max(np.abs(sol.value - exact)[band])
    assert err < {"upwind1": 0.5, "eno2": 0.25, "weno3": 0.25, "weno5": 0.2}[scheme] * dx * 10, err


def _rotation_brs(n, scheme, integrator=None, T=np.pi / 2):
    # x' = (-y, x): V(x, T) = l(R(T) x), the disk centred at c rotated backwards by T.
    grid = grid2(n)
    X, Y = mesh(grid)
    c, r = np.array([0.5, 0.0]), 0.3
    field = np.stack([-Y, X], -1)
    target = np.hypot(X - c[0], Y - c[1]) - r
    kw = {"scheme": scheme, "dtype": "float64"}
    if integrator:
        kw["integrator"] = integrator
    sol = run(problem(grid, field, "brs", target, T), **kw)
    ct, st = np.cos(T), np.sin(T)
    RX, RY = ct * X - st * Y, st * X + ct * Y
    exact = np.hypot(RX - c[0], RY - c[1]) - r
    band = np.abs(exact) < 0.1
    return np.max(np.abs(sol.value - exact)[band]), sol, exact, grid


@pytest.mark.parametrize("scheme", SCHEMES)
def test_rotating_field_brs(scheme):
    err, sol, exact, grid = _rotation_brs(101, scheme, "rk3")
    dx = grid.spacing[0]
    cells = {"upwind1": 2.5, "eno2": 0.3, "weno3": 0.1, "weno5": 0.01}[scheme]  # first order smears
    assert err < cells * dx, err
    sure = np.abs(exact) > max(cells, 1.0) * dx
    assert np.array_equal((sol.value <= 0)[sure], (exact <= 0)[sure])


@pytest.mark.parametrize(
    "scheme,integrator,order",
    [("upwind1", "rk1", 0.85), ("eno2", "rk2", 1.7), ("weno3", "rk3", 2.4), ("weno5", "rk3", 3.5)],
)
def test_order_under_refinement(scheme, integrator, order):
    # the error of the value around the zero level set falls at roughly the scheme's order (measured on
    # 41/81/161 nodes: 0.98, 1.98, 2.94, 4.3)
    errors = [_rotation_brs(n, scheme, integrator)[0] for n in (41, 81, 161)]
    observed = np.log2(errors[1] / errors[2])
    assert errors[0] > errors[1] > errors[2]
    assert observed > order, (errors, observed)


def test_reach_avoid_circular_obstacle():
    # x' = (1, 0): reach the goal disk (at (0.5, 0), radius 0.2) within T while avoiding the obstacle disk
    # (at (0, 0), radius 0.1) on the way. Exact value by sampling the straight trajectories finely:
    # V(x) = min_s max(l(x + v s), max_{u <= s} -g(x + v u)).
    n, T = 121, 1.0
    grid = grid2(n)
    X, Y = mesh(grid)
    goal = np.hypot(X - 0.5, Y) - 0.2
    obstacle = np.hypot(X, Y) - 0.1
    sol = run(problem(grid, constant_field(grid, [1.0, 0.0]), "brat", goal, T, obstacle=obstacle), accuracy="high")
    s = np.linspace(0.0, T, 2001)
    px = X[..., None] + s
    lval = np.hypot(px - 0.5, Y[..., None]) - 0.2
    avoid = np.maximum.accumulate(-(np.hypot(px, Y[..., None]) - 0.1), axis=-1)
    exact = np.min(np.maximum(lval, avoid), axis=-1)
    dx = grid.spacing[0]
    sure = np.abs(exact) > 1.5 * dx
    # the solver's reach-avoid set is where V <= 0
    assert np.array_equal((sol.value <= 0)[sure], (exact <= 0)[sure])
    # the obstacle's shadow: (-0.4, 0) would reach the goal at s = 0.7 but only through the obstacle;
    # (-0.2, 0.15) passes the obstacle and reaches the goal at s = 0.57
    i, j = grid.nearest_index({"x": -0.4, "y": 0.0}), grid.nearest_index({"x": -0.2, "y": 0.15})
    assert sol.value[i] > 0 and sol.value[j] <= 0
    assert np.all(sol.value[obstacle <= -dx] > 0)  # never inside an obstacle
    assert sol.failing("brat").shape == grid.shape


def test_brs_and_brt_differ_where_expected():
    n, r, T = 101, 0.2, 1.0
    grid = grid2(n)
    X, Y = mesh(grid)
    target = np.hypot(X, Y) - r
    field = constant_field(grid, [0.5, 0.0])
    brs = run(problem(grid, field, "brs", target, T), accuracy="high")
    brt = run(problem(grid, field, "brt", target, T), accuracy="high")
    at = lambda x, y: grid.nearest_index({"x": x, "y": y})  # noqa: E731
    # BRS at T: only the disk shifted to (-0.5, 0); BRT: the whole capsule including the target
    assert brs.value[at(-0.5, 0)] <= 0 and brt.value[at(-0.5, 0)] <= 0
    assert brs.value[at(0, 0)] > 0 and brt.value[at(0, 0)] <= 0
    assert brs.value[at(-0.25, 0)] > 0 and brt.value[at(-0.25, 0)] <= 0
    # the tube contains the set: V_brt = min over s of l <= V_brs (equal behind the disk, up to discretisation)
    assert np.all(brt.value <= brs.value + 0.25 * grid.spacing[0])
    assert (brt.value <= 0).sum() > 1.5 * (brs.value <= 0).sum()

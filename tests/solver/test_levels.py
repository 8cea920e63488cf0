"""brat with `levels: scaled`: the goal's and the obstacles' level functions divided by their depth and
clipped to [-1, 1] leave the exact reach-avoid set as it is and stop the scheme from shrinking it.

The raw level function of a small goal is lopsided (-r^2 inside, up to tens outside), and so is the
value's jump at the edge of the reach-avoid set; the scheme smears the jump and the smeared value crosses
zero cells deep on the reaching side. In 1-D transport the edge is known exactly: x' = 1 reaches the goal
disc [c - r, c + r] within T from [c - r - T, c + r]."""

from __future__ import annotations

import numpy as np
import pytest
from solver_helpers import grid2, mesh, problem, run

from visreach.core.grid import Axis, Grid
from visreach.plugins.solvers.levels import scaled_level


def transport_1d(n: int, levels: str, accuracy: str, T: float = 2.0):
    grid = Grid((Axis("x", -3.0, 1.0, n),))
    x = grid.coordinates[0]
    c, r = 0.5, 0.1
    goal = (x - c) ** 2 - r**2  # -0.01 inside, up to 12 at the far end
    sol = run(problem(grid, np.ones((n, 1)), "brat", goal, T, obstacle=np.ones(n)), accuracy=accuracy, levels=levels)
    inside = x[sol.value <= 0]
    return inside.min(), inside.max(), c - r - T, c + r, grid.spacing[0]


@pytest.mark.parametrize("accuracy", ["low", "medium", "high"])
def test_scaled_levels_keep_the_edge_of_the_reach_set(accuracy):
    lo, hi, exact_lo, exact_hi, dx = transport_1d(81, "scaled", accuracy)
    assert abs(lo - exact_lo) <= 1.01 * dx and abs(hi - exact_hi) <= 1.01 * dx


def test_raw_levels_lose_cells_at_the_edge_where_scaled_does_not():
    # the bug: with the raw squared-distance goal the medium scheme's set ends 4 cells short
    lo, _, exact_lo, _, dx = transport_1d(81, "raw", "medium")
    assert lo - exact_lo >= 3 * dx
    lo_s, _, _, _, _ = transport_1d(81, "scaled", "medium")
    assert abs(lo_s - exact_lo) < 0.5 * dx


def test_scaled_level_keeps_the_sign_and_bounds_the_value():
    level = np.array([-0.09, -0.01, 0.0, 0.02, 3.0, 50.0], dtype=np.float32)
    s = scaled_level(level)
    assert s.dtype == np.float32
    assert np.array_equal(np.sign(s), np.sign(level))
    assert s.min() == -1.0 and s.max() == 1.0 and np.all(np.diff(s) >= 0)
    # no node inside (nothing to balance): left as it is
    assert np.array_equal(scaled_level(np.array([0.5, 1.0])), [0.5, 1.0])


def test_scaled_is_the_same_reach_avoid_set_as_raw_on_a_resolved_problem():
    # the circular-obstacle problem of test_analytic (x' = (1, 0), goal disc, obstacle disc): where the
    # scheme resolves the value, both level choices give the same set, the obstacle's shadow included
    grid = grid2(121)
    X, Y = mesh(grid)
    goal = np.hypot(X - 0.5, Y) - 0.2
    obstacle = np.hypot(X, Y) - 0.1
    field = np.broadcast_to(np.array([1.0, 0.0]), grid.shape + (2,)).copy()
    raw = run(problem(grid, field, "brat", goal, 1.0, obstacle=obstacle), accuracy="high", levels="raw")
    scaled = run(problem(grid, field, "brat", goal, 1.0, obstacle=obstacle), accuracy="high", levels="scaled")
    assert scaled.info["levels"] == "scaled" and raw.info["levels"] == "raw"
    differ = (raw.value <= 0) != (scaled.value <= 0)
    assert differ.sum() <= 0.002 * differ.size
    i = grid.nearest_index({"x": -0.4, "y": 0.0})  # behind the obstacle: fails either way
    assert scaled.value[i] > 0 and np.all(scaled.value[obstacle <= -grid.spacing[0]] > 0)


def car_through_a_door(n: int = 21, nt: int = 12):
    """A unicycle at 0.5 m/s steering (|omega| <= 1.2) for a door in a wall and then a goal disc: a
    closed loop whose reach-avoid value jumps where headings that pass the door meet headings that hit
    the wall."""
    grid = Grid((Axis("x", -2.0, 1.0, n), Axis("y", -1.5, 1.5, n), Axis("theta", -np.pi, np.pi, nt, periodic=True)))
    X, Y, TH = mesh(grid)
    aim_x = np.where(X < -0.2, 0.0, 0.7)
    want = np.arctan2(0.0 - Y, aim_x - X)
    omega = np.clip(2.0 * np.angle(np.exp(1j * (want - TH))), -1.2, 1.2)
    field = np.stack([0.5 * np.cos(TH), 0.5 * np.sin(TH), omega], -1)
    wall = np.maximum(np.abs(X) - 0.05, 0.35 - np.abs(Y))
    obstacle = np.minimum(wall, np.minimum(1.5 - np.abs(Y), np.minimum(X + 2.0, 1.0 - X)))
    goal = (X - 0.7) ** 2 + Y**2 - 0.15**2
    return grid, field, goal, obstacle


@pytest.mark.parametrize("levels", ["raw", "scaled"])
def test_decrease_only_keeps_a_longer_horizon_from_losing_states(levels):
    # reaching within 30 s is easier than within 10 s, so the exact set at 30 s holds the one at 10 s;
    # the scheme's diffusion erodes it over the 20 s between (the bug), decrease_only holds it
    grid, field, goal, obstacle = car_through_a_door()
    def sets(decrease_only):
        sol = run(problem(grid, field, "brat", goal, 30.0, obstacle=obstacle, output_times=(10.0, 30.0)),
                  accuracy="medium", levels=levels, decrease_only=decrease_only)
        return sol.snapshots[10.0] <= 0, sol.snapshots[30.0] <= 0
    early, late = sets(False)
    assert (early & ~late).sum() > 0
    early, late = sets(True)
    assert early.any() and not (early & ~late).any()
    assert not (late & (obstacle < -1e-9)).any()  # never inside an obstacle

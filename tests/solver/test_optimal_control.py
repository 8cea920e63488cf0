"""Optimal control (Problem.choose): the Hamiltonian is the min or max over candidate fields, here the
vertices of a box of controls. Cases with a closed form: a double integrator braking before a wall,
and a single integrator reaching an interval as fast as it can."""

from __future__ import annotations

import numpy as np
import pytest
from solver_helpers import PRESET_OF, SCHEMES, problem, run

from visreach.core.errors import UserError
from visreach.core.grid import Axis, Grid


def double_integrator(grid, a_max):
    """p' = v, v' = a at a = -a_max and a = +a_max: candidate fields [2, *shape, 2]."""
    P, V = np.meshgrid(*grid.coordinates, indexing="ij")
    return np.stack([np.stack([V, np.full_like(V, a)], -1) for a in (-a_max, a_max)])


@pytest.mark.parametrize("scheme", ["upwind1", "weno3"])
def test_braking_before_a_wall_is_the_stopping_distance(scheme):
    # the wall is p >= 0; with |a| <= A the robot avoids it iff it can stop before it: for v > 0,
    # p + v^2 / (2A) < 0. The BRT (max: some control avoids) is the complement of that.
    A, T = 1.0, 2.0
    grid = Grid((Axis("p", -1.5, 0.5, 161), Axis("v", -1.0, 1.0, 81)))
    P, V = np.meshgrid(*grid.coordinates, indexing="ij")
    sol = run(problem(grid, double_integrator(grid, A), "brt", -P, T, choose="max"), accuracy=PRESET_OF[scheme])
    doomed_exact = P + np.maximum(V, 0) ** 2 / (2 * A) >= 0
    doomed = sol.value <= 0
    # away from the curve p = -v^2 / 2A (two cells in p), the tube is the analytic set
    dp = grid.spacing[0]
    sure = np.abs(P + np.maximum(V, 0) ** 2 / (2 * A)) > 2 * dp
    sure &= P > -1.5 + 4 * dp
    assert np.array_equal(doomed[sure], doomed_exact[sure])
    # at full speed towards the wall the robot needs 0.5 m
    j = grid.nearest_index({"p": -0.45, "v": 1.0})
    k = grid.nearest_index({"p": -0.55, "v": 1.0})
    assert doomed[j] and not doomed[k]
    # without the choice (a fixed field, here full braking) the solver gives that closed loop's tube,
    # which is the same set: braking is optimal everywhere near the wall
    braking = problem(grid, double_integrator(grid, A)[0], "brt", -P, T)
    assert np.array_equal((run(braking, accuracy=PRESET_OF[scheme]).value <= 0)[sure], doomed_exact[sure])


@pytest.mark.parametrize("scheme", SCHEMES)
def test_reaching_an_interval_as_fast_as_possible(scheme):
    # x' = u, |u| <= 1; some control reaches |x| <= r within T iff |x| <= r + T: V = |x| - r - T there
    r, T = 0.1, 0.5
    grid = Grid((Axis("x", -1.0, 1.0, 201),))
    x = grid.coordinates[0]
    fields = np.stack([np.full((201, 1), -1.0), np.full((201, 1), 1.0)])
    sol = run(problem(grid, fields, "brt", np.abs(x) - r, T, choose="min"), accuracy=PRESET_OF[scheme])
    exact = np.abs(x) - r - T
    dx = grid.spacing[0]
    away = (np.abs(np.abs(x) - r) > 3 * dx) & (np.abs(x) < 1 - 4 * dx) & (np.abs(np.abs(x) - r - T) > 2 * dx)
    assert np.max(np.abs(sol.value - exact)[away & (exact > 0)]) < 0.3 * dx
    assert np.array_equal((sol.value <= 0)[away], (exact <= 0)[away])
    # the adversary (max) keeps a start outside the interval out: the tube is the interval itself
    adverse = run(problem(grid, fields, "brt", np.abs(x) - r, T, choose="max"), accuracy=PRESET_OF[scheme])
    assert np.array_equal((adverse.value <= 0)[away], (np.abs(x) <= r)[away])
    assert sol.info["choose"] == "min" and sol.info["choices"] == 2


@pytest.mark.parametrize("mode", ["brt", "brat"])
def test_torch_backend_matches_numba_with_choices(mode):
    grid = Grid((Axis("p", -1.5, 0.5, 41), Axis("v", -1.0, 1.0, 21)))
    P, V = np.meshgrid(*grid.coordinates, indexing="ij")
    kw = {"obstacle": 0.3 - np.abs(P + 0.7)} if mode == "brat" else {}
    prob = problem(grid, double_integrator(grid, 1.0), mode, -P if mode == "brt" else np.abs(P) - 0.1, 1.0,
                   choose="max" if mode == "brt" else "min", **kw)
    a = run(prob, accuracy="high", backend="numba", dtype="float64").value
    b = run(prob, accuracy="high", backend="torch", dtype="float64").value
    np.testing.assert_allclose(a, b, atol=1e-9)


def test_bad_choices_are_user_errors():
    grid = Grid((Axis("x", -1.0, 1.0, 11),))
    x = grid.coordinates[0]
    with pytest.raises(UserError, match="candidate fields have shape"):
        run(problem(grid, np.zeros((11, 1)), "brt", x, 1.0, choose="min"))
    with pytest.raises(UserError, match="expected min or max"):
        run(problem(grid, np.zeros((2, 11, 1)), "brt", x, 1.0, choose="best"))

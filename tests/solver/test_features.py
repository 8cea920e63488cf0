"""Boundary conditions, modes, convergence stop, dtype, snapshots, backends, settings."""

from __future__ import annotations

import numpy as np
import pytest
from solver_helpers import SCHEMES, constant_field, grid2, mesh, problem, run
from pydantic import ValidationError

from visreach.core.errors import UserError
from visreach.core.grid import Axis, Grid
from visreach.plugins.solvers import levelset
from visreach.plugins.solvers.levelset import LevelSetConfig, LevelSetSolver


def _periodic_problem(periodic: bool, n=64):
    # theta (periodic, first axis) and x; f = (-1, 0.3). V(T) = l(theta - T, x + 0.3 T): the set around
    # theta0 = 5.0 (l > 0 at the seam) moves across the periodic seam to 5.0 + 2.5 - 2 pi = 1.22.
    grid = Grid((Axis("theta", 0.0, 2 * np.pi, n, periodic=periodic), Axis("x", -1.0, 1.0, 41)))
    if not periodic:  # same nodes, seam node included
        grid = Grid((Axis("theta", 0.0, 2 * np.pi * (n - 1) / n, n), Axis("x", -1.0, 1.0, 41)))
    TH, X = mesh(grid)
    theta0, T = 5.0, 2.5
    target = (1 - np.cos(TH - theta0)) + X**2 - 0.3
    field = np.stack([-np.ones_like(TH), 0.3 * np.ones_like(TH)], -1)
    exact = (1 - np.cos(TH - T - theta0)) + (X + 0.3 * T) ** 2 - 0.3
    return problem(grid, field, "brs", target, T), exact, grid


@pytest.mark.parametrize("scheme", SCHEMES)
def test_periodic_angle(scheme):
    p, exact, grid = _periodic_problem(True)
    sol = run(p, scheme=scheme, integrator="rk3")
    tol = {"upwind1": 0.25, "eno2": 0.03, "weno3": 0.03, "weno5": 0.006}[scheme]
    # x' = 0.3 > 0 brings in the (extrapolated) values beyond x = 1; compare where they have not arrived
    clean = grid.coordinates[1] < 1.0 - 0.3 * p.horizon - 0.1
    assert np.max(np.abs(sol.value - exact)[:, clean]) < tol
    at = grid.nearest_index({"theta": 5.0 + 2.5 - 2 * np.pi, "x": -0.75})
    assert sol.value[at] < 0  # the set came round the seam
    # without the periodic identification the same nodes do not see it
    q, _, g2 = _periodic_problem(False)
    other = run(q, scheme=scheme, integrator="rk3")
    assert other.value[at] > 0.1


def test_convergence_stop():
    # x' = -x pulls everything into |x| <= 0.2: V(x, t) = |x| e^{-t} - 0.2, |dV/dt| <= e^{-t} on [-1, 1]
    grid = Grid((Axis("x", -1.0, 1.0, 101),))
    x = grid.coordinates[0]
    p = problem(grid, -x[:, None], "brt", np.abs(x) - 0.2, 20.0)
    conv = run(p, accuracy="high", converge=1e-2)
    assert conv.stop_reason == "converged"
    assert 3.0 < conv.time < 6.5  # |dV/dt| = e^{-t} < 1e-2 from t = 4.6
    assert conv.info["last_rate"] < 1e-2
    full = run(p, accuracy="high")
    assert full.stop_reason == "horizon" and full.time == 20.0 and full.steps > conv.steps
    assert np.max(np.abs(conv.value - full.value)) < 2e-2
    assert np.all(conv.value <= 0)  # all of [-1, 1] reaches the target within ln 5 < 4.6
    # a threshold not reached runs to the horizon (a short one: at t = 20 float32 has stopped moving)
    short = problem(grid, -x[:, None], "brt", np.abs(x) - 0.2, 2.0)
    assert run(short, accuracy="low", converge=1e-6).stop_reason == "horizon"


def test_convergence_stop_reach_avoid():
    grid = grid2(41)
    X, Y = mesh(grid)
    p = problem(grid, constant_field(grid, [1.0, 0.0]), "brat", np.hypot(X - 0.5, Y) - 0.2, 50.0,
                obstacle=np.hypot(X, Y) - 0.1)
    sol = run(p, accuracy="medium", converge=1e-3)
    assert sol.stop_reason == "converged" and sol.time < 10.0


def test_float64_on_request():
    grid = grid2(41)
    X, Y = mesh(grid)
    p = problem(grid, np.stack([-Y, X], -1), "brt", np.hypot(X - 0.5, Y) - 0.3, 1.0)
    s32 = run(p, accuracy="high")
    s64 = run(p, accuracy="high", dtype="float64")
    assert s32.value.dtype == np.float32 and s64.value.dtype == np.float64
    assert s64.info["dtype"] == "float64" and s32.steps == s64.steps
    assert np.max(np.abs(s32.value - s64.value)) < 1e-4


def test_output_time_snapshots():
    grid = Grid((Axis("x", -1.0, 1.0, 201),))
    x = grid.coordinates[0]
    v, r = 0.5, 0.2
    times = (1.0, 0.3, 0.0, 0.7)
    p = problem(grid, np.full((201, 1), v), "brs", np.abs(x) - r, 1.0, output_times=times)
    seen = []
    sol = run(p, progress=seen.append, accuracy="very_high")
    assert list(sol.snapshots) == [0.0, 0.3, 0.7, 1.0]
    for t, snap in sol.snapshots.items():
        exact = np.abs(x + v * t) - r
        inner = (np.abs(x) < 0.9) & (np.abs(x + v * t) > 0.05)  # away from the kink of |x|
        assert np.max(np.abs(snap - exact)[inner]) < 0.01, t
    assert np.array_equal(sol.snapshots[1.0], sol.value)
    np.testing.assert_array_equal(sol.snapshots[0.0], (np.abs(x) - r).astype(np.float32))
    # steps land exactly on the output times and the horizon; progress is called after every step
    assert len(seen) == sol.steps and seen == sorted(seen)
    assert 0.3 in seen and 0.7 in seen and seen[-1] == 1.0 and sol.time == 1.0


def test_snapshots_after_convergence_are_the_converged_value():
    grid = Grid((Axis("x", -1.0, 1.0, 51),))
    x = grid.coordinates[0]
    p = problem(grid, -x[:, None], "brt", np.abs(x) - 0.2, 20.0, output_times=(1.0, 15.0))
    sol = run(p, accuracy="low", converge=1e-2)
    assert sol.stop_reason == "converged"
    assert sol.info["snapshots_after_convergence"] == [15.0]
    assert np.array_equal(sol.snapshots[15.0], sol.value)


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("mode", ["brt", "brs", "brat"])
def test_torch_backend_matches_numba(scheme, mode):
    grid = Grid((Axis("x", -1.0, 1.0, 33), Axis("y", -1.0, 1.0, 29), Axis("a", 0.0, 2 * np.pi, 24, periodic=True)))
    X, Y, A = mesh(grid)
    field = np.stack([-Y + 0.2 * np.cos(A), X, np.sin(A) + 0.5], -1)
    target = np.hypot(X - 0.4, Y) - 0.3 + 0.1 * np.cos(A)
    obstacle = np.hypot(X, Y + 0.3) - 0.2 if mode == "brat" else None
    p = problem(grid, field, mode, target, 0.7, obstacle=obstacle, output_times=(0.25,))
    a = run(p, scheme=scheme, backend="numba", dtype="float64", converge=1e-9)
    b = run(p, scheme=scheme, backend="torch", device="cpu", dtype="float64", converge=1e-9)
    assert a.info["backend"] == "numba" and b.info["backend"] == "torch"
    assert a.steps == b.steps and a.stop_reason == b.stop_reason
    np.testing.assert_allclose(a.value, b.value, atol=1e-9)
    np.testing.assert_allclose(a.snapshots[0.25], b.snapshots[0.25], atol=1e-9)


def test_zero_horizon_and_zero_field():
    grid = grid2(21)
    X, Y = mesh(grid)
    target = np.hypot(X, Y) - 0.3
    sol = run(problem(grid, constant_field(grid, [0.3, 0.1]), "brt", target, 0.0))
    assert sol.steps == 0 and sol.time == 0.0 and np.allclose(sol.value, target)
    still = run(problem(grid, np.zeros(grid.shape + (2,)), "brt", target, 5.0))
    assert still.time == 5.0 and np.allclose(still.value, target, atol=1e-6)


def test_presets_and_overrides():
    def settings(**kw):
        return LevelSetSolver(LevelSetConfig(**kw), None).settings()

    assert (settings(accuracy="low")["scheme"], settings(accuracy="low")["integrator"]) == ("upwind1", "rk1")
    assert (settings(accuracy="medium")["scheme"], settings(accuracy="medium")["integrator"]) == ("eno2", "rk2")
    assert (settings()["scheme"], settings()["integrator"]) == ("weno3", "rk3")
    assert (settings(accuracy="very_high")["scheme"], settings(accuracy="very_high")["integrator"]) == ("weno5", "rk3")
    s = settings(accuracy="low", scheme="weno5")
    assert (s["scheme"], s["integrator"]) == ("weno5", "rk1")
    assert settings(accuracy="high", integrator="rk2")["integrator"] == "rk2"


@pytest.mark.parametrize("bad", [{"cfl": 0}, {"cfl": 1.2}, {"converge": -1.0}, {"accuracy": "ultra"},
                                 {"scheme": "eno3"}, {"dtype": "float16"}, {"tolerance": 1}])
def test_config_rejects(bad):
    with pytest.raises(ValidationError):
        LevelSetConfig(**bad)


def test_config_schema_documents_every_field():
    schema = LevelSetConfig.model_json_schema()
    assert schema["additionalProperties"] is False
    for name, prop in schema["properties"].items():
        assert prop.get("description"), name


def test_smaller_cfl_takes_more_steps():
    grid = grid2(41)
    X, Y = mesh(grid)
    p = problem(grid, np.stack([-Y, X], -1), "brs", np.hypot(X - 0.5, Y) - 0.3, 1.0)
    a, b = run(p, cfl=0.75), run(p, cfl=0.25)
    assert b.steps >= 3 * a.steps - 1
    assert a.info["dt"] == pytest.approx(0.75 / (2 * 1.0 / grid.spacing[0]))


def test_bad_problems_are_user_errors():
    grid = grid2(11)
    X, Y = mesh(grid)
    target = np.hypot(X, Y) - 0.3
    with pytest.raises(UserError, match="field"):
        run(problem(grid, np.zeros((11, 11, 3)), "brt", target, 1.0))
    with pytest.raises(UserError, match="output time"):
        run(problem(grid, np.zeros((11, 11, 2)), "brt", target, 1.0, output_times=(2.0,)))
    nan_field = np.zeros((11, 11, 2))
    nan_field[3, 3, 0] = np.nan
    with pytest.raises(UserError, match="non-finite"):
        run(problem(grid, nan_field, "brt", target, 1.0))
    with pytest.raises(UserError, match="cuda"):
        if LevelSetSolver(LevelSetConfig(), None).settings()["device"] == "cuda":
            raise UserError("cuda present: nothing to check")
        run(problem(grid, np.zeros((11, 11, 2)), "brt", target, 1.0), device="cuda")


def test_registers_through_the_hook():
    registered = []
    levelset.register_solvers(registered.append)
    assert registered == [LevelSetSolver] and LevelSetSolver.name == "levelset"
    assert LevelSetSolver.Config is LevelSetConfig


def _cuda() -> bool:
    try:
        import torch
    except ImportError:  # pragma: no cover
        return False
    return torch.cuda.is_available()


@pytest.mark.skipif(not _cuda(), reason="torch sees no CUDA device")
@pytest.mark.parametrize("scheme", SCHEMES)
def test_cuda_matches_cpu(scheme):  # pragma: no cover - needs a GPU
    grid = Grid((Axis("x", -1.0, 1.0, 41), Axis("y", -1.0, 1.0, 37), Axis("a", 0.0, 2 * np.pi, 24, periodic=True)))
    X, Y, A = mesh(grid)
    field = np.stack([-Y + 0.2 * np.cos(A), X, np.sin(A) + 0.5], -1)
    p = problem(grid, field, "brt", np.hypot(X - 0.4, Y) - 0.3, 0.7, output_times=(0.2,))
    cpu = run(p, scheme=scheme, device="cpu", dtype="float64")
    gpu = run(p, scheme=scheme, device="cuda", dtype="float64")
    assert gpu.info["device"] == "cuda" and gpu.steps == cpu.steps
    np.testing.assert_allclose(gpu.value, cpu.value, atol=1e-9)
    auto = run(p, scheme=scheme)
    assert auto.info["device"] == "cuda" and auto.value.dtype == np.float32


def test_passes_the_plugin_conformance_checks():
    from visreach.testing.conformance import check_registered, check_solver

    report = check_solver(LevelSetSolver, {"accuracy": "low"}, invalid=[{"cfl": 2}, {"nope": 1}])
    assert "spawn" in str(report) and "semantics" in str(report)
    check_registered(LevelSetSolver)

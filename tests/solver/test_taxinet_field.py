"""The TaxiNet-ideal closed loop on a coarse grid: tube membership agrees with exact forward simulation.

px in [-11, 11] m, py in [100, 250] m, theta in [-30, 30] deg; f = (5 sin th, 5 cos th, deg(tan(rad(phi))))
with phi = -0.74 px - 0.44 theta; failure |px| >= 10 within 10 s (BRT of l = 10 - |px|).
"""

from __future__ import annotations

import numpy as np
import pytest
from solver_helpers import mesh, problem, run

from visreach.core.grid import Axis, Grid


def taxinet_field(px, py, th):
    phi = -0.74 * px - 0.44 * th
    return np.stack([5 * np.sin(np.radians(th)), 5 * np.cos(np.radians(th)) + 0 * py,
                     np.degrees(np.tan(np.radians(phi)))], -1)


def _fails(states, horizon=10.0, dt=0.01):
    """RK4 on the closed loop; True where |px| >= 10 at some time in [0, horizon]."""
    x = states.copy()
    failed = np.abs(x[:, 0]) >= 10
    f = lambda s: taxinet_field(s[:, 0], s[:, 1], s[:, 2])  # noqa: E731
    for _ in range(int(round(horizon / dt))):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        failed |= np.abs(x[:, 0]) >= 10
    return failed


@pytest.mark.parametrize("accuracy", ["low", "high"])
def test_tube_agrees_with_forward_simulation(accuracy):
    n = 41
    grid = Grid((Axis("px", -11, 11, n), Axis("py", 100, 250, n), Axis("theta", -30, 30, n)))
    PX, PY, TH = mesh(grid)
    sol = run(problem(grid, taxinet_field(PX, PY, TH), "brt", 10 - np.abs(PX), 10.0), accuracy=accuracy)
    inside = sol.value <= 0
    assert 0.05 < inside.mean() < 0.5

    rng = np.random.default_rng(7)
    lo = np.array([-10.0, 100.0, -30.0])
    hi = np.array([10.0, 250.0, 30.0])
    states = lo + (hi - lo) * rng.random((200, 3))
    truth = _fails(states)
    # the tube's answer where the state is more than a cell from its boundary: all the nodes of the
    # cell around the state and of its neighbours (4 per axis) agree
    idx = []
    for d, a in enumerate(grid.axes):
        i0 = np.clip(np.floor((states[:, d] - a.lo) / a.spacing).astype(int), 0, a.points - 2)
        idx.append(np.clip(i0[:, None] + np.arange(-1, 3)[None], 0, a.points - 1))
    block = inside[idx[0][:, :, None, None], idx[1][:, None, :, None], idx[2][:, None, None, :]]
    block = block.reshape(len(states), -1)
    clear = block.all(1) | (~block).all(1)
    predicted = block[:, 0]
    assert clear.sum() >= 150, clear.sum()
    assert truth[clear].any() and (~truth[clear]).any()  # both outcomes are represented
    wrong = np.flatnonzero(predicted[clear] != truth[clear])
    assert wrong.size == 0, states[clear][wrong]

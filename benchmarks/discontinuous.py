"""Both solvers on a closed loop that jumps, against the flow of the very field they are given.

The problem is `car_through_a_door` of tests/solver/test_levels.py: a unicycle at 0.5 m/s steering
for a door in a wall and then a goal disc, so headings that clear the door frame lie beside headings
that hit it. An RK4 rollout of the interpolated field from every node gives the reach-avoid set both
solvers approximate (no interpolation of the value at all); the table says how far each solver's set
is from it and how long it took.

    .venv/bin/python benchmarks/discontinuous.py [--n 31] [--headings 16] [--horizon 10]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "solver"))

from solver_helpers import problem, run, run_sl  # noqa: E402
from test_levels import car_through_a_door  # noqa: E402
from test_semilagrangian import flow_of_the_field  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=31, help="points in x and in y")
    ap.add_argument("--headings", type=int, default=16)
    ap.add_argument("--horizon", type=float, default=10.0)
    args = ap.parse_args()
    grid, field, goal, obstacle = car_through_a_door(n=args.n, nt=args.headings)
    t = time.perf_counter()
    exact = flow_of_the_field(grid, field, goal, obstacle, args.horizon)
    print(f"grid {' x '.join(map(str, grid.shape))}, horizon {args.horizon:g} s: the flow of the field reaches "
          f"the goal from {exact.mean():.1%} of the nodes ({time.perf_counter() - t:.0f} s)")
    p = problem(grid, field, "brat", goal, args.horizon, obstacle=obstacle)
    cases = [("levelset medium, scaled levels", run, {"accuracy": "medium", "levels": "scaled"}),
             ("levelset high, scaled levels", run, {"accuracy": "high", "levels": "scaled"}),
             ("levelset medium, raw levels", run, {"accuracy": "medium", "levels": "raw"})]
    cases += [(f"semi-lagrangian, cells {c}, scaled", run_sl, {"cells": c, "levels": "scaled"}) for c in (2, 4, 16, 32)]
    cases += [("semi-lagrangian, cells 32, raw", run_sl, {"cells": 32, "levels": "raw"})]
    print(f"{'solver':36s} {'set':>6s} {'agrees':>7s} {'missed':>7s} {'extra':>6s} {'steps':>6s} {'wall s':>7s}")
    for name, solve, config in cases:
        solve(p, **config)  # compile first, so the time is the solve's
        t = time.perf_counter()
        sol = solve(p, **config)
        wall = time.perf_counter() - t
        got = sol.value <= 0
        print(f"{name:36s} {got.mean():6.1%} {(got == exact).mean():7.1%} {(~got & exact).sum():7,d} "
              f"{(got & ~exact).sum():6,d} {sol.steps:6d} {wall:7.2f}")


if __name__ == "__main__":
    main()

"""Benchmark of the `levelset` solver on the 101^3 TaxiNet-ideal BRT, against hj_reachability when installed.

    .venv/bin/python benchmarks/solver.py [--points 101] [--horizon 10] [--converge 1e-2] [--no-hj]

Problem: px in [-11, 11] m, py in [100, 250] m, theta in [-30, 30] deg (not periodic), f = (5 sin th,
5 cos th, deg(tan(rad(phi)))) with phi = -0.74 px - 0.44 th (deg), target l = 10 - |px|, BRT over 10 s.

Every solve runs in its own subprocess (so peak RSS is its own, imports included) and is timed warm: the
subprocess first solves a 0.05 s horizon (numba loads or compiles its kernel, jax traces and compiles)
and reports that first-call time separately. Printed per solve: wall time, steps, wall time per step,
CPU time (user + system, all threads), first-call time, peak RSS, fraction of cells in the tube; then, at each accuracy, levelset vs hj_reachability: the speed ratio
and the fraction of cells where the two tubes agree. Timings on a shared machine are noisy.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
LO = np.array([-11.0, 100.0, -30.0])
HI = np.array([11.0, 250.0, 30.0])


def taxinet_field(px, py, th, xp=np):
    phi = -0.74 * px - 0.44 * th
    return (5 * xp.sin(xp.radians(th)), 5 * xp.cos(xp.radians(th)) + 0 * py, xp.degrees(xp.tan(xp.radians(phi))))


def cfl_steps(n: int, horizon: float, cfl: float = 0.75) -> int:
    """Steps a CFL-limited solve takes (both solvers bound dt by cfl / max sum_i |f_i| / dx_i)."""
    axes = [np.linspace(lo, hi, n) for lo, hi in zip(LO, HI)]
    f = taxinet_field(*np.meshgrid(*axes, indexing="ij"))
    rate = sum(np.abs(fi) / (a[1] - a[0]) for fi, a in zip(f, axes)).max()
    return math.ceil(horizon / (cfl / rate) - 1e-9)


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


# --------------------------------------------------------------------------------------------- workers
def work_levelset(args) -> dict:
    sys.path.insert(0, str(ROOT))
    from visreach.core.grid import Axis, Grid
    from visreach.core.problem import Problem
    from visreach.plugins.solvers.levelset import LevelSetConfig, LevelSetSolver

    n = args.points
    grid = Grid(tuple(Axis(name, lo, hi, n) for name, lo, hi in zip(("px", "py", "theta"), LO, HI)))
    PX, PY, TH = np.meshgrid(*grid.coordinates, indexing="ij")
    field = np.stack(taxinet_field(PX, PY, TH), -1)
    target = 10 - np.abs(PX)
    del PY, TH
    solver = LevelSetSolver(LevelSetConfig(accuracy=args.accuracy, converge=args.converge or None), None)
    t0 = time.perf_counter()
    solver.solve(Problem(grid, field, "brt", target, 0.05))
    first = time.perf_counter() - t0
    problem = Problem(grid, field, "brt", target, args.horizon)
    del field, target, PX
    c0, t0 = _cpu_s(), time.perf_counter()
    sol = solver.solve(problem)
    wall, cpu = time.perf_counter() - t0, _cpu_s() - c0
    np.save(args.out, sol.value <= 0)
    return {"wall": wall, "cpu": cpu, "first": first, "steps": sol.steps, "time": sol.time, "stop": sol.stop_reason,
            "rss": _peak_rss_mb(), "tube": float((sol.value <= 0).mean()), "threads": sol.info["threads"]}


def work_hj(args) -> dict:
    import jax.numpy as jnp
    import hj_reachability as hj

    n = args.points
    grid = hj.Grid.from_lattice_parameters_and_boundary_conditions(hj.sets.Box(LO, HI), (n, n, n))
    empty = hj.sets.Box(jnp.zeros(0), jnp.zeros(0))

    class ClosedLoop(hj.Dynamics):
        """No control, no disturbance: H = grad V . f(x); |f_i(x)| as the dissipation, so that its
        Lax-Friedrichs flux is the exact upwind flux of a linear Hamiltonian."""

        def __init__(self):
            super().__init__("max", "min", empty, empty)

        def __call__(self, state, control, disturbance, time):
            return jnp.array(taxinet_field(state[0], state[1], state[2], jnp))

        def optimal_control_and_disturbance(self, state, time, grad_value):
            return jnp.zeros(0), jnp.zeros(0)

        def partial_max_magnitudes(self, state, time, value, grad_value_box):
            return jnp.abs(self(state, None, None, time))

    settings = hj.SolverSettings.with_accuracy(
        args.accuracy, hamiltonian_postprocessor=hj.solver.backwards_reachable_tube)
    target = 10 - jnp.abs(grid.states[..., 0])
    dyn = ClosedLoop()
    t0 = time.perf_counter()
    hj.step(settings, dyn, grid, 0.0, target, -0.05, progress_bar=False).block_until_ready()
    first = time.perf_counter() - t0
    c0, t0 = _cpu_s(), time.perf_counter()
    value = hj.step(settings, dyn, grid, 0.0, target, -args.horizon, progress_bar=False).block_until_ready()
    wall, cpu = time.perf_counter() - t0, _cpu_s() - c0
    value = np.asarray(value)
    np.save(args.out, value <= 0)
    return {"wall": wall, "cpu": cpu, "first": first, "steps": cfl_steps(n, args.horizon), "time": args.horizon,
            "stop": "horizon", "rss": _peak_rss_mb(), "tube": float((value <= 0).mean()), "threads": None}


# --------------------------------------------------------------------------------------------- driver
def spawn(worker: str, accuracy: str, converge: float | None, args, out: Path) -> dict:
    cmd = [sys.executable, __file__, "--worker", worker, "--accuracy", accuracy, "--points", str(args.points),
           "--horizon", str(args.horizon), "--out", str(out)]
    cmd += ["--converge", str(converge or 0)]  # 0: run to the horizon
    res = subprocess.run(cmd, capture_output=True, text=True, env=os.environ.copy())
    if res.returncode:
        raise RuntimeError(f"{worker} {accuracy} failed:\n{res.stderr[-3000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--points", type=int, default=101)
    ap.add_argument("--horizon", type=float, default=10.0)
    ap.add_argument("--converge", type=float, default=1e-2,
                    help="threshold of the second levelset solve, max |dV|/dt (helperOC's 1e-3 per 0.1 s)")
    ap.add_argument("--accuracies", default="low,high")
    ap.add_argument("--no-hj", action="store_true")
    ap.add_argument("--worker", choices=("levelset", "hj"))
    ap.add_argument("--accuracy", default="high")
    ap.add_argument("--out")
    args = ap.parse_args()
    if args.worker:
        print(json.dumps((work_levelset if args.worker == "levelset" else work_hj)(args)))
        return

    try:
        import hj_reachability  # noqa: F401

        have_hj = not args.no_hj
    except ImportError:
        have_hj = False
    n = args.points
    print(f"TaxiNet-ideal BRT, {n}^3 = {n**3:,} nodes, horizon {args.horizon} s, float32, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")
    head = f"{'solver':<17}{'accuracy':<9}{'stop':<15}{'wall s':>8}{'steps':>7}{'ms/step':>9}" \
           f"{'cpu s':>8}{'first s':>9}{'peak MB':>9}{'tube %':>8}"
    print(head)
    print("-" * len(head))
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for acc in args.accuracies.split(","):
            jobs = [("levelset", None), ("levelset", args.converge)] + ([("hj", None)] if have_hj else [])
            for worker, conv in jobs:
                out = Path(tmp) / f"{worker}-{acc}-{conv}.npy"
                r = spawn(worker, acc, conv, args, out)
                r["mask"] = np.load(out)
                rows[(worker, acc, conv)] = r
                name = "levelset" if worker == "levelset" else "hj_reachability"
                stop = r["stop"] if r["stop"] == "horizon" else f"conv@{r['time']:.2f}s"
                print(f"{name:<17}{acc:<9}{stop:<15}{r['wall']:>8.2f}{r['steps']:>7}"
                      f"{1e3 * r['wall'] / max(r['steps'], 1):>9.2f}{r['cpu']:>8.2f}{r['first']:>9.2f}{r['rss']:>9.0f}"
                      f"{100 * r['tube']:>8.3f}", flush=True)
        print()
        for acc in args.accuracies.split(","):
            ls, lc = rows[("levelset", acc, None)], rows[("levelset", acc, args.converge)]
            agree_c = float((ls["mask"] == lc["mask"]).mean())
            line = f"{acc:<5} levelset horizon vs converged: tubes agree on {100 * agree_c:.4f}% of cells"
            print(line)
            if have_hj:
                h = rows[("hj", acc, None)]
                agree = float((ls["mask"] == h["mask"]).mean())
                print(f"{acc:<5} levelset {ls['wall']:.2f} s vs hj_reachability {h['wall']:.2f} s: "
                      f"{h['wall'] / ls['wall']:.1f}x faster (CPU time {h['cpu'] / ls['cpu']:.1f}x); peak RSS {ls['rss']:.0f} vs {h['rss']:.0f} MB; "
                      f"tubes agree on {100 * agree:.4f}% of cells ({int((ls['mask'] != h['mask']).sum())} differ)")


if __name__ == "__main__":
    main()

"""Adaptive against uniform sampling, side by side in one run, for each variant asked for.

Three ways of sampling the same spec, each on a fresh store (so every render is counted):
  reference: uniform at the solve grid's resolution;
  given:     uniform on the spec's sample_points (specs/taxinet.yaml: the paper's 41 x 101 x 41);
  adaptive:  analysis.sampling {mode: adaptive, start: --start, band: --band}, refined up to the
             solve grid's resolution.
For each: observations rendered, wall time, the tube's cell agreement with the reference, and the
agreement with real closed-loop rollouts (the variant's own sensor and policy at every RK stage, no
grid) from --rollouts seeded random states more than one cell from the reference tube's boundary.

    .venv/bin/python benchmarks/adaptive.py --spec specs/taxinet.yaml --variant nominal --variant night \\
        --start px=16,py=16,theta=16 --set system.states.px.points=61 --set system.states.py.points=61 \\
        --set system.states.theta.points=61
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from visreach.core.engine import verify  # noqa: E402
from visreach.core.loader import load_spec  # noqa: E402
from visreach.core.sampling import LocalExecutor, Plan  # noqa: E402
from visreach.core.sampling.adaptive import boundary  # noqa: E402
from visreach.core.simulate import ClosedLoop  # noqa: E402


def methods(base: list[str], loaded, start: dict[str, int], band: int, levels: int) -> dict[str, list[str]]:
    grid = loaded.base.grid
    return {
        "reference": base + ["analysis.sampling.mode=uniform"]
                          + [f"analysis.sample_points.{a.name}={a.points}" for a in grid.axes],
        "given": base + ["analysis.sampling.mode=uniform"],
        # refined up to the solve grid's resolution, as the reference is sampled
        "adaptive": base + [f"analysis.sample_points.{a.name}={a.points}" for a in grid.axes]
                         + ["analysis.sampling.mode=adaptive", f"analysis.sampling.band={band}",
                            f"analysis.sampling.max_levels={levels}"]
                         + [f"analysis.sampling.start.{k}={v}" for k, v in start.items()],
    }


def observations(result) -> int:
    """Renders the method needs from a cold store (a finer level's copies of coarser nodes not counted)."""
    if result.levels:
        return sum(level["observations"] - level["copies"] for level in result.levels)
    v = result.variant
    return Plan.make(v.sample_grid, v.system.depends_on, v.spec.analysis.batch_size).n_poses


def clear_states(reference, n: int, seed: int) -> np.ndarray:
    """Seeded random states whose whole neighbourhood (one cell) lies on one side of the boundary."""
    grid = reference.variant.grid
    edge = boundary(reference.solution.value, grid)
    grown = edge.copy()
    for d in range(grid.ndim):
        grown |= np.roll(edge, 1, axis=d) | np.roll(edge, -1, axis=d)
    lo = np.array([a.lo for a in grid.axes])
    hi = np.array([a.hi for a in grid.axes])
    rng = np.random.default_rng(seed)
    kept = []
    while sum(len(k) for k in kept) < n:
        x = lo + (hi - lo) * rng.random((4 * n, grid.ndim))
        index = tuple(np.clip(np.rint((x[:, d] - a.lo) / a.spacing).astype(int), 0, a.points - 1)
                      for d, a in enumerate(grid.axes))
        kept.append(x[~grown[index]])
    return np.concatenate(kept)[:n]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--spec", default=str(ROOT / "specs" / "taxinet.yaml"))
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--variant", dest="variants", action="append")
    parser.add_argument("--method", dest="only", action="append", choices=["reference", "given", "adaptive"],
                        help="run only these (default: all three; the reference is always run)")
    parser.add_argument("--start", default="px=26,py=26,theta=26")
    parser.add_argument("--band", type=int, default=1)
    parser.add_argument("--levels", type=int, default=4)
    parser.add_argument("--rollouts", type=int, default=200)
    parser.add_argument("--dt", type=float, default=0.05)
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--keep", type=Path, default=None,
                        help="keep each method's stores here, so a rerun reuses them (its times then say "
                             "what reuse costs, not a cold run)")
    args = parser.parse_args()
    start = {k: int(v) for k, v in (item.split("=") for item in args.start.split(","))}
    loaded = load_spec(Path(args.spec), args.overrides)
    variants = args.variants or list(loaded.variants)
    grid = loaded.base.grid
    print(f"{loaded.name}: solve grid {' x '.join(map(str, grid.shape))}, adaptive start {start}, band {args.band}, "
          f"{args.rollouts} rollouts (dt {args.dt}), variants {', '.join(variants)}", flush=True)
    recipes = methods(list(args.overrides), loaded, start, args.band, args.levels)
    if args.only:
        recipes = {k: v for k, v in recipes.items() if k == "reference" or k in args.only}
    for name in variants:
        results, walls = {}, {}
        for method, overrides in recipes.items():
            out = (args.keep / f"{method}-{name}") if args.keep else Path(tempfile.mkdtemp(prefix=f"visreach-{method}-"))
            try:
                t = time.perf_counter()
                (results[method],) = verify(load_spec(Path(args.spec), overrides), out, variants=[name],
                                            log=lambda m: None, executor=LocalExecutor(args.workers))
                walls[method] = time.perf_counter() - t
            finally:
                if not args.keep:
                    shutil.rmtree(out, ignore_errors=True)
            print(f"  [{name}] {method}: {observations(results[method]):,} renders, {walls[method]:.1f} s", flush=True)
        reference = results["reference"]
        x0 = clear_states(reference, args.rollouts, args.seed)
        loop = ClosedLoop(reference.variant)
        t = time.perf_counter()
        try:
            failed = loop.rollout(x0, reference.variant.spec.analysis.horizon, args.dt).failed
        finally:
            loop.close()
        print(f"\n[{name}] {len(x0)} rollouts from states more than one cell from the reference's boundary, "
              f"{int(failed.sum())} fail ({time.perf_counter() - t:.0f} s)")
        print(f"  {'method':<10} {'renders':>9} {'of ref':>7} {'wall s':>8} {'cells agree':>12} {'rollouts agree':>15}")
        ref_renders = observations(reference)
        for method, r in results.items():
            predicted = r.variant.grid.interpolate(r.solution.value, x0) <= 0
            if r.variant.spec.analysis.type == "brat":
                predicted = ~predicted
            agree = (r.failing == reference.failing).mean()
            print(f"  {method:<10} {observations(r):>9,} {observations(r) / ref_renders:>7.1%} {walls[method]:>8.1f} "
                  f"{agree:>12.4%} {(predicted == failed).mean():>15.2%}")
        for level in results.get("adaptive", reference).levels:
            print(f"    adaptive level {level['level']}: {level['sample_grid']}, {level['observations']:,} observations, "
                  f"{level['rendered']:,} rendered ({level['batches']} of {level['of_batches']} tiles, "
                  f"{level.get('solves', 1)} solves), tube {level['tube_cells']:,} cells, "
                  f"changed {level['tube_change_cells']}", flush=True)


if __name__ == "__main__":
    main()

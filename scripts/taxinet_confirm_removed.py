"""Real-sensor rollouts from the vision-induced cells a mitigated variant's tube no longer holds: seeded
grid states at 5 m/s in unmonitored's tube minus ideal's, outside the variant's tube, each more than one
cell from both tubes' boundaries, rolled out with the real camera and networks at a long horizon
(control held 0.1 s). A removed cell is confirmed where the variant's rollout stays on the runway and
the unmonitored one leaves it.

    python scripts/taxinet_confirm_removed.py SPEC RUN_DIR [--variant nominal] [--also slow,ideal]
        [--n 20] [--seconds 40] [--cells removed|newly [--with-band]|kept] [--set KEY=VALUE ...]

`--cells kept` rolls out from the cells the original's tube calls safe within one cell of its boundary,
where every new failure of retraining has lain: a retrained network that fails there where the original
does not has made a new failure that the variant's tube may have missed.

A retrained network is verified in another run (`visreach improve`'s round-K/run, with its own spec):
there give that spec and run, `--variant unmonitored`, and the round-0 spec and run as
`--base-spec`/`--base-run`, whose unmonitored and ideal tubes the removed cells are taken from and whose
unmonitored loop (the original network) is rolled out beside the retrained one.
"""

import argparse

import numpy as np

from visreach.analysis.data import from_h5
from visreach.analysis.failures import on_grid
from visreach.core.loader import load_spec
from visreach.core.simulate import ClosedLoop
from visreach.mitigation.dataset import near_boundary


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("spec")
    ap.add_argument("run")
    ap.add_argument("--variant", default="nominal")
    ap.add_argument("--also", default="")
    ap.add_argument("--n", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=40.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--cells", choices=("removed", "newly", "kept"), default="removed",
                    help="roll out from removed vision-induced cells, from newly failing ones (more than one cell "
                         "from the original tube's boundary), or from the original's safe cells at its boundary")
    ap.add_argument("--with-band", action="store_true",
                    help="--cells newly: every newly failing cell, those within one cell of the boundary too")
    ap.add_argument("--base-spec", help="the spec of the run with the original network (default: SPEC)")
    ap.add_argument("--base-run", help="that run (default: RUN)")
    ap.add_argument("--unmonitored", default="unmonitored",
                    help="the variant with the original network alone (night-unmonitored for the night variants)")
    args = ap.parse_args()
    um = args.unmonitored
    loaded = load_spec(args.spec, tuple(args.overrides))
    datas = from_h5(args.run, loaded)
    base_loaded = load_spec(args.base_spec, tuple(args.overrides)) if args.base_spec else loaded
    base_datas = from_h5(args.base_run, base_loaded) if args.base_run else datas
    for name, held in ((um, base_datas), (args.variant, datas), ("ideal", base_datas)):
        if name not in held:
            ap.error(f"the run holds no variant {name!r} (it holds {', '.join(held)})")
    base, d = base_datas[um], datas[args.variant]
    grid = base.grid
    tube = on_grid(d, grid)
    band0 = near_boundary(base.tube, 1, grid.periodic)
    if args.cells == "removed":
        cells = base.tube & ~on_grid(base_datas["ideal"], grid) & ~tube & ~band0 & ~near_boundary(tube, 1, grid.periodic)
    elif args.cells == "newly":  # the other way: cells the variant fails from and the original did not
        cells = tube & ~base.tube & (np.ones_like(band0) if args.with_band else ~band0)
    else:  # kept: safe for the original, within one cell of its tube, where regressions appear
        cells = ~base.tube & band0
    at5 = np.zeros_like(cells)
    at5[..., -1] = True  # the last speed node: 5 m/s
    pool = np.flatnonzero(cells & at5)
    n = min(args.n, len(pool))
    print(f"{len(pool)} {args.cells} cells at 5 m/s; rolling out {n} for {args.seconds:g} s")
    pick = np.sort(np.random.default_rng(args.seed).choice(pool, n, replace=False))
    idx = np.unravel_index(pick, grid.shape)
    x0 = np.stack([grid.axes[k].nodes[idx[k]] for k in range(grid.ndim)], axis=1)
    outcome = {}
    # the variant's loop, then the original network's (the base run's unmonitored), then the others
    loops = [(args.variant, loaded.variants[args.variant])]
    if args.base_run or args.variant != um:
        loops.append((um if not args.base_run else f"original {um}", base_loaded.variants[um]))
    loops += [(a, loaded.variants[a]) for a in args.also.split(",") if a]
    if len(loops) < 2:
        ap.error(f"--variant {um}: give --base-run (and --base-spec), the run with the original network")
    for name, variant in loops:
        loop = ClosedLoop(variant)
        try:
            ro = loop.rollout(x0, args.seconds, 0.1, hold=True, live_only=True)
        finally:
            loop.close()
        outcome[name] = ro
        print(f"{name}: {int(ro.failed.sum())} of {n} fail within {args.seconds:g} s", flush=True)
    original = loops[1][0]
    if args.cells in ("newly", "kept"):
        ok = outcome[args.variant].failed & ~outcome[original].failed
        print(f"{'confirmed newly failing' if args.cells == 'newly' else 'new failures'}: {int(ok.sum())} of {n} "
              f"({args.variant} fails, {original} safe)")
    else:
        ok = ~outcome[args.variant].failed & outcome[original].failed
        print(f"confirmed removed: {int(ok.sum())} of {n} ({args.variant} safe, {original} fails)")
    for i in range(n):
        cells = " ".join(f"{name} {'fails at %.1f s' % ro.failure_time[i] if ro.failed[i] else 'safe'};"
                         for name, ro in outcome.items())
        print(f"  px {x0[i, 0]:.2f} py {x0[i, 1]:.1f} theta {x0[i, 2]:.1f} v {x0[i, 3]:g}: {cells}")


if __name__ == "__main__":
    main()

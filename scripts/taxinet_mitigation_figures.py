"""The figures docs/mitigation.md quotes for a finished run of a monitored TaxiNet spec
(specs/taxinet-recover.yaml, specs/taxinet-brake.yaml): per variant, the tube, its horizon check, the
vision-induced cells it removes (unmonitored's tube minus ideal's, no longer in its tube), the cells
newly failing (in its tube, not in unmonitored's; and those more than one cell from unmonitored's
boundary), and for a monitored variant how often its monitor fires on the sampled states that
unmonitored's tube calls safe (false fires; all speeds, and at 5 m/s).

    python scripts/taxinet_mitigation_figures.py SPEC RUN_DIR [--unmonitored NAME] [--set KEY=VALUE ...]
"""

import argparse

import numpy as np

from visreach.analysis.data import from_h5
from visreach.analysis.failures import on_grid
from visreach.core.loader import load_spec
from visreach.mitigation.dataset import near_boundary


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("spec")
    ap.add_argument("run")
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--unmonitored", default="unmonitored",
                    help="the variant with the network alone (night-unmonitored for the night variants)")
    args = ap.parse_args()
    loaded = load_spec(args.spec, tuple(args.overrides))
    datas = from_h5(args.run, loaded)
    for name in (args.unmonitored, "ideal"):
        if name not in datas:
            ap.error(f"the run holds no variant {name!r} (it holds {', '.join(datas)})")
    base, ideal = datas[args.unmonitored], datas["ideal"]
    vision = base.tube & ~on_grid(ideal, base.grid)
    band = near_boundary(base.tube, 1, base.grid.periodic)
    print(f"vision-induced cells (unmonitored minus ideal): {int(vision.sum()):,} of {vision.size:,}")
    print("| variant | tube | horizon check | vision-induced removed | newly failing (> 1 cell from boundary) "
          "| false fires (all speeds / 5 m/s) |")
    print("|---|---|---|---|---|---|")
    for name, d in datas.items():
        tube = on_grid(d, base.grid)
        check = d.solver.get("horizon_check", {})
        status = check.get("status", "?") + (f" ({check['change_share']:.1%} in {check['extension_s']:g} s more)"
                                             if "change_share" in check else "")
        removed = int((vision & ~tube).sum())
        new = tube & ~base.tube
        row = [name, f"{d.volume_fraction:.2%}", status,
               "-" if name in (args.unmonitored, "ideal") else f"{removed:,} ({removed / max(vision.sum(), 1):.1%})",
               "-" if name == args.unmonitored else f"{int(new.sum()):,} ({int((new & ~band).sum()):,})"]
        fires = d.diagnostics.get("monitor_fires")
        if fires is not None:
            fires = np.asarray(fires) > 0.5
            safe = ~on_grid(base, d.sample_grid)
            at5 = (slice(None),) * (safe.ndim - 1) + (-1,)  # the last speed node, 5 m/s
            row.append(f"{fires[safe].mean():.1%} / {fires[at5][safe[at5]].mean():.1%}")
        else:
            row.append("-")
        print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()

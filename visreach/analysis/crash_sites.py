"""What the failing closed loop hits from a mode: rollouts with the real sensor and policy from seeded
cells deep in each vision-induced mode, grouped by the named part of the obstacle set they end on
(SetSource.parts). A large mode is often several failures; where they crash tells them apart."""

from __future__ import annotations

from collections import Counter

import numpy as np

from .modes import interior_distance
from .trajectories import DEFAULT_DT, simulate

SAMPLES = 24  # rollouts per mode: batched, so about the cost of a few single rollouts


def crash_sites(sets: list, datas: dict, loops, samples: int = SAMPLES, seed: int = 0, dt: float = DEFAULT_DT,
                log=print) -> None:
    """Fill fs.crash_sites[mode id] for the vision-induced modes of brat problems whose obstacle set
    names its parts; nothing happens (and nothing is rolled out) where it does not."""
    for fs in sets:
        variant = datas[fs.actual].variant
        if fs.kind != "vision" or variant is None or variant.spec.analysis.type != "brat" or not fs.modes:
            continue
        loop = loops.get(fs.actual)
        if not loop[0].sets.names_parts():
            continue
        for m in fs.modes:
            inside = fs.labels == m.id
            depth = interior_distance(inside, fs.grid.periodic)
            flat = np.flatnonzero(inside)
            # spread over the whole mode, but more than a cell inside it, where the grid's verdict is sure
            inner = flat[depth.ravel()[flat] > 1]
            pool = inner if len(inner) else flat
            rng = np.random.default_rng([seed, m.id])
            pick = rng.choice(pool, size=min(samples, len(pool)), replace=False)
            idx = np.unravel_index(pick, inside.shape)
            x0 = np.stack([fs.grid.axes[d].nodes[i] for d, i in enumerate(idx)], axis=1)
            log(f"report: {len(x0)} {fs.actual} rollouts from mode M{m.id} of {fs.key}: what they hit")
            trajs = simulate(variant, x0, dt=dt, loop=loop, frames=1)
            hits = Counter(t.hit for t in trajs if t.hit)
            example = {}
            for t in trajs:
                if t.hit and t.hit not in example:
                    example[t.hit] = t.x0
            fs.crash_sites[m.id] = {
                "samples": len(trajs), "seed": seed,
                "failed": sum(bool(t.failed) for t in trajs),
                "timed_out": sum(t.timed_out for t in trajs),
                "hits": [{"part": p, "rollouts": n, "example_start": example[p]} for p, n in hits.most_common()],
            }

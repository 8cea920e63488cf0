"""How far the tube can be trusted: the share of a small seeded sample of grid states, each more than
one cell from the tube's boundary, where a rollout with the real sensor and policy agrees with it
(it fails exactly where the tube says it does).

The tube comes from a field sampled at grid nodes and interpolated, so it is an approximation; this
number measures that approximation where the grid's resolution is not the question.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .modes import interior_distance
from .trajectories import DEFAULT_DT, simulate

MARGIN = 1.0  # cells: a sampled state lies further than this from the tube's boundary
SHOWN = 8  # disagreements listed in the report


@dataclass(frozen=True)
class Agreement:
    variant: str
    seed: int
    inside: int  # sampled states in the tube
    outside: int
    agree_inside: int  # ... whose rollout fails
    agree_outside: int  # ... whose rollout does not
    disagreements: tuple[dict, ...]
    skipped: str = ""

    @property
    def states(self) -> int:
        return self.inside + self.outside

    @property
    def rate(self) -> float | None:
        return (self.agree_inside + self.agree_outside) / self.states if self.states else None

    def to_json(self) -> dict:
        return {"variant": self.variant, "seed": self.seed, "states": self.states, "in_tube": self.inside,
                "outside_tube": self.outside, "agree_in_tube": self.agree_inside,
                "agree_outside_tube": self.agree_outside, "rate": self.rate, "margin_cells": MARGIN,
                "disagreements": list(self.disagreements), "skipped": self.skipped or None}


def sample_states(data, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Up to n grid indices [k, ndim], half in the tube and half outside where both have enough
    states more than MARGIN cells from its boundary, none inside the failure set, goal or obstacles
    (where a rollout ends at its first step and agreement says nothing); and whether each is in the tube."""
    tube = np.asarray(data.tube, bool)
    periodic = data.grid.periodic
    far = np.where(tube, interior_distance(tube, periodic), interior_distance(~tube, periodic)) > MARGIN
    far &= ~(np.asarray(data.target) <= 0)
    if data.obstacle is not None:
        far &= ~(np.asarray(data.obstacle) <= 0)
    rng = np.random.default_rng(seed)
    inside, outside = np.flatnonzero(far & tube), np.flatnonzero(far & ~tube)
    k_in = min(len(inside), max(n // 2, n - len(outside)))
    k_out = min(len(outside), n - k_in)
    flat = np.concatenate([rng.choice(inside, k_in, replace=False), rng.choice(outside, k_out, replace=False)])
    return np.stack(np.unravel_index(flat.astype(int), tube.shape), axis=1), tube.ravel()[flat]


def measure(data, loop, n: int, seed: int = 0, dt: float = DEFAULT_DT) -> Agreement:
    """Roll out `data`'s variant from the sampled states (one batch) and count where it agrees."""
    if data.mode == "brs":
        return Agreement(data.name, seed, 0, 0, 0, 0, (), "a brs tube holds the states in the set at the horizon "
                         "exactly, which one rollout's outcome does not measure")
    idx, in_tube = sample_states(data, n, seed)
    if len(idx) == 0:
        return Agreement(data.name, seed, 0, 0, 0, 0, (), f"no grid state lies more than {MARGIN:g} cell from the "
                         "tube's boundary outside the sets")
    grid = data.grid
    x0 = np.stack([grid.axes[d].nodes[idx[:, d]] for d in range(grid.ndim)], axis=1)
    trajs = simulate(data.variant, x0, dt=dt, loop=loop, frames=0)
    failed = np.array([t.failed for t in trajs])
    wrong = []
    for k in np.flatnonzero(failed != in_tube)[:SHOWN]:
        wrong.append({"state": {a.name: float(x0[k, d]) for d, a in enumerate(grid.axes)},
                      "in_tube": bool(in_tube[k]), "rollout": trajs[k].outcome(long=True)})
    return Agreement(data.name, seed, int(in_tube.sum()), int((~in_tube).sum()), int((failed & in_tube).sum()),
                     int((~failed & ~in_tube).sum()), tuple(wrong))

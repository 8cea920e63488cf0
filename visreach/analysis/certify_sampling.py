"""Where certify's states come from: i.i.d. uniform draws of continuous states (not grid nodes) from
the part of the grid's box that the tube calls safe, from the tube itself, and from a band of cells
either side of its boundary.

A state's verdict is read from the value function interpolated at it (multilinear, as the solver
interpolates), so "the tube's complement" is a set of continuous states whose nodes agree with the
stored `tube` array. Each stream is a fixed sequence of candidates from its own seeded generator,
thinned by rejection: the first n states of a stream are the same whatever n is, which is what
lets a larger N roll out only what is new.
"""

from __future__ import annotations

import zlib

import numpy as np
from scipy import ndimage

from ..core.sets import ProblemSets

STREAMS = ("safe", "tube", "band")
CANDIDATES = 8192  # candidates drawn per round of rejection; fixed, so that a stream's order is too
MAX_ROUNDS = 200  # a set this rare in the box (under ~1e-6 of it) is reported empty, not hunted for


class EmptySet(Exception):
    """The region a stream draws from holds too little of the box for the states asked: `have` of them
    fell in it out of DRAWN candidates (none: the region is empty, or rarer than ~1e-6 of the box)."""

    def __init__(self, message: str, have: int = 0):
        super().__init__(message)
        self.have = have


DRAWN = MAX_ROUNDS * CANDIDATES  # the most candidates a stream draws: no stream can give more states


class StateSampler:
    """Draws for one solved variant (`VariantData` with its spec's variant attached)."""

    def __init__(self, data, band_cells: int = 3):
        self.data = data
        self.grid = data.grid
        self.mode = data.mode
        axes = self.grid.axes
        self.lo = np.array([a.lo for a in axes])
        # a periodic axis excludes its upper end; another ends at its last node
        self.hi = np.array([a.hi if a.periodic else a.nodes[-1] for a in axes])
        self.band_cells = band_cells
        self.band_nodes = band(np.asarray(data.tube, bool), self.grid.periodic, band_cells)
        self.sets = ProblemSets.of(data.variant) if data.variant is not None else None

    def close(self) -> None:
        if self.sets is not None:
            self.sets.close()

    # --- what a continuous state is, to the tube
    def value(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(self.grid.interpolate(np.asarray(self.data.value, np.float64), x), np.float64)

    def margin(self, x: np.ndarray) -> np.ndarray:
        """How far inside the safe side a state is, in the value's units: V for brt (safe where V > 0),
        -V for brat (the reach-avoid set is V <= 0). The certificate corrects this level."""
        v = self.value(x)
        return -v if self.mode == "brat" else v

    def in_tube(self, x: np.ndarray) -> np.ndarray:
        v = self.value(x)
        return v > 0 if self.mode == "brat" else v <= 0

    def failing_now(self, x: np.ndarray) -> np.ndarray:
        """In the failure set (brt) or an obstacle (brat) already: a rollout from there ends at t = 0."""
        if self.mode == "brat":
            return np.zeros(len(x), bool) if self.sets.obstacle is None else self.sets.obstacle(x) <= 0
        return self.sets.target(x) <= 0

    def nearest(self, x: np.ndarray) -> tuple[np.ndarray, ...]:
        idx = []
        for d, a in enumerate(self.grid.axes):
            i = np.rint((x[:, d] - a.lo) / a.spacing).astype(np.int64)
            idx.append(np.mod(i, a.points) if a.periodic else np.clip(i, 0, a.points - 1))
        return tuple(idx)

    def accepts(self, stream: str, x: np.ndarray) -> np.ndarray:
        if stream == "safe":
            return ~self.in_tube(x)
        if stream == "tube":
            return self.in_tube(x) & ~self.failing_now(x)
        if stream == "band":
            return self.band_nodes[self.nearest(x)] & ~self.failing_now(x)
        raise ValueError(stream)

    def draw(self, stream: str, n: int, seed: int) -> np.ndarray:
        """The first n states [n, ndim] of this stream for this seed and variant."""
        rng = np.random.default_rng([seed, STREAMS.index(stream), zlib.crc32(self.data.name.encode())])
        out, have = [], 0
        for _ in range(MAX_ROUNDS):
            if have >= n:
                break
            x = self.lo + rng.random((CANDIDATES, self.grid.ndim)) * (self.hi - self.lo)
            keep = x[self.accepts(stream, x)]
            out.append(keep)
            have += len(keep)
        else:
            if have < n:
                raise EmptySet(f"{stream}: {have} of {DRAWN} uniform states of the box fell in it", have)
        return np.concatenate(out)[:n] if out else np.zeros((0, self.grid.ndim))


def band(tube: np.ndarray, periodic: tuple[bool, ...], cells: int) -> np.ndarray:
    """Nodes within `cells` cells (Euclidean, in index units) of a node with the other verdict, on
    either side. The edge of a non-periodic axis is not a boundary: the grid is continued there."""
    def distance_to(other: np.ndarray) -> np.ndarray:
        width = cells + 1
        padded = other
        for d, per in enumerate(periodic):
            pad = [(0, 0)] * other.ndim
            pad[d] = (width, width)
            padded = np.pad(padded, pad, mode="wrap" if per else "edge")
        dist = ndimage.distance_transform_edt(~padded)
        return dist[tuple(slice(width, -width) for _ in range(other.ndim))]

    near_outside = distance_to(~tube) <= cells  # tube nodes near a safe node
    near_inside = distance_to(tube) <= cells
    return np.where(tube, near_outside, near_inside)

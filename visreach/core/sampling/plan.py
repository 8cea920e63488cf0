"""How the sample grid is cut: tiles of whole poses, sampled in tasks of many tiles.

States are grouped by the sensor's `depends_on` dimensions (the "pose"), so each distinct pose is
rendered once and its features serve every state that shares it. The store's unit (a "batch", what
is marked done) is a tile: a small box of neighbouring poses, 2 x 2 x 2 for a 3-D pose, rather than
a run of rows in C order, so that adaptive sampling renders little more than the band around the
tube's boundary. A worker's unit is a task, up to `batch_size` states' worth of tiles, so that the
per-task costs (a message, a write, a flush) stay small beside the renders.

The store keeps tile b in rows [b * poses_per_batch, b * poses_per_batch + size(b)): every tile
has a slot of the same size (tiles at the grid's far edges are smaller and leave the rest of
their slot unused).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..grid import Grid

# Poses in a tile, at most. On the TaxiNet camera, boundary bands of one cell cost 38k renders with
# single poses, 52k with 2 x 2 x 2 tiles and 71k with 4 x 4 x 4 (estimated from a 101^3 tube).
MAX_TILE = 8


@dataclass(frozen=True)
class Plan:
    """How the sample grid is cut: pose dims (rendered) x rest dims (reusing the pose's image)."""

    grid: Grid
    pose_dims: tuple[str, ...]
    rest_dims: tuple[str, ...]
    tile: tuple[int, ...]  # poses per tile along each pose dim
    task_tiles: int = 1  # tiles per worker task

    @classmethod
    def make(cls, grid: Grid, depends_on: tuple[str, ...], batch_size: int) -> "Plan":
        pose = tuple(n for n in grid.names if n in depends_on)
        rest = tuple(n for n in grid.names if n not in depends_on)
        per_pose = math.prod(grid.axis(n).points for n in rest)
        budget = max(1, batch_size // per_pose)
        tile = tile_shape([grid.axis(n).points for n in pose], budget)
        return cls(grid, pose, rest, tile, max(1, budget // math.prod(tile)))

    def tasks(self, tiles: list[int]) -> tuple[tuple[int, ...], ...]:
        """`tiles` (in increasing order) cut into worker tasks of `task_tiles` each."""
        tiles = sorted(tiles)
        return tuple(tuple(tiles[i:i + self.task_tiles]) for i in range(0, len(tiles), self.task_tiles))

    @property
    def pose_grid(self) -> Grid:
        return self.grid.sub(self.pose_dims)

    @property
    def rest_grid(self) -> Grid:
        return self.grid.sub(self.rest_dims)

    @property
    def pose_shape(self) -> tuple[int, ...]:
        return tuple(self.grid.axis(n).points for n in self.pose_dims)

    @property
    def n_poses(self) -> int:
        return self.pose_grid.size if self.pose_dims else 1

    @property
    def per_pose(self) -> int:
        return self.rest_grid.size if self.rest_dims else 1

    @property
    def poses_per_batch(self) -> int:
        """The size of every batch's slot in the store: a full tile."""
        return math.prod(self.tile)

    @property
    def tiles(self) -> tuple[int, ...]:
        """Tiles along each pose dim."""
        return tuple(math.ceil(n / t) for n, t in zip(self.pose_shape, self.tile))

    @property
    def n_batches(self) -> int:
        return math.prod(self.tiles)

    @property
    def n_slots(self) -> int:
        """Rows of the store: one full tile's slot per batch."""
        return self.n_batches * self.poses_per_batch

    def ranges(self, batch: int) -> list[range]:
        """The pose indices the tile covers, along each pose dim."""
        corner = np.unravel_index(batch, self.tiles) if self.pose_dims else ()
        return [range(int(c) * t, min((int(c) + 1) * t, n)) for c, t, n in zip(corner, self.tile, self.pose_shape)]

    def size(self, batch: int) -> int:
        return math.prod(len(r) for r in self.ranges(batch))

    def rows(self, batch: int) -> slice:
        """The batch's rows in the store."""
        start = batch * self.poses_per_batch
        return slice(start, start + self.size(batch))

    def pose_indices(self, batch: int) -> np.ndarray:
        """Flat indices (C order of the pose grid) of the batch's poses, in the batch's order."""
        if not self.pose_dims:
            return np.zeros(1, np.int64)
        mesh = np.meshgrid(*[np.arange(r.start, r.stop) for r in self.ranges(batch)], indexing="ij")
        return np.ravel_multi_index([m.reshape(-1) for m in mesh], self.pose_shape)

    def batch_states(self, batch: int) -> tuple[np.ndarray, np.ndarray]:
        """(pose states [b, k], full states [b * per_pose, n] in the grid's state order)."""
        if self.pose_dims:
            idx = np.unravel_index(self.pose_indices(batch), self.pose_shape)
            poses = np.stack([a.nodes[i] for a, i in zip(self.pose_grid.axes, idx)], axis=1)
        else:
            poses = np.zeros((1, 0))
        rest = self.rest_grid.states() if self.rest_dims else np.zeros((1, 0))
        b, r = poses.shape[0], rest.shape[0]
        full = np.empty((b * r, self.grid.ndim))
        for d, name in enumerate(self.grid.names):
            if name in self.pose_dims:
                full[:, d] = np.repeat(poses[:, self.pose_dims.index(name)], r)
            else:
                full[:, d] = np.tile(rest[:, self.rest_dims.index(name)], b)
        return poses, full

    @cached_property
    def slots(self) -> np.ndarray:
        """The store row of each pose, in C order of the pose grid."""
        out = np.empty(self.n_poses, np.int64)
        for b in range(self.n_batches):
            out[self.pose_indices(b)] = np.arange(self.rows(b).start, self.rows(b).stop)
        return out

    def batches_of(self, poses: np.ndarray) -> list[int]:
        """The batches holding any of the poses where the pose-grid-shaped mask `poses` is True."""
        if not self.pose_dims:
            return [0] if poses.any() else []
        idx = np.nonzero(poses.reshape(self.pose_shape))
        tile = [i // t for i, t in zip(idx, self.tile)]
        return sorted(set(np.ravel_multi_index(tile, self.tiles).tolist())) if len(idx[0]) else []

    def to_grid(self, values: np.ndarray) -> np.ndarray:
        """Store rows [n_slots, per_pose, ...] -> grid-shaped [*grid.shape, ...]."""
        rest_shape = tuple(self.grid.axis(n).points for n in self.rest_dims)
        trailing = values.shape[2:]
        arr = values[self.slots].reshape(self.pose_shape + rest_shape + trailing)
        order = self.pose_dims + self.rest_dims
        perm = [order.index(n) for n in self.grid.names] + list(range(len(order), arr.ndim))
        return np.ascontiguousarray(np.transpose(arr, perm))


def tile_shape(points: list[int], budget: int) -> tuple[int, ...]:
    """A tile of at most `budget` (and MAX_TILE) poses, as near a cube as the axes allow: grown by
    doubling the shortest edge that can still grow."""
    budget = min(budget, MAX_TILE)
    tile = [1] * len(points)
    while True:
        growable = [d for d in range(len(points)) if tile[d] < points[d]
                    and math.prod(tile) // tile[d] * min(2 * tile[d], points[d]) <= budget]
        if not growable:
            return tuple(tile)
        d = min(growable, key=lambda d: (tile[d], -d))
        tile[d] = min(2 * tile[d], points[d])

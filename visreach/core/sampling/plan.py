"""How the sample grid is cut into batches of whole poses.

States are grouped by the sensor's `depends_on` dimensions (the "pose"), so each distinct pose is
rendered once and its features serve every state that shares it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..grid import Grid


@dataclass(frozen=True)
class Plan:
    """How the sample grid is cut: pose dims (rendered) x rest dims (reusing the pose's image)."""

    grid: Grid
    pose_dims: tuple[str, ...]
    rest_dims: tuple[str, ...]
    poses_per_batch: int

    @classmethod
    def make(cls, grid: Grid, depends_on: tuple[str, ...], batch_size: int) -> "Plan":
        pose = tuple(n for n in grid.names if n in depends_on)
        rest = tuple(n for n in grid.names if n not in depends_on)
        per_pose = math.prod(grid.axis(n).points for n in rest)
        return cls(grid, pose, rest, max(1, batch_size // per_pose))

    @property
    def pose_grid(self) -> Grid:
        return self.grid.sub(self.pose_dims)

    @property
    def rest_grid(self) -> Grid:
        return self.grid.sub(self.rest_dims)

    @property
    def n_poses(self) -> int:
        return self.pose_grid.size if self.pose_dims else 1

    @property
    def per_pose(self) -> int:
        return self.rest_grid.size if self.rest_dims else 1

    @property
    def n_batches(self) -> int:
        return math.ceil(self.n_poses / self.poses_per_batch)

    def rows(self, batch: int) -> slice:
        start = batch * self.poses_per_batch
        return slice(start, min(start + self.poses_per_batch, self.n_poses))

    def batch_states(self, batch: int) -> tuple[np.ndarray, np.ndarray]:
        """(pose states [b, k], full states [b * per_pose, n] in the grid's state order)."""
        rows = self.rows(batch)
        poses = self.pose_grid.states(rows.start, rows.stop) if self.pose_dims else np.zeros((1, 0))
        rest = self.rest_grid.states() if self.rest_dims else np.zeros((1, 0))
        b, r = poses.shape[0], rest.shape[0]
        full = np.empty((b * r, self.grid.ndim))
        for d, name in enumerate(self.grid.names):
            if name in self.pose_dims:
                full[:, d] = np.repeat(poses[:, self.pose_dims.index(name)], r)
            else:
                full[:, d] = np.tile(rest[:, self.rest_dims.index(name)], b)
        return poses, full

    def to_grid(self, values: np.ndarray) -> np.ndarray:
        """[poses, per_pose, ...] in pose-major order -> grid-shaped [*grid.shape, ...]."""
        pose_shape = tuple(self.grid.axis(n).points for n in self.pose_dims)
        rest_shape = tuple(self.grid.axis(n).points for n in self.rest_dims)
        trailing = values.shape[2:]
        arr = values.reshape(pose_shape + rest_shape + trailing)
        order = self.pose_dims + self.rest_dims
        perm = [order.index(n) for n in self.grid.names] + list(range(len(order), arr.ndim))
        return np.ascontiguousarray(np.transpose(arr, perm))

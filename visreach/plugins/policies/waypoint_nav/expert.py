"""The expert that knows the map: cost-to-go to the goal by fast marching on the occupancy grid
(scikit-fmm), and the waypoint a fixed look-ahead along the optimal path.

The free space is the layout's floor at least `inflate` (the robot's radius) from every obstacle.
The cost-to-go T(p) is the length of the shortest collision-free path from p to the goal disc,
computed by `skfmm.distance` on a raster of `resolution` metres with the inflated obstacles
masked out. The optimal path from a position is followed by steepest descent of T over the
8-connected raster; the waypoint is the point `lookahead` metres along it (or the goal's centre, when
closer), and its heading is the path's direction there (over +-`heading_span` metres of path).

The shortest path hugs the inflated obstacles, and a robot that tracks a waypoint 1 m ahead at full
speed cuts its corners: with the shortest path, the expert crashed from 70% of the free floor
(docs/indoor-navigation.md). So the cost-to-go is a travel time, at a speed that falls from 1 to
`slow` within `clearance` metres of the inflated obstacles (clearance 0 gives the path length): the
path keeps to the middle of doorways and gives corners a berth where the floor allows it.

A robot that faces away from its path cannot reach a waypoint behind it with a forward-only spline,
so a waypoint more than `max_bearing` off the robot's heading is replaced by a turning waypoint:
`turn_radius` ahead at +-`max_bearing`, heading 2 * max_bearing, towards the side of the path.
"""

from __future__ import annotations

import math

import numpy as np

from visreach.worlds.layout import Layout

_STEPS = np.array([[-1, -1], [-1, 0], [-1, 1], [0, -1], [0, 1], [1, -1], [1, 0], [1, 1]])  # (diy, dix)
_LENGTHS = np.hypot(_STEPS[:, 0], _STEPS[:, 1])


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def to_robot_frame(points_xy: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """World points [B, 2] -> robot-frame points [B, 2] (x ahead, y left) for poses [B, 3]."""
    dx = points_xy[:, 0] - poses[:, 0]
    dy = points_xy[:, 1] - poses[:, 1]
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=1)


class Expert:
    def __init__(self, layout: Layout, goal: tuple[float, float], inflate: float = 0.18, goal_radius: float = 0.3,
                 resolution: float = 0.05, lookahead: float = 1.0, heading_span: float = 0.25,
                 max_bearing_deg: float = 75.0, turn_radius: float = 0.4, clearance: float = 0.3,
                 slow: float = 0.25):
        import skfmm

        self.layout, self.goal = layout, (float(goal[0]), float(goal[1]))
        self.inflate, self.goal_radius, self.res = inflate, goal_radius, resolution
        self.lookahead, self.heading_span = lookahead, heading_span
        self.max_bearing, self.turn_radius = math.radians(max_bearing_deg), turn_radius
        self.clearance, self.slow = clearance, slow
        occupied, self.origin = layout.occupancy(resolution, inflate=inflate)
        ny, nx = occupied.shape
        xs = self.origin[0] + resolution * np.arange(nx)
        ys = self.origin[1] + resolution * np.arange(ny)
        X, Y = np.meshgrid(xs, ys)
        phi = np.hypot(X - goal[0], Y - goal[1]) - goal_radius
        if not (phi[~occupied] < 0).any():
            raise ValueError(f"the goal {goal} lies inside the inflated obstacles")
        # clearance to the inflated obstacles, on the same raster as the cost-to-go
        self.free = (layout.signed_distance(np.stack([X.ravel(), Y.ravel()], 1)).reshape(ny, nx) - inflate)
        masked = np.ma.MaskedArray(phi, occupied)
        if clearance > 0:
            # travel time at a speed that falls from 1 to `slow` towards the obstacles: the path keeps
            # to the middle of doorways and away from corners where it can, so a tracking error is not a crash
            speed = slow + (1.0 - slow) * np.clip(self.free / clearance, 0.0, 1.0)
            dist = skfmm.travel_time(masked, np.maximum(speed, slow), dx=resolution)
        else:
            dist = skfmm.distance(masked, dx=resolution)
        T = np.ma.filled(dist, np.inf).astype(np.float64)
        T[occupied] = np.inf
        T = np.where(phi <= 0, np.minimum(T, 0.0), T)  # inside the goal disc: 0
        self.cost_grid = T
        self.occupied = occupied

    # -- look-ups -------------------------------------------------------------------------------
    def cell(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ix = np.clip(np.rint((xy[:, 0] - self.origin[0]) / self.res).astype(int), 0, self.cost_grid.shape[1] - 1)
        iy = np.clip(np.rint((xy[:, 1] - self.origin[1]) / self.res).astype(int), 0, self.cost_grid.shape[0] - 1)
        return iy, ix

    def cost(self, xy: np.ndarray) -> np.ndarray:
        """Cost-to-go (m of path) at points [B, 2]; inf inside the inflated obstacles or unreachable."""
        iy, ix = self.cell(np.asarray(xy, dtype=np.float64).reshape(-1, 2))
        return self.cost_grid[iy, ix]

    def path(self, xy: np.ndarray, length: float) -> tuple[np.ndarray, np.ndarray]:
        """Steepest-descent paths [B, S, 2] from points [B, 2] and their arclength [B, S]."""
        iy, ix = self.cell(np.asarray(xy, dtype=np.float64).reshape(-1, 2))
        n = int(math.ceil(length / self.res)) + 2
        T = self.cost_grid
        ny, nx = T.shape
        B = len(iy)
        pts = np.empty((B, n + 1, 2))
        arc = np.zeros((B, n + 1))
        cy, cx = iy.copy(), ix.copy()
        pts[:, 0, 0] = self.origin[0] + self.res * cx
        pts[:, 0, 1] = self.origin[1] + self.res * cy
        for k in range(1, n + 1):
            ny_ = np.clip(cy[:, None] + _STEPS[None, :, 0], 0, ny - 1)
            nx_ = np.clip(cx[:, None] + _STEPS[None, :, 1], 0, nx - 1)
            cand = T[ny_, nx_]
            j = np.argmin(cand, axis=1)
            here = T[cy, cx]
            move = (cand[np.arange(B), j] < here) & (here > 0)
            cy = np.where(move, ny_[np.arange(B), j], cy)
            cx = np.where(move, nx_[np.arange(B), j], cx)
            arc[:, k] = arc[:, k - 1] + np.where(move, _LENGTHS[j] * self.res, 0.0)
            pts[:, k, 0] = self.origin[0] + self.res * cx
            pts[:, k, 1] = self.origin[1] + self.res * cy
        return pts, arc

    def waypoints(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Expert waypoints for poses [B, 3] (x, y, theta rad): (world [B, 3], robot frame [B, 3], valid [B]).

        valid is False where the pose is inside the inflated obstacles or cannot reach the goal."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        B = len(poses)
        c0 = self.cost(poses[:, :2])
        valid = np.isfinite(c0)
        pts, arc = self.path(poses[:, :2], self.lookahead + self.heading_span)
        last = arc[:, -1]
        target = np.minimum(self.lookahead, last)
        k = np.argmax(arc >= target[:, None] - 1e-9, axis=1)
        kb = np.argmax(arc >= (target - self.heading_span)[:, None] - 1e-9, axis=1)
        ka = np.argmax(arc >= np.minimum(target + self.heading_span, last)[:, None] - 1e-9, axis=1)
        r = np.arange(B)
        wp = pts[r, k]
        reached = last < self.lookahead - 1e-9  # the path ended in the goal before the look-ahead
        wp = np.where(reached[:, None], np.array(self.goal)[None, :], wp)
        direction = pts[r, ka] - pts[r, kb]
        direction = np.where(np.linalg.norm(direction, axis=1, keepdims=True) < 1e-9,
                             (wp - poses[:, :2]), direction)
        heading = np.arctan2(direction[:, 1], direction[:, 0])
        local = to_robot_frame(wp, poses)
        local_heading = wrap(heading - poses[:, 2])
        bearing = np.arctan2(local[:, 1], local[:, 0])
        turn = np.abs(bearing) > self.max_bearing
        side = np.where(bearing >= 0, 1.0, -1.0)
        local = np.where(turn[:, None], self.turn_radius * np.stack([np.cos(self.max_bearing) + 0 * side,
                                                                     side * np.sin(self.max_bearing)], 1), local)
        local_heading = np.where(turn, side * 2 * self.max_bearing, local_heading)
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])

        def world_of(loc):
            return poses[:, :2] + np.stack([c * loc[:, 0] - s * loc[:, 1], s * loc[:, 0] + c * loc[:, 1]], 1)

        # a turning waypoint inside the inflated obstacles is pulled in towards the robot
        blocked = turn & ~np.isfinite(self.cost(world_of(local)))
        local = np.where(blocked[:, None], local * 0.5, local)
        robot = np.concatenate([local, local_heading[:, None]], axis=1)
        world_xy = world_of(local)
        world = np.concatenate([world_xy, wrap(local_heading + poses[:, 2])[:, None]], axis=1)
        return world, robot, valid

"""The state grid: uniform axes, optionally periodic, and multilinear interpolation between grids."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .errors import UserError


@dataclass(frozen=True)
class Axis:
    """One state dimension. A periodic axis excludes its upper end, which is identified with the lower."""

    name: str
    lo: float
    hi: float
    points: int
    periodic: bool = False
    unit: str = ""
    label: str = ""

    @property
    def spacing(self) -> float:
        return (self.hi - self.lo) / (self.points if self.periodic else self.points - 1)

    @property
    def nodes(self) -> np.ndarray:
        return self.lo + self.spacing * np.arange(self.points, dtype=np.float64)

    def nearest(self, value: float) -> int:
        """Index of the node nearest `value`: wrapped on a periodic axis, clamped on another."""
        i = round((value - self.lo) / self.spacing)
        return i % self.points if self.periodic else min(max(i, 0), self.points - 1)

    def with_points(self, points: int) -> "Axis":
        return Axis(self.name, self.lo, self.hi, points, self.periodic, self.unit, self.label)


@dataclass(frozen=True)
class Grid:
    axes: tuple[Axis, ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.axes)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(a.points for a in self.axes)

    @property
    def ndim(self) -> int:
        return len(self.axes)

    @property
    def size(self) -> int:
        return math.prod(self.shape)

    @property
    def spacing(self) -> tuple[float, ...]:
        return tuple(a.spacing for a in self.axes)

    @property
    def periodic(self) -> tuple[bool, ...]:
        return tuple(a.periodic for a in self.axes)

    @cached_property
    def coordinates(self) -> tuple[np.ndarray, ...]:
        return tuple(a.nodes for a in self.axes)

    def axis(self, name: str) -> Axis:
        return self.axes[self.names.index(name)]

    def states(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Grid nodes [start, stop) in C order, as an array [B, ndim]."""
        stop = self.size if stop is None else stop
        idx = np.unravel_index(np.arange(start, stop), self.shape)
        return np.stack([c[i] for c, i in zip(self.coordinates, idx)], axis=1)

    def sub(self, names: tuple[str, ...] | list[str]) -> "Grid":
        return Grid(tuple(self.axis(n) for n in names))

    def nearest_index(self, state: dict[str, float]) -> tuple[int, ...]:
        return tuple(a.nearest(state[a.name]) for a in self.axes)

    def outside(self, state: dict[str, float]) -> tuple[Axis, ...]:
        """The non-periodic axes whose range `state` lies beyond: there the grid says nothing."""
        return tuple(a for a in self.axes if not a.periodic and not a.lo - 1e-9 <= state[a.name] <= a.hi + 1e-9)

    def interpolate(self, values: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Multilinear interpolation of grid-shaped `values` (trailing dims allowed) at points [B, ndim].

        Points outside a non-periodic axis are clamped to it, matching the solver's extrapolation.
        """
        values = np.asarray(values)
        trailing = values.shape[self.ndim:]
        result = np.zeros((points.shape[0],) + trailing, dtype=np.result_type(values.dtype, np.float32))
        lower, frac = [], []
        for d, a in enumerate(self.axes):
            t = (points[:, d] - a.lo) / a.spacing
            if a.periodic:
                t = np.mod(t, a.points)
                i0 = np.floor(t).astype(np.int64)
                lower.append((i0 % a.points, (i0 + 1) % a.points))
            else:
                t = np.clip(t, 0, a.points - 1)
                i0 = np.minimum(np.floor(t).astype(np.int64), max(a.points - 2, 0))
                lower.append((i0, np.minimum(i0 + 1, a.points - 1)))
            frac.append(t - np.floor(t) if a.periodic else t - i0)
        for corner in range(1 << self.ndim):
            weight = np.ones(points.shape[0])
            index = []
            for d in range(self.ndim):
                bit = (corner >> d) & 1
                weight = weight * (frac[d] if bit else 1.0 - frac[d])
                index.append(lower[d][bit])
            result += weight.reshape((-1,) + (1,) * len(trailing)) * values[tuple(index)]
        return result

    def resample(self, values: np.ndarray, target: "Grid") -> np.ndarray:
        """`values` on this grid, multilinearly interpolated onto the nodes of `target` (same state names)."""
        if target.names != self.names:
            raise ValueError(f"grids differ in their states: {self.names} vs {target.names}")
        if target.shape == self.shape and target.axes == self.axes:
            return values
        trailing = values.shape[self.ndim:]
        out = np.empty(target.shape + trailing, dtype=values.dtype)
        flat = out.reshape((target.size,) + trailing)
        chunk = 1 << 18
        for start in range(0, target.size, chunk):
            stop = min(start + chunk, target.size)
            flat[start:stop] = self.interpolate(values, target.states(start, stop))
        return out

    def nbytes(self, per_node: int) -> int:
        return self.size * per_node

    def check_fits(self, per_node_bytes: int, available: int | None = None) -> None:
        """Refuse a grid whose arrays would not fit in memory, with the estimate in the message."""
        need = self.nbytes(per_node_bytes)
        if available is None:
            available = _available_memory()
        if available and need > 0.8 * available:
            raise UserError(
                f"the grid {' x '.join(map(str, self.shape))} ({self.size:,} nodes) needs about "
                f"{need / 2**30:.1f} GiB, more than the {available / 2**30:.1f} GiB available; "
                "use fewer points (e.g. --set system.states.NAME.points=51)"
            )


def _available_memory() -> int | None:
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None

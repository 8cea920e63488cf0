"""Building a conformance check's inputs: a System as the spec loader builds it, grid states, a
small reachability problem, and checked sample arrays."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from visreach.core.contracts import System
from visreach.core.grid import Axis, Grid
from visreach.core.problem import Problem


def make_system(
    states: Sequence[str] = ("x",),
    controls: Sequence[str] = ("u",),
    parameters: Mapping[str, float] | None = None,
    dynamics: Mapping[str, str] | None = None,
    spec_dir: str | Path | None = None,
    units: Mapping[str, str] | None = None,
    depends_on: Sequence[str] | None = None,
) -> System:
    """A `System` as the spec loader builds it. `depends_on` defaults to every state; `spec_dir`
    (where a config's relative paths resolve) to the current folder."""
    states = tuple(states)
    depends = tuple(depends_on) if depends_on is not None else states
    unknown = [d for d in depends if d not in states]
    if unknown:
        raise ValueError(f"depends_on names {unknown}, which are not states {list(states)}")
    return System(
        states=states,
        controls=tuple(controls),
        parameters=dict(parameters or {}),
        dynamics=dict(dynamics or {}),
        spec_dir=Path(spec_dir if spec_dir is not None else Path.cwd()).resolve(),
        units=dict(units or {}),
        depends_on=tuple(sorted(set(depends), key=states.index)),
    )


def grid_states(ranges: Mapping[str, tuple[float, float]], points: int | Mapping[str, int] = 3) -> np.ndarray:
    """Every node of a small grid over `ranges` (in their order), as float64 [B, len(ranges)]."""
    axes = []
    for name, (lo, hi) in ranges.items():
        n = points if isinstance(points, int) else points[name]
        axes.append(Axis(name, float(lo), float(hi), int(n)))
    return Grid(tuple(axes)).states()


def make_problem(mode: str = "brt", points: int = 31, horizon: float = 0.5,
                 output_times: Sequence[float] = (0.25,)) -> Problem:
    """A small 2-D problem over states (x, y) in [-1, 1]^2: rotation f = (-y, x) plus a drift in x.

    brt/brs: the failure set is the disc of radius 0.25 around (0.5, 0); brat: that disc is the
    goal and a disc of radius 0.2 around (-0.5, 0) the obstacle. Solve it with the System of
    `make_system(states=("x", "y"), controls=())`.
    """
    axis = lambda n: Axis(n, -1.0, 1.0, points)  # noqa: E731
    grid = Grid((axis("x"), axis("y")))
    x, y = np.meshgrid(*grid.coordinates, indexing="ij")
    f = np.stack([-y + 0.3, x], axis=-1)
    disc = np.hypot(x - 0.5, y) - 0.25
    obstacle = np.hypot(x + 0.5, y) - 0.2 if mode == "brat" else None
    return Problem(grid=grid, field=f, mode=mode, target=disc, horizon=float(horizon), obstacle=obstacle,
                   output_times=tuple(float(t) for t in output_times))


def sample_array(values, columns: int, what: str, named: str, rows: int | None = None) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != columns:
        raise ValueError(f"{what} must be [B, {columns}] (one column per entry of {named}), got shape {arr.shape}")
    if rows is None and arr.shape[0] < 2:
        raise ValueError(f"give at least 2 sample {what} (the batching check cuts the batch in two)")
    if rows is not None and arr.shape[0] != rows:
        raise ValueError(f"{what} must have {rows} rows, one per state; got {arr.shape[0]}")
    return arr

"""The sets of a reachability problem as level functions over batches of states (<= 0 inside).

A set is a condition compiled by the level-set calculus (see expr.py), or, for obstacles, a floor
layout whose signed distance is taken in two of the states. Unions are minima.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from .expr import BatchFunction
from .grid import Grid
from .spec import ObstacleMap, Spec

Level = Callable[[np.ndarray], np.ndarray]


def condition_level(texts: list[str], states: tuple[str, ...], parameters) -> Level:
    fn = BatchFunction(texts, states, parameters, condition=True)
    return lambda x: fn(x).min(axis=1)


def layout_level(item: ObstacleMap, states: tuple[str, ...], spec_dir: Path) -> Level:
    from .layout import load_layout

    layout = load_layout(spec_dir / item.layout)
    cols = [states.index(s) for s in item.states]
    return lambda x: layout.signed_distance(x[:, cols]) - item.inflate


def union(levels: list[Level]) -> Level | None:
    if not levels:
        return None
    return lambda x: np.min(np.stack([f(x) for f in levels]), axis=0)


class ProblemSets:
    """target(x): the failure set (brt/brs) or the goal (brat); obstacle(x): brat's obstacles or None."""

    def __init__(self, spec: Spec, states: tuple[str, ...], parameters, spec_dir: Path):
        if spec.analysis.type == "brat":
            self.target = condition_level([spec.goal], states, parameters)
            obstacles = spec.obstacles if isinstance(spec.obstacles, list) else (
                [spec.obstacles] if spec.obstacles is not None else [])
            levels = [layout_level(o, states, spec_dir) if isinstance(o, ObstacleMap)
                      else condition_level([o], states, parameters) for o in obstacles]
            self.obstacle = union(levels)
        else:
            self.target = condition_level([spec.failure], states, parameters)
            self.obstacle = None

    @classmethod
    def of(cls, variant) -> "ProblemSets":
        s = variant.system
        return cls(variant.spec, s.states, s.parameters, s.spec_dir)

    @staticmethod
    def on_grid(level: Level, grid: Grid) -> np.ndarray:
        values = np.empty(grid.size)
        chunk = 1 << 18
        for start in range(0, grid.size, chunk):
            stop = min(start + chunk, grid.size)
            values[start:stop] = level(grid.states(start, stop))
        return values.reshape(grid.shape)

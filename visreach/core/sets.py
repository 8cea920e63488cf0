"""The sets of a reachability problem as level functions over batches of states (<= 0 inside).

A set is a condition compiled by the level-set calculus (see expr.py), or, for obstacles, the
level function of a set-source plugin (a floor layout, say), resolved by the loader. Unions are minima.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from . import plugin_outputs as outputs
from .expr import BatchFunction
from .grid import Grid

Level = Callable[[np.ndarray], np.ndarray]


def condition_level(texts: list[str], states: tuple[str, ...], parameters) -> Level:
    fn = BatchFunction(texts, states, parameters, condition=True)
    return lambda x: fn(x).min(axis=1)


def union(levels: list[Level]) -> Level | None:
    if not levels:
        return None
    return lambda x: np.min(np.stack([f(x) for f in levels]), axis=0)


def obstacle_items(obstacles) -> list:
    """The spec's `obstacles` (None, one set, or a list) as a list, in the spec's order."""
    if obstacles is None:
        return []
    return list(obstacles) if isinstance(obstacles, list) else [obstacles]


def _checked_level(source) -> Level:
    return lambda x: outputs.levels(source.level(x), len(x), f"set source {source.name!r}")


class ProblemSets:
    """target(x): the failure set (brt/brs) or the goal (brat); obstacle(x): brat's obstacles or None.

    Holds the variant's set-source plugins while it lives; `close()` (or `with`) releases them."""

    def __init__(self, variant):
        spec, system = variant.spec, variant.system
        states, parameters = system.states, system.parameters
        self.sources = [choice.create(system) for choice in variant.set_sources]
        self.n_states = len(states)
        if spec.analysis.type == "brat":
            self.target = condition_level([spec.goal], states, parameters)
            sources = iter(self.sources)
            levels = [condition_level([o], states, parameters) if isinstance(o, str)
                      else _checked_level(next(sources)) for o in obstacle_items(spec.obstacles)]
            self.obstacle = union(levels)
        else:
            self.target = condition_level([spec.failure], states, parameters)
            self.obstacle = None

    @classmethod
    def of(cls, variant) -> "ProblemSets":
        return cls(variant)

    def obstacle_part(self, states: np.ndarray) -> list[str | None]:
        """For states [B, n], the named part of an obstacle set source nearest each (SetSource.parts),
        or None where no source names its parts: what a rollout that ended there hit."""
        out: list[str | None] = [None] * len(states)
        best = np.full(len(states), np.inf)
        for source in self.sources:
            names = source.parts(states)
            if names is None:
                continue
            outputs.batch(names, len(states), f"set source {source.name!r} parts()", "names")
            level = _checked_level(source)(states)
            for k in np.flatnonzero(level < best):
                best[k], out[k] = level[k], names[k]
        return out

    def names_parts(self) -> bool:
        """Whether some obstacle set source names its parts, so that `hits` can say what a rollout hit."""
        return self.obstacle is not None and self.obstacle_part(np.zeros((1, self.n_states)))[0] is not None

    def hits(self, ro) -> list[str | None]:
        """For a batched rollout, the named obstacle part each rollout that ended in the obstacle set hit;
        None for the others, and for every rollout of a problem without obstacles."""
        hits: list[str | None] = [None] * len(ro.failed)
        crashed = np.flatnonzero(np.isfinite(ro.failure_time))
        if self.obstacle is not None and len(crashed):
            for b, name in zip(crashed, self.obstacle_part(ro.states[-1][crashed])):
                hits[b] = name
        return hits

    def close(self) -> None:
        for source in self.sources:
            source.close()
        self.sources = []

    def __enter__(self) -> "ProblemSets":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @staticmethod
    def on_grid(level: Level, grid: Grid) -> np.ndarray:
        values = np.empty(grid.size)
        chunk = 1 << 18
        for start in range(0, grid.size, chunk):
            stop = min(start + chunk, grid.size)
            values[start:stop] = level(grid.states(start, stop))
        return values.reshape(grid.shape)

"""Sampling the closed-loop field: observe -> encode -> act -> f(x, u) at every node of the sample grid.

`Plan` cuts the grid into batches of whole poses; a `Worker` owns one sensor, policy and dynamics;
an `Executor` runs workers somewhere (`LocalExecutor` here, `RayExecutor` on a cluster) and streams
finished batches back to the caller, which stores them.
"""

from __future__ import annotations

from typing import Protocol

from .local import LocalExecutor, OnResult, default_workers
from .plan import Plan
from .ray_cluster import RayExecutor
from .worker import Pipeline, Recipe, Worker, peak_rss_mb, pin_to_core


class Executor(Protocol):
    """Where sampling runs. Pass one to `engine.verify`; any object with these members will do."""

    @property
    def n_workers(self) -> int: ...

    @property
    def where(self) -> str:
        """Said after "with N worker(s)" in the log, e.g. " on Ray at host:port"; "" for here."""
        ...

    def run(self, recipe: Recipe, batches: list[int], on_result: OnResult) -> list[float]:
        """Sample `batches`, calling on_result(batch, field, controls, diagnostics) for each as it
        finishes (in any order); returns each worker's peak resident memory in MB."""
        ...


__all__ = ["Executor", "LocalExecutor", "RayExecutor", "Plan", "Recipe", "Pipeline", "Worker",
           "OnResult", "default_workers", "peak_rss_mb", "pin_to_core"]

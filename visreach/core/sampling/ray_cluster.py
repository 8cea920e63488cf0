"""Sampling on a Ray cluster: one actor per worker, each the same `Worker` a local process runs.

Batches stream back to the caller, which writes them into the same HDF5 store as the local
executor does, so a Ray run resumes a local one and the other way round. Ray is optional:
`pip install visreach[ray]`.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import UserError
from .local import OnResult, default_workers
from .worker import Recipe, Worker


def _ray():
    try:
        import ray
    except ImportError:
        raise UserError("--executor ray needs Ray: pip install 'visreach[ray]' (or pip install 'ray[default]')") from None
    return ray


@dataclass(frozen=True)
class RayExecutor:
    """Actors on a Ray cluster at `address` (default: a local Ray started for the run)."""

    workers: int | None = None
    address: str | None = None
    gpus_per_worker: float = 0.0

    @property
    def n_workers(self) -> int:
        return self.workers or default_workers()

    @property
    def where(self) -> str:
        return f" on Ray{' at ' + self.address if self.address else ''}"

    def run(self, recipe: Recipe, batches: list[int], on_result: OnResult) -> list[float]:
        if not batches:
            return []
        ray = _ray()
        started_here = not ray.is_initialized()
        if started_here:
            try:
                if self.address:
                    ray.init(address=self.address, include_dashboard=False, log_to_driver=False)
                else:
                    ray.init(num_cpus=self.n_workers, include_dashboard=False, log_to_driver=False)
            except ConnectionError as exc:
                raise UserError(f"cannot reach the Ray cluster at {self.address}: {exc}") from None
        try:
            return self._stream(ray, recipe, list(batches), on_result)
        finally:
            if started_here:
                ray.shutdown()

    def _stream(self, ray, recipe: Recipe, queue: list[int], on_result: OnResult) -> list[float]:
        # Pinning is for cores this machine shares between its workers; a cluster's nodes place their own.
        pin = not self.address
        actor = ray.remote(num_cpus=1, num_gpus=self.gpus_per_worker)(Worker)
        actors = [actor.remote(recipe, i, pin) for i in range(self.n_workers)]
        running: dict = {}
        for a in actors:
            for _ in range(2):  # two in flight per actor keeps it busy while a result travels back
                if queue:
                    running[a.run.remote(queue.pop(0))] = a
        while running:
            ready, _ = ray.wait(list(running), num_returns=1)
            ref = ready[0]
            a = running.pop(ref)
            try:
                result = ray.get(ref)
            except ray.exceptions.RayTaskError as exc:
                cause = getattr(exc, "cause", None)
                if isinstance(cause, UserError):
                    raise cause from None
                raise
            on_result(*result)
            if queue:
                running[a.run.remote(queue.pop(0))] = a
        return list(ray.get([a.close.remote() for a in actors]))

"""Field sampling on a Ray cluster: one actor per worker, each owning its renderer and model.

Batches stream back to the caller, which writes them into the same HDF5 store as the local
executor does, so a Ray run resumes a local one and the other way round. Ray is optional:
`pip install visreach[ray]`.
"""

from __future__ import annotations

from typing import Callable

from .errors import UserError
from .sampling import Pipeline, Recipe, pin_to_core


def _ray():
    try:
        import ray
    except ImportError:
        raise UserError("--executor ray needs Ray: pip install 'visreach[ray]' (or pip install 'ray[default]')") from None
    return ray


class _Worker:
    def __init__(self, recipe: Recipe, index: int, pin: bool):
        if pin:
            pin_to_core(index)
        try:
            import torch

            torch.set_num_threads(1)
        except ImportError:  # pragma: no cover
            pass
        self.pipeline = Pipeline(recipe)

    def run(self, batch: int):
        return self.pipeline.run(batch)

    def close(self) -> None:
        self.pipeline.close()


def run_batches_ray(recipe: Recipe, batches: list[int], workers: int, on_result: Callable,
                    address: str | None = None, gpus_per_worker: float = 0.0) -> None:
    if not batches:
        return
    ray = _ray()
    started_here = not ray.is_initialized()
    if started_here:
        try:
            if address:
                ray.init(address=address, include_dashboard=False, log_to_driver=False)
            else:
                ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        except ConnectionError as exc:
            raise UserError(f"cannot reach the Ray cluster at {address}: {exc}") from None
    try:
        local = not address
        actor = ray.remote(num_cpus=1, num_gpus=gpus_per_worker)(_Worker)
        actors = [actor.remote(recipe, i, local) for i in range(workers)]
        queue = list(batches)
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
                cause = exc.cause if hasattr(exc, "cause") else None
                if isinstance(cause, UserError):
                    raise cause from None
                raise
            on_result(*result)
            if queue:
                running[a.run.remote(queue.pop(0))] = a
        ray.get([a.close.remote() for a in actors])
    finally:
        if started_here:
            ray.shutdown()

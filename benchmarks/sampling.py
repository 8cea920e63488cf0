"""Field-sampling throughput on the TaxiNet spec, side by side in one run.

Prints the raw renderer rate (the physical limit here: one process pinned to one core, camera only),
then the full pipeline (render + TinyTaxiNet + dynamics + HDF5 store) with 1 and with 2 workers,
each on a fresh store, start-up included and separately excluded, and each worker's peak memory.

    .venv/bin/python benchmarks/sampling.py [--states 4000]
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from visreach.core.loader import load_spec  # noqa: E402
from visreach.core.progress import Reporter  # noqa: E402
from visreach.core.sampling import LocalExecutor, pin_to_core  # noqa: E402


def grid_overrides(n: int) -> list[str]:
    side = max(2, round(n ** (1 / 3)))
    return [f"system.states.{s}.points={side}" for s in ("px", "py", "theta")] + [
        f"analysis.sample_points.{s}={side}" for s in ("px", "py", "theta")]


def raw_renderer(loaded, batch: int) -> float:
    """The camera alone on the same poses, in the same batches, as the pipeline renders."""
    variant = loaded.base
    pin_to_core(0)
    sensor = variant.sensor.create(variant.system)
    states = variant.sample_grid.sub(variant.system.depends_on).states()
    sensor.observe(states[:batch])  # the first pictures of a process cost seconds
    t = time.perf_counter()
    for start in range(0, len(states), batch):
        sensor.observe(states[start:start + batch])
    rate = len(states) / (time.perf_counter() - t)
    sensor.close()
    os.sched_setaffinity(0, set(range(os.cpu_count() or 1)))
    return rate


class Timed:
    """An executor around the local one that notes when each batch arrives."""

    def __init__(self, workers: int):
        self.inner = LocalExecutor(workers)
        self.marks: list[float] = []
        self.peaks: list[float] = []

    n_workers = property(lambda self: self.inner.n_workers)
    where = property(lambda self: self.inner.where)

    def run(self, recipe, batches, on_result):
        def noted(*args):
            on_result(*args)
            self.marks.append(time.perf_counter())

        self.peaks = self.inner.run(recipe, batches, noted)
        return self.peaks


def pipeline(loaded, workers: int) -> tuple[float, float, int, list[float]]:
    from visreach.core import engine

    out = Path(tempfile.mkdtemp(prefix="visreach-bench-"))
    timed = Timed(workers)
    try:
        t0 = time.perf_counter()
        engine.sample_field(loaded.base, out, timed, Reporter(enabled=False), log=lambda m: None)
        total = time.perf_counter() - t0
    finally:
        shutil.rmtree(out, ignore_errors=True)
    marks = timed.marks
    n = loaded.base.sample_grid.size
    # Steady state: from the first finished batch per worker to the last, so process start-up and
    # the first picture are left out.
    per_batch = n / len(marks)
    steady = (len(marks) - workers) * per_batch / max(marks[-1] - marks[workers - 1], 1e-9) if len(marks) > workers else float("nan")
    return n / total, steady, n, timed.peaks


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--states", type=int, default=8000)
    parser.add_argument("--batch", type=int, default=500)
    args = parser.parse_args()
    overrides = grid_overrides(args.states) + [f"analysis.batch_size={args.batch}"]
    loaded = load_spec(ROOT / "specs" / "taxinet.yaml", overrides)
    cfg = loaded.base.sensor.config.camera
    print(f"taxinet morning camera {cfg.width}x{cfg.height}, {loaded.base.sample_grid.size} states, "
          f"batches of {args.batch}, {os.cpu_count()} cores")
    raw = raw_renderer(loaded, args.batch)
    print(f"raw renderer, 1 process pinned:      {raw:8.1f} images/s")
    results = {}
    for workers in (1, 2):
        total, steady, n, peaks = pipeline(loaded, workers)
        results[workers] = steady
        print(f"pipeline, {workers} worker(s):              {steady:8.1f} states/s steady "
              f"({total:.1f} states/s with start-up, {n} states)")
        print(f"  peak memory per worker:            {', '.join(f'{p:.0f} MB' for p in peaks)}")
    print(f"pipeline / raw renderer (1 worker):  {results[1] / raw:8.2f}  (target >= 0.90)")
    print(f"2 workers / 1 worker:                {results[2] / results[1]:8.2f}  (target >= 1.60)")


if __name__ == "__main__":
    main()

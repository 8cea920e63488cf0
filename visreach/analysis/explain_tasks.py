"""Explanations and hypothesis answers as an executor's tasks (`RayExecutor.map`), so that `explain`
and verify's own explanations run on a cluster.

A task is what is made whole in one process here, so that a cluster's outcome is the local one (the
same rollouts in the same order on the same closed loops):
- `explain`: one mode (or sub-mode) explained, within its own budget: the modes are independent, so
  they run side by side, one a task;
- the spec's hypotheses: one answered, a task (each is independent too);
- verify's explanations (verify_explain.py): one mode, its split and the explanations of its
  sub-modes, a task; the modes go one after another, since each gets a share of what the ones
  before it left.
A task opens each variant's closed loop when it first needs it and closes them all when it is done,
so that it starts from fresh renderers on whichever worker it lands: it is made as `explain --mode N`
(or one hypothesis, or one mode of verify's) makes it alone in a process of its own.
What a task would write (an explanation's JSON and arrays, a split, an answer) travels back with its
log lines and is written by the caller, in the run folder, as it comes: nothing is written on the
other nodes, and an interrupted run keeps what finished.
"""

from __future__ import annotations

import copy
import json
import time
from dataclasses import dataclass, fields, is_dataclass, replace
from pathlib import Path

from .explanation import FolderStore, cache_key, explain_mode, mode_tag, reusable, stored
from .failures import Loops


@dataclass(frozen=True)
class ExplainJob:
    """What a worker needs: the run's data (the variants, tubes and grids) and, for hypotheses, the spec."""

    datas: dict
    loaded: object | None = None

    @property
    def jobs(self) -> tuple:
        """The closed loops a task may open, each checked on every node before any work (the pre-flight)."""
        return tuple(d.variant for d in self.datas.values() if d.variant is not None)

    def worker(self, rank: int | None = None) -> "_Worker":
        return _Worker(self, rank)


class _Collect:
    """A worker's store: nothing stored to reuse (the caller looked), and what is saved kept to send back."""

    def __init__(self, have: dict | None = None):
        self.have, self.saved = have or {}, []

    def stored(self, tag: str, key: str, options=None) -> dict | None:
        j = self.have.get(tag)
        return copy.deepcopy(j) if j is not None and reusable(j, key, options) else None

    def save(self, tag: str, out: dict, arrays: dict) -> None:
        self.saved.append((tag, copy.deepcopy(out), arrays))


class _Splits:
    def __init__(self, split):
        self.split, self.saved = split, None

    def get(self, fs, mode):
        return self.split

    def put(self, fs, split) -> None:
        self.saved = split


class _Worker:
    def __init__(self, job: ExplainJob, rank: int | None):
        from ..core.sampling.worker import settle_rollout_worker

        settle_rollout_worker(rank)
        self.job = job

    def run(self, task):
        index, (kind, args) = task
        lines: list[str] = []
        # Closed loops of its own for each task: the renderer's pictures have been seen to depend on
        # what it drew before (an explanation made after another mode's differed in a control
        # rollout from the same made first), so a task starts from a fresh renderer wherever it runs,
        # as `explain --mode N` does here.
        self.loops = Loops(self.job.datas)
        try:
            got = getattr(self, "_" + kind)(*args, log=lines.append)
        finally:
            self.loops.close()
        return index, (got, lines)

    def _mode(self, fs, mode, starts, options, fill_variant, log):
        for name in (fs.actual, fs.reference):
            self.loops.get(name)  # open here: explain_mode closes the loops it opens itself
        store = _Collect()
        j = explain_mode(fs, mode, self.job.datas, Path("."), options, log=log, loops=self.loops.loops,
                         starts=starts, fill_variant=fill_variant, store=store)
        return j, store.saved

    def _hypothesis(self, h, log):
        from .hypotheses import answer_hypothesis

        return answer_hypothesis(h, self.job.loaded, self.job.datas, self.loops.get, log=log)

    def _verify_mode(self, fs, mode, r_left, s_left, n_rest, seed, split, have, folder, log):
        from .verify_explain import explain_one

        r0, t0 = self.loops.image_renders(), time.perf_counter()

        def left():  # what the caller said was left, less what this task has spent
            return r_left - (self.loops.image_renders() - r0), s_left - (time.perf_counter() - t0)

        splits, store = _Splits(split), _Collect(have)
        # `folder` (the driver's) only names the explanations in the log: `store` keeps what is written
        split, modes, skipped = explain_one(fs, mode, self.job.datas, self.loops, left, n_rest, splits, store,
                                            folder, seed, log)
        return split, splits.saved, modes, skipped, store.saved, self.loops.image_renders() - r0

    def close(self) -> float:
        from ..core.sampling.worker import peak_rss_mb

        return peak_rss_mb()


def light(fs):
    """The failure set as a task needs it: without the report's trajectories and images."""
    return replace(fs, trajectories={}, images=None, image_arrays=None)


def one_worker(executor):
    """The executor with one worker, for tasks that go one after another (`RayExecutor` and its kind)."""
    if is_dataclass(executor) and "workers" in {f.name for f in fields(executor)}:
        return replace(executor, workers=1, **({"_state": executor._state} if hasattr(executor, "_state") else {}))
    return executor


class ExplainOn:
    """Explanations and answers made on `executor`'s workers, stored in the run folder here."""

    def __init__(self, executor, datas: dict, loaded, folder: Path, log=print):
        self.executor, self.folder, self.log = executor, Path(folder), log
        self.job = ExplainJob(dict(datas), loaded)

    def _map(self, tasks: list, on_done, executor=None) -> None:
        def done(index, result):
            got, lines = copy.deepcopy(result)  # owned: Ray hands back large arrays as views of its store
            for line in lines:
                self.log(line)
            on_done(index, got)

        (executor or self.executor).map(self.job, tasks, done)

    def _save(self, saved) -> None:
        for tag, out, arrays in saved:
            FolderStore(self.folder).save(tag, out, arrays)

    def modes(self, todo: list[tuple], options, fill_variant=None) -> list[dict]:
        """`explain`'s modes, each (failure set, mode, starts): the explanations in `todo`'s order,
        stored ones reused, the others made side by side, a mode a task."""
        results: list[dict | None] = [None] * len(todo)
        tasks = []
        datas = self.job.datas
        for i, (fs, m, starts) in enumerate(todo):
            tag = mode_tag(fs, m)
            key = cache_key(fs, m, datas[fs.actual].variant, datas[fs.reference].variant, options, starts)
            old = stored(self.folder, tag, key, options)
            if old is not None:
                self.log(f"explain: {fs.actual} M{m.id}{m.extra.get('submode', '')}: reused "
                         f"{self.folder / (tag + '.json')}")
                results[i] = old | {"reused": True}
            else:
                tasks.append((i, ("mode", (light(fs), m, starts, options, fill_variant))))
        if tasks:
            self.log(f"explain: {len(tasks)} mode(s) to explain, one a task{self.executor.where}")

        def done(i, got):
            j, saved = got
            self._save(saved)
            results[i] = j

        self._map(tasks, done)
        return results

    def hypotheses(self, todo: list[tuple]) -> dict[int, dict]:
        """Each (index, hypothesis, key) answered, a hypothesis a task: the answers by index."""
        answers: dict[int, dict] = {}
        if not todo:
            return answers
        self.log(f"hypotheses: {len(todo)} to test, one a task{self.executor.where}")
        keys = {i: key for i, _, key in todo}

        from .hypotheses import save_answer

        def done(i, j):
            j = j | {"key": keys[i]}
            save_answer(self.folder, j)
            answers[i] = j

        self._map([(i, ("hypothesis", (h,))) for i, h, _ in todo], done)
        return answers

    def verify_mode(self, fs, mode, r_left: float, s_left: float, n_rest: int, seed: int) -> tuple:
        """One of verify's modes (verify_explain.explain_one) as a task: (split, the explanations'
        entries, the skipped ones, the image renders it made)."""
        from .verify_explain import FolderSplits

        have = {}
        for path in self.folder.glob(f"{mode_tag(fs, mode)}*.json"):  # what the worker may reuse
            try:
                j = json.loads(path.read_text())
            except (OSError, ValueError):
                continue
            if (self.folder / f"{path.stem}.npz").exists():
                have[path.stem] = j
        got = []
        self._map([(0, ("verify_mode", (light(fs), mode, r_left, s_left, n_rest, seed,
                                        FolderSplits(self.folder).get(fs, mode), have, self.folder)))],
                  lambda i, g: got.append(g), one_worker(self.executor))
        split, new_split, modes, skipped, saved, made = got[0]
        if new_split is not None:
            FolderSplits(self.folder).put(fs, new_split)
        self._save(saved)
        return split, modes, skipped, made

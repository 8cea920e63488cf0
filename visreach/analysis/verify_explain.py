"""verify's own explanations (spec: report.explain.budget): every confirmed vision-induced mode split
by mechanism (mechanisms.py) and each mode or sub-mode explained (explanation.py), all within one
budget of renders and seconds for the run. The modes go in turn, every variant's M1 first, then
every M2...; each gets an equal share of what is left when its turn comes, so what an early mode does
not spend goes to the later ones; a mode whose share is spent before it starts is listed as skipped.

Then, with what the vision-induced modes left, the confirmed modes of the sets where two variants one
sensor setting apart differ (morning and night: the states that fail in one and not the other), each
explained whole against the other variant (conditions first, then the rest: training coverage
included). They come second because they are not failures of vision against the truth: a budget too
small for all leaves them out, not a finding.

The explanations are stored in RUN/explain/ as `visreach explain` stores them, and the splits in
RUN/explain/mechanisms.json: `explain` reuses both (and goes deeper where the budget cut one short).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import replace
from pathlib import Path

from .conditions import one_apart
from .confirm import TRIES, candidates
from .explanation import Options, cache_key, explain_mode
from .mechanisms import Split, split_mode
from .trajectories import DEFAULT_DT

SPLITS = "mechanisms.json"


def load_splits(folder: Path) -> dict[str, dict]:
    """The stored splits, by "SET M<id>"."""
    try:
        return json.loads((Path(folder) / SPLITS).read_text())
    except (OSError, ValueError):
        return {}


def stored_split(folder: Path, fs, mode) -> Split | None:
    """The split stored for this mode (the same representative), if any."""
    j = load_splits(folder).get(f"{fs.key} M{mode.id}")
    if j is None or j.get("representative") != dict(mode.representative):
        return None
    try:
        return Split.from_json(j)
    except (KeyError, TypeError, ValueError):
        return None


def _save_split(folder: Path, fs, split: Split) -> None:
    got = load_splits(folder)
    got[f"{fs.key} M{split.mode}"] = split.to_json()
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / f".{SPLITS}.tmp"
    tmp.write_text(json.dumps(got, indent=2) + "\n")
    tmp.replace(folder / SPLITS)


def split_key(fs, mode, datas, seed: int) -> str:
    actual, reference = datas[fs.actual].variant, datas[fs.reference].variant
    return cache_key(fs, mode, actual, reference, Options(), ["mechanisms", seed])


def units(fs, mode, split: Split | None, seed: int = 0) -> list[tuple]:
    """What is explained for a mode: (Mode, starts) per confirmed sub-mode of its split, else the mode
    itself from its confirming start, then the report's other candidate cells."""
    if split is not None and split.split:
        return [(s.as_mode(mode), [dict(s.start)] + [dict(x) for x in s.starts if x != s.start])
                for s in split.submodes if s.confirmed]
    c = fs.confirmations.get(mode.id)
    first = [dict(c.state)] if c is not None else []
    return [(mode, first + [s for s in candidates(fs, mode, TRIES, seed) if s not in first])]


class FolderSplits:
    """The splits stored in RUN/explain/mechanisms.json (a cluster's worker gets its own, explain_tasks.py)."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)

    def get(self, fs, mode) -> Split | None:
        return stored_split(self.folder, fs, mode)

    def put(self, fs, split: Split) -> None:
        _save_split(self.folder, fs, split)


def explain_findings(sets, datas: dict, loops, budget, folder: Path, log=print, seed: int = 0, executor=None) -> dict:
    """Split and explain every confirmed vision-induced mode of `sets` within `budget` (the spec's
    report.explain.budget); `loops`: failures.Loops. Returns what the report says of it.
    `executor` (one that runs jobs, a `RayExecutor`): each mode, its split and its explanations, is one
    task on one of its workers, the modes in the same order as here (each mode's share is what the
    ones before it left), so the explanations are the ones made here; the stores stay in `folder`."""
    folder = Path(folder)
    renders = budget.renders if budget.renders is not None else math.inf
    seconds = budget.seconds if budget.seconds is not None else math.inf

    def explainable(fs, kind: str) -> list[tuple]:
        return [(fs, m) for m in fs.modes if fs.kind == kind and fs.status(m.id) == "confirmed"
                and all(datas[v].variant is not None for v in (fs.actual, fs.reference))]

    order = {fs.key: i for i, fs in enumerate(sets)}
    vision = [t for fs in sets for t in explainable(fs, "vision")]
    # the largest mode of every variant first, then the second largest...: a budget that runs out
    # leaves each variant's smaller modes unexplained, not a whole variant
    vision.sort(key=lambda t: (t[1].id, order[t[0].key]))
    differences = [t for fs in sets if one_apart(fs, datas) for t in explainable(fs, "difference")]
    differences.sort(key=lambda t: (t[1].id, order[t[0].key]))
    # each tier shares what is left among its own modes: the vision-induced ones first, then the differences
    todo = [(fs, m, i, len(tier)) for tier in (vision, differences) for i, (fs, m) in enumerate(tier)]
    t0, r0 = time.perf_counter(), loops.image_renders()
    out = {"budget": {"renders": budget.renders, "seconds": budget.seconds}, "modes": [], "skipped": []}
    remote = [0]  # the image renders made on the executor's workers
    on_executor = executor is not None and hasattr(executor, "map")
    if on_executor and todo:
        from .explain_tasks import ExplainOn

        cluster = ExplainOn(executor, datas, None, folder, log)

    def left() -> tuple[float, float]:
        return renders - (loops.image_renders() - r0 + remote[0]), seconds - (time.perf_counter() - t0)

    for fs, m, i, n in todo:
        r_left, s_left = left()
        share_r, share_s = r_left / (n - i), s_left / (n - i)
        label = f"{fs.actual} M{m.id}" + (f" (against {fs.reference})" if fs.kind == "difference" else "")
        if share_r < 1 or share_s <= 0:
            out["skipped"].append({"set": fs.key, "mode": m.id, "why": "the run's explanation budget was spent"})
            log(f"explain: {label}: skipped, the run's explanation budget is spent")
            continue
        if on_executor:
            split, modes, skipped, made = cluster.verify_mode(fs, m, r_left, s_left, n - i, seed)
            remote[0] += made
        else:
            split, modes, skipped = explain_one(fs, m, datas, loops, left, n - i, FolderSplits(folder),
                                                None, folder, seed, log)
        if split is not None:
            fs.mechanisms[m.id] = split
        out["modes"] += modes
        out["skipped"] += skipped
    out["renders"] = loops.image_renders() - r0 + remote[0]
    out["seconds"] = round(time.perf_counter() - t0, 2)
    # renders are counted before each step is started; seconds are checked then too, so a step begun
    # in time (a rollout, the maps) may end after the budget's last second
    out["within_budget"] = out["renders"] <= renders and out["seconds"] <= seconds
    log(f"explain: {len(out['modes'])} explanation(s) of {len(todo)} confirmed mode(s) ({len(differences)} where "
        f"two variants differ) in {out['seconds']:.1f} s, "
        f"{out['renders']} renders (budget {budget.renders or '-'} renders, {budget.seconds or '-'} s)"
        + (getattr(executor, "where", "") if on_executor else ""))
    return out


def explain_one(fs, m, datas: dict, loops, left, n_rest: int, splits, store, folder: Path, seed: int = 0,
                log=print) -> tuple[Split | None, list[dict], list[dict]]:
    """One mode of explain_findings: its split by mechanism and the explanation of each unit, each
    given its share of what `left()` says is left ((renders, seconds)), shared with the `n_rest` modes
    from this one on. `splits` and `store` hold the splits and explanations (None: `folder`)."""
    modes, skipped = [], []
    r_left, _ = left()
    share_r = r_left / n_rest
    label = f"{fs.actual} M{m.id}" + (f" (against {fs.reference})" if fs.kind == "difference" else "")
    split = None
    if fs.kind == "vision":  # a difference mode is explained whole
        key = split_key(fs, m, datas, seed)
        split = splits.get(fs, m)
        if split is None or split.key != key:
            for v in (fs.actual, fs.reference):
                loops.get(v)
            # the split may take up to half the mode's share: the explanations need the rest
            split = split_mode(fs, m, datas, loops, share_r / 2, seed=seed, log=log)
            split = replace(split, key=key)
            splits.put(fs, split)
        fs.mechanisms[m.id] = split
    work = units(fs, m, split, seed)
    for j, (unit, starts) in enumerate(work):
        r_left, s_left = left()
        # this mode's share of what is left, split among its sub-modes
        mine_r = r_left / n_rest / (len(work) - j)
        mine_s = s_left / n_rest / (len(work) - j)
        name = f"{label}{unit.extra.get('submode', '')}"
        steps = math.ceil(datas[fs.actual].variant.spec.analysis.horizon / DEFAULT_DT - 1e-9)
        if mine_r < 2 * steps or mine_s <= 0:  # not even the failing and the reference rollout
            skipped.append({"set": fs.key, "mode": m.id, "submode": unit.extra.get("submode"),
                            "why": "the run's explanation budget was spent"})
            log(f"explain: {name}: skipped, the run's explanation budget is spent")
            continue
        # no seconds in the budget: a day, so that the stored budget stays a plain number
        options = Options(max_renders=max(1, int(min(mine_r, 10**9))), max_seconds=max(min(mine_s, 86_400.0), 1e-3),
                          seed=seed)
        for v in (fs.actual, fs.reference):
            loops.get(v)  # explain_mode works on the loops already open (Loops.loops)
        got = explain_mode(fs, unit, datas, folder, options, log=log, loops=loops.loops, starts=starts, store=store)
        modes.append({"set": fs.key, "mode": m.id, "submode": unit.extra.get("submode"),
                      "status": got.get("status"), "verdicts": got.get("verdicts") or [],
                      "renders": 0 if got.get("reused") else got.get("renders", 0),
                      "seconds": 0.0 if got.get("reused") else got.get("seconds", 0.0),
                      "reused": bool(got.get("reused")), "tag": got.get("tag"),
                      "cut_short": bool(got.get("cut_short"))})
    return split, modes, skipped

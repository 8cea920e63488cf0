"""The spec's hypotheses (`report.hypotheses`), each tested against rollouts with the real sensor and policy.

A hypothesis is a set of states (start states, or a box of grid nodes), what its author suspects, and the
counterfactuals that would prove it. Each is answered in four steps:
- the grid: how many of its nodes are in the vision-induced set (in the camera variant's tube, not in the
  reference's);
- the rollouts: a seeded sample of at most `samples` of its vision-induced nodes (all of its nodes where
  none is, since a thin set may fall between nodes; the starts themselves for starts), rolled out with the
  camera and with the reference: the states that fail with the first and not with the second are its
  vision-induced states;
- what those rollouts hit (the named part of the obstacle set, where the set names its parts);
- each counterfactual (a scene part removed or recoloured, an image mask or blend, a spec change) rolled
  out from the same vision-induced states: the share it turns into successes.
The verdict: found (a counterfactual saves at least `saves` of them), partly (vision-induced states, but no
counterfactual saves that share), not found (no sampled state is vision-induced).

Answers are stored in RUN/hypotheses/NAME.json under a key of everything that decides them (the entry, both
variants' plugins, both tubes), so that `visreach report` reuses them and a changed entry is tested again.
"""

from __future__ import annotations

import contextlib
import difflib
import hashlib
import json
import time
from collections import Counter
from pathlib import Path

import numpy as np

from .. import __version__
from ..core.errors import UserError
from .data import reference_of
from .failures import on_grid
from .parts import scene_parts_of
from .perturb import Perturbation, parse_blend, parse_mask
from .trajectories import DEFAULT_DT, open_loop

HYPOTHESES_VERSION = 1
FOLDER = "hypotheses"
VERDICTS = ("found", "partly", "not found")


class CounterfactualError(UserError):
    """A counterfactual that cannot be tried with this sensor (no such scene part, say)."""


def entries(loaded) -> list:
    return list(loaded.base.spec.report.hypotheses) if loaded is not None else []


def _variant_name(h) -> str:
    return h.variant or "nominal"


def tube_digest(tube: np.ndarray) -> str:
    return hashlib.sha256(np.packbits(np.asarray(tube, bool).ravel()).tobytes()).hexdigest()[:16]


def answer_key(h, datas, reference: str, dt: float = DEFAULT_DT) -> str:
    """What decides an entry's answer: the entry, both variants' specs (but their report sections, which
    hold the other entries) and plugins, both tubes."""
    name = _variant_name(h)
    blob = {"v": [__version__, HYPOTHESES_VERSION], "entry": h.model_dump(mode="json"), "dt": dt}
    for role, v in (("camera", name), ("reference", reference), *((f"safe_with {o}", o) for o in h.safe_with)):
        d = datas[v]
        blob[role] = {"identity": _identity(d.variant) if d.variant is not None else None, "tube": tube_digest(d.tube)}
    return hashlib.sha256(json.dumps(blob, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _identity(variant) -> dict:
    plugins = {k: [c.name, c.registration.version, c.config.model_dump(mode="json")] for k, c in variant.plugins.items()}
    return {"spec": variant.spec.model_dump(mode="json", exclude={"report", "description"}), "plugins": plugins}


def stored_answer(out: Path, h, key: str | None) -> dict | None:
    """The stored answer to `h` in the run folder; with a key, only one made under that key."""
    try:
        j = json.loads((Path(out) / FOLDER / f"{h.name}.json").read_text())
    except (OSError, ValueError):
        return None
    return j if key is None or j.get("key") == key else None


def save_answer(folder: Path, j: dict) -> None:
    """Keep an answer in `folder` (RUN/hypotheses/), where `stored_answer` finds it."""
    from ..core.files import atomic_write

    Path(folder).mkdir(parents=True, exist_ok=True)
    atomic_write(Path(folder) / f"{j['name']}.json", json.dumps(j, indent=2) + "\n")


# --- the set ---------------------------------------------------------------------------------------

def set_nodes(h, grid) -> np.ndarray:
    """Flat indices of the grid nodes of `h`'s set: every node inside its box (on an axis where the box is
    thinner than a cell, the node nearest its middle), or the node nearest each start."""
    if h.starts:
        return np.array([np.ravel_multi_index(grid.nearest_index(s), grid.shape) for s in h.starts], dtype=np.int64)
    per_axis = []
    for a in grid.axes:
        lo, hi = (h.box or {}).get(a.name, (a.lo, a.hi))
        inside = np.flatnonzero((a.nodes >= lo - 1e-9) & (a.nodes <= hi + 1e-9))
        per_axis.append(inside if len(inside) else np.array([a.nearest((lo + hi) / 2)]))
    mesh = np.meshgrid(*per_axis, indexing="ij")
    return np.ravel_multi_index(tuple(m.ravel() for m in mesh), grid.shape)


def _set_text(h) -> dict:
    out = {"starts": [dict(s) for s in h.starts]} if h.starts else {"box": {k: list(v) for k, v in (h.box or {}).items()}}
    if h.safe_with:
        out["safe_with"] = list(h.safe_with)
    return out


# --- rollouts --------------------------------------------------------------------------------------

def _rollout(loop_pair, x0: np.ndarray, horizon: float, dt: float) -> list[dict]:
    """One rollout per row of x0: failed, failure time, what it hit, where it ended."""
    loop, _ = loop_pair
    ro = loop.rollout(x0, horizon, dt, hold=True, live_only=True)
    brat = loop.variant.spec.analysis.type == "brat"
    end = ro.states[-1]
    crashed = np.isfinite(ro.failure_time)
    hits = loop.sets.hits(ro)
    names = loop.variant.system.states
    out = []
    for b in range(len(x0)):
        ft = float(ro.failure_time[b]) if crashed[b] else None
        if not ro.failed[b]:
            site = None
        elif ft is None:
            site = "no goal within the horizon"
        else:
            site = hits[b] or ("an obstacle" if brat else "the failure set")
        out.append({"failed": bool(ro.failed[b]), "failure_time_s": ft, "hit": site,
                    "end": {n: float(x) for n, x in zip(names, end[b])}})
    return out


class Recolour:
    """modify(observations, states) for CountingSensor: each named part painted one flat colour over the
    pixels the sensor's segmentation gives it (one extra render per frame)."""

    def __init__(self, parts, colours: dict):
        self.parts, self.renders = parts, 0
        self.labels = {}
        for name, rgb in colours.items():
            if name not in parts.names:
                raise CounterfactualError(_no_part(name, parts.names))
            self.labels[parts.names.index(name)] = np.asarray(rgb, dtype=np.float64)

    def __call__(self, obs: np.ndarray, states: np.ndarray) -> np.ndarray:
        labels = np.asarray(self.parts.segment(states))
        self.renders += len(states)
        obs = np.array(obs, copy=True)
        for k, rgb in self.labels.items():
            obs[labels == k] = np.round(rgb * 255).astype(np.uint8) if obs.dtype == np.uint8 else rgb
        return obs


def _no_part(name: str, names) -> str:
    near = difflib.get_close_matches(name, list(names), n=3, cutoff=0.5)
    hint = f"did you mean {', '.join(map(repr, near))}? " if near else ""
    shown = ", ".join(list(names)[:40]) + (f", ... ({len(names)} in all)" if len(names) > 40 else "")
    # `remove: [leg at (7.4, 1.8)]` is two YAML items, 'leg at (7.4' and '1.8)': say so, not just "no part"
    split = (" YAML splits a flow list [a, b] at every comma, so a name holding one must be quoted or the list"
             " written one item a line." if name.count("(") != name.count(")") else "")
    return f"no scene part named {name!r} ({hint}parts: {shown}){split}"


class _Chain:
    def __init__(self, steps):
        self.steps = steps

    def __call__(self, obs, states):
        for s in self.steps:
            obs = s(obs, states)
        return obs

    @property
    def renders(self) -> int:
        return sum(getattr(s, "renders", 0) for s in self.steps)


@contextlib.contextmanager
def applied(cf, loop_pair, loaded, variant_name: str):
    """The camera loop with `cf` in force: (loop pair, extra-renders counter). A `set` counterfactual gets
    a loop of its own (the spec loaded again with the changes); the others change the shared loop's
    sensor for the duration."""
    own = None
    if cf.set:
        if loaded.file is None:
            raise CounterfactualError("a counterfactual with `set` needs the spec's file, to load it again")
        from ..core.errors import SpecError
        from ..core.loader import load_spec

        try:
            changed = load_spec(loaded.file, [*loaded.overrides, *cf.set]).variants[variant_name]
        except SpecError as exc:
            raise CounterfactualError(f"the spec with {', '.join(cf.set)} is not valid: {exc}") from None
        own = loop_pair = open_loop(changed)
    loop, counter = loop_pair
    steps, perturbation = [], None
    try:
        if cf.remove or cf.recolour:
            parts = scene_parts_of(counter.inner)
            if parts is None:
                raise CounterfactualError(f"the {loop.variant.sensor.name!r} sensor has no scene parts to remove or "
                                          "recolour")
            bad = [p for p in cf.remove if p not in parts.removable]
            if bad:
                raise CounterfactualError(_no_part(bad[0], parts.removable))
            if cf.recolour:
                steps.append(Recolour(parts, cf.recolour))
        if cf.mask or cf.blend:
            perturbation = Perturbation([parse_mask(m) for m in cf.mask],
                                        [parse_blend(b, loaded.variants) for b in cf.blend], loaded, loop.variant)
            steps.append(perturbation)
        before_mod, before_removed = counter.modify, counter.removed
        chain = _Chain(steps)
        counter.modify = chain if steps else before_mod
        counter.removed = tuple(cf.remove)
        try:
            yield loop_pair, chain
        finally:
            counter.modify, counter.removed = before_mod, before_removed
    finally:
        if perturbation is not None:
            perturbation.close()
        if own is not None:
            own[0].close()


# --- one entry -------------------------------------------------------------------------------------

def _sites(rolls: list[dict], x0s: list[dict]) -> list[dict]:
    """The crash-site table of failing rollouts: what each hit, how many, an example start, mean failure time."""
    groups: dict[str, list[int]] = {}
    for i, r in enumerate(rolls):
        if r["failed"]:
            groups.setdefault(r["hit"], []).append(i)
    rows = []
    for hit, idx in sorted(groups.items(), key=lambda g: (-len(g[1]), str(g[0]))):
        times = [rolls[i]["failure_time_s"] for i in idx if rolls[i]["failure_time_s"] is not None]
        rows.append({"hit": hit, "rollouts": len(idx), "example_start": x0s[idx[0]], "example_end": rolls[idx[0]]["end"],
                     "mean_failure_time_s": float(np.mean(times)) if times else None})
    return rows


def answer_hypothesis(h, loaded, datas, loops, log=print, dt: float = DEFAULT_DT) -> dict:
    """The answer to one hypothesis (a JSON-able dict); `loops` gives each variant's (loop, counter)."""
    t0 = time.perf_counter()
    reference = reference_of(loaded)
    name = _variant_name(h)
    cam, ref = datas[name], datas[reference]
    grid = cam.grid
    horizon = cam.variant.spec.analysis.horizon
    vision = cam.tube & ~on_grid(ref, grid)
    nodes = np.unique(set_nodes(h, grid)) if not h.starts else set_nodes(h, grid)
    for other in h.safe_with:  # e.g. the night-only states: outside the morning's tube
        nodes = nodes[~on_grid(datas[other], grid).ravel()[nodes]]
    flat_cam, flat_ref, flat_vis = cam.tube.ravel(), on_grid(ref, grid).ravel(), vision.ravel()
    grid_part = {"nodes": int(len(nodes)), "camera_fails": int(flat_cam[nodes].sum()),
                 "reference_fails": int(flat_ref[nodes].sum()), "vision_induced": int(flat_vis[nodes].sum())}
    grid_part["share"] = grid_part["vision_induced"] / max(1, grid_part["nodes"])
    rng = np.random.default_rng([h.seed, HYPOTHESES_VERSION])
    if h.starts:
        pool_kind = "the starts"
        pick = np.arange(len(h.starts))
        if len(pick) > h.samples:
            pick = np.sort(rng.choice(pick, size=h.samples, replace=False))
        x0 = np.array([[h.starts[i][n] for n in grid.names] for i in pick], dtype=np.float64)
    else:
        pool = nodes[flat_vis[nodes]]
        pool_kind = "its vision-induced grid nodes"
        if len(pool) == 0:
            pool, pool_kind = nodes, "its grid nodes (none is vision-induced on the grid)"
        pick = np.sort(rng.choice(pool, size=min(h.samples, len(pool)), replace=False))
        idx = np.unravel_index(pick, grid.shape)
        x0 = np.stack([grid.axes[d].nodes[i] for d, i in enumerate(idx)], axis=1).astype(np.float64)
    starts = [{n: float(v) for n, v in zip(grid.names, row)} for row in x0]
    if len(x0) == 0:
        rolls = {"sampled": 0, "from": pool_kind, "vision_induced": 0, "camera_fails": 0, "reference_fails": 0}
        cfs = [{"name": cf.label(), "control": cf.control, "spec": cf.model_dump(mode="json", exclude_defaults=True),
                "rolled": 0, "saved": 0, "share": None, "still_failing": [], "renders": 0, "error": None}
               for cf in h.counterfactuals]
        says = "the set holds no grid node" + (f" outside the {', '.join(h.safe_with)} tube" if h.safe_with else "")
        return {"name": h.name, "suspect": h.suspect, "variant": name, "reference": reference, "set": _set_text(h),
                "samples": h.samples, "seed": h.seed, "saves": h.saves, "grid": grid_part, "rollouts": rolls,
                "states": [], "crash_sites": [], "counterfactuals": cfs, "verdict": "not found", "says": says,
                "renders": 0, "seconds": round(time.perf_counter() - t0, 2)}
    pairs = {v: loops(v) for v in (name, reference)}
    # renders are the camera's: the reference's observations (a state sensor's, most often) are not counted
    renders0 = pairs[name][1].renders
    log(f"hypotheses: {h.name}: {len(x0)} states from {pool_kind}, rolled out with {name} and {reference}")
    with_cam = _rollout(pairs[name], x0, horizon, dt)
    with_ref = _rollout(pairs[reference], x0, horizon, dt)
    renders = pairs[name][1].renders - renders0
    induced = [i for i in range(len(x0)) if with_cam[i]["failed"] and not with_ref[i]["failed"]]
    states = [{"start": starts[i], "camera": with_cam[i], "reference": with_ref[i],
               "vision_induced": i in induced, "saved_by": []} for i in range(len(x0))]
    rolls = {"sampled": len(x0), "from": pool_kind, "vision_induced": len(induced),
             "camera_fails": sum(r["failed"] for r in with_cam), "reference_fails": sum(r["failed"] for r in with_ref)}
    sites = _sites([with_cam[i] for i in induced], [starts[i] for i in induced])
    cfs = []
    x_ind = x0[induced]
    for k, cf in enumerate(h.counterfactuals):
        row = {"name": cf.label(), "control": cf.control, "spec": cf.model_dump(mode="json", exclude_defaults=True),
               "rolled": len(induced),
               "saved": 0, "share": None, "still_failing": [], "renders": 0, "error": None}
        if len(induced):
            try:
                with applied(cf, pairs[name], loaded, name) as (pair, extra):
                    before = pair[1].renders
                    got = _rollout(pair, x_ind, horizon, dt)
                    row["renders"] = pair[1].renders - before + extra.renders
            except UserError as exc:  # no such part, no images to mask, an invalid `set`: said in its row
                row["error"] = str(exc)
                log(f"hypotheses: {h.name}: counterfactual {cf.label()!r} not tried: {exc}")
            else:
                saved = [i for i, r in zip(induced, got) if not r["failed"]]
                for i in saved:
                    states[i]["saved_by"].append(k)
                row.update(saved=len(saved), share=len(saved) / len(induced),
                           still_failing=_sites([r for r in got if r["failed"]],
                                                [starts[i] for i, r in zip(induced, got) if r["failed"]]))
                renders += row["renders"]
        cfs.append(row)
    verdict, says = _verdict(h, grid_part, rolls, sites, cfs)
    log(f"hypotheses: {h.name}: {verdict}: {says}")
    return {"name": h.name, "suspect": h.suspect, "variant": name, "reference": reference, "set": _set_text(h),
            "samples": h.samples, "seed": h.seed, "saves": h.saves, "grid": grid_part, "rollouts": rolls,
            "states": states, "crash_sites": sites, "counterfactuals": cfs, "verdict": verdict, "says": says,
            "renders": int(renders), "seconds": round(time.perf_counter() - t0, 2)}


def _pct(a: int, b: int) -> str:
    return f"{a} of {b}" + (f" ({a / b:.0%})" if b else "")


def _verdict(h, grid_part, rolls, sites, cfs) -> tuple[str, str]:
    n, v = grid_part["nodes"], grid_part["vision_induced"]
    where = (f"{v} of the {n} grid nodes {'nearest its starts' if h.starts else 'of its set'} are vision-induced"
             + (f" ({v / n:.0%})" if n else ""))
    k, c = rolls["sampled"], rolls["vision_induced"]
    if c == 0:
        return "not found", (f"{where}; none of the {k} states rolled out from {rolls['from']} fails with the camera "
                             f"and stays safe with the reference ({rolls['camera_fails']} fail with the camera, "
                             f"{rolls['reference_fails']} with the reference)")
    hit = "; ".join(f"{s['hit']} ({s['rollouts']})" for s in sites[:3])
    told = (f"{where}; {c} of the {k} states rolled out are vision-induced (fail with the camera, stay safe with the "
            f"reference), ending at {hit}")
    tried = [r for r in cfs if r["error"] is None and not r["control"]]
    controls = [r for r in cfs if r["error"] is None and r["control"]]
    if not tried:
        why = "; ".join(r["error"] for r in cfs if r["error"]) or "only controls are given"
        return "partly", f"{told}; no counterfactual could be tried ({why})"
    best = max(tried, key=lambda r: (r["saved"], -cfs.index(r)))
    others = [r for r in tried if r is not best]
    rest = ("; other counterfactuals: " + "; ".join(f"{r['name']}: {r['saved']} of {r['rolled']}" for r in others)
            if others else "")
    if controls:
        rest += "; controls: " + "; ".join(f"{r['name']}: {r['saved']} of {r['rolled']}" for r in controls)
    if best["share"] < h.saves:
        # a change that moves the crash elsewhere is not one that changes nothing: say where they now end
        still = "; ".join(f"{s['hit']} ({s['rollouts']})" for s in best["still_failing"][:3])
        return "partly", (f"{told}; but no counterfactual saves {h.saves:.0%} of them: with the best, {best['name']}, "
                          f"{_pct(best['saved'], c)} succeed" + (f", the others ending at {still}" if still else "")
                          + rest)
    fooled = [r for r in controls if r["share"] >= h.saves]
    if fooled:
        return "partly", (f"{told}; with {best['name']}, {_pct(best['saved'], c)} succeed, but so do "
                          f"{_pct(fooled[0]['saved'], c)} with the control {fooled[0]['name']}: the change, not what it "
                          f"changes, may be what saves them{rest}")
    return "found", f"{told}; with {best['name']}, {_pct(best['saved'], c)} succeed{rest}"


# --- every entry, stored ---------------------------------------------------------------------------

def run_hypotheses(loaded, datas, out: Path, log=print, reuse: bool = True, only=None, executor=None) -> list[dict]:
    """Test every hypothesis of the spec (or those named in `only`), reusing stored answers made under the
    same key; store each in OUT/hypotheses/NAME.json. Entries whose variants are not in `datas` are
    skipped with a note in their answer. `executor` (one that runs jobs, a `RayExecutor`): each
    hypothesis to test is one task on its workers, answered there as it would be here."""
    todo = [h for h in entries(loaded) if only is None or h.name in only]
    if not todo:
        return []
    reference = reference_of(loaded)
    folder = Path(out) / FOLDER
    answers, opened = [], {}
    remote = [] if executor is not None and hasattr(executor, "map") else None

    def loops(name):
        if name not in opened:
            opened[name] = open_loop(datas[name].variant)
        return opened[name]

    try:
        for h in todo:
            name = _variant_name(h)
            if reference is None:
                answers.append({"name": h.name, "suspect": h.suspect, "verdict": None,
                                "skipped": "the spec has no reference variant to tell vision-induced failures by"})
                continue
            missing = [v for v in (name, reference) if v not in datas or datas[v].variant is None]
            missing += [v for v in h.safe_with if v not in datas]
            if missing:
                answers.append({"name": h.name, "suspect": h.suspect, "verdict": None, "skipped":
                                f"needs the solved variants {', '.join(missing)} of this run, with the spec"})
                continue
            key = answer_key(h, datas, reference)
            got = stored_answer(out, h, key) if reuse else None
            if got is not None:
                log(f"hypotheses: {h.name}: {got['verdict']} (stored answer reused)")
                answers.append(got | {"reused": True})
                continue
            if remote is not None:  # answered below, on the executor's workers
                remote.append((len(answers), h, key))
                answers.append(None)
                continue
            j = answer_hypothesis(h, loaded, datas, loops, log=log) | {"key": key}
            save_answer(folder, j)
            answers.append(j)
        if remote:
            from .explain_tasks import ExplainOn

            for i, j in ExplainOn(executor, datas, loaded, folder, log).hypotheses(remote).items():
                answers[i] = j
    finally:
        for loop, _ in opened.values():
            loop.close()
    return answers

"""Explain one failure mode: along the representative's failing rollout (real sensor and policy),
find the image region the policy's error depends on (occlusion sensitivity, analysis/attribution.py),
then prove or refute it by counterfactual rollouts: the region masked in every frame, a box of the
same size elsewhere as a control, and the paper's blend sweep (the region blended towards its
neutral replacement). Where the sensor has scene parts (contracts.SceneParts), the same in the
scene's own words (analysis/parts.py): attribution per part, rollouts with a part removed from the
scene against control parts of similar area, and the parts the failing loop sees against its nearest
succeeding neighbours. The frames are chosen among the steps before the point of no return
(analysis/no_return.py): while the ideal loop could still recover. Bounded by a render and a time budget;
deterministic; stored in the run folder, and reused by a later call with the same inputs unless the
budget cut the stored one short and the new budget is larger.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .. import __version__
from ..core.errors import UserError
from ..core.simulate import step_count
from .attribution import (FILLS, Filler, Frames, boxes, control_box, fit_region, occlusion_map, paint,
                          pick_frames, policy_error, rect_json)
from .data import estimate_map
from .kinds import add_kinds
from .no_return import ReferenceTube, window
from .parts import PartOptions, explain_in_parts, neighbour_starts
from .perturb import Rect
from .region_parts import removal_text, shows_text
from .trajectories import DEFAULT_DT, is_image, open_loop

# 2: scene parts; 3: frames before the point of no return; 4: coverage and conditions; 5: visibility
# proved by rollouts, control parts within a bound on their area ratio; 8: a proved box in scene parts; 9: training
# coverage in the network's features for a network trained in other scenes (TrainingData.observations)
EXPLAIN_VERSION = 9
# a difference mode's own version (vision modes' stored explanations stay valid): 1: training coverage too
DIFFERENCE_VERSION = 1
CAUSED = "caused by region {r}: masking it turns the failure into a success"
NO_REGION = "no single region explains it"


@dataclass(frozen=True)
class Options:
    frames: int = 3
    patch: int | None = None  # pixels; default: an eighth of the image's shorter side
    stride: int | None = None  # default: half the patch
    fill: str = "background"
    fill_from: str | None = None  # the variant whose images fill with fill="reference" (default: the reference)
    weights: tuple[float, ...] = (0.25, 0.5, 0.75)
    max_renders: int = 3000
    max_seconds: float = 600.0
    seed: int = 0
    dt: float = DEFAULT_DT
    min_share: float = 0.05  # a region must cut the error by this share to be a candidate
    parts: bool = True  # explain in scene parts where the sensor has them
    part_candidates: int = 3
    part_controls: int = 5
    neighbours: int = 3

    def part_options(self) -> PartOptions:
        return PartOptions(candidates=self.part_candidates, controls=self.part_controls, neighbours=self.neighbours)

    def __post_init__(self):
        if self.fill not in FILLS:
            raise UserError(f"--fill: {self.fill!r} is not one of {', '.join(FILLS)}")

    def to_json(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


class Budget:
    def __init__(self, renders: int, seconds: float, counters, spent: int = 0):
        self.renders, self.seconds, self.counters = renders, seconds, counters
        self.t0 = time.perf_counter()
        self.start = self.used() - spent  # renders already spent on this mode (confirming its start)
        self.refused = False  # whether some step was skipped for want of budget (the result is cut short)

    def used(self) -> int:
        return sum(c.renders for c in self.counters)

    def spent(self) -> int:
        return self.used() - self.start

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def allows(self, renders: int) -> bool:
        ok = self.spent() + renders <= self.renders and self.elapsed() < self.seconds
        self.refused |= not ok
        return ok


class _Reserve:
    """A budget that keeps `renders` back for what comes after."""

    def __init__(self, budget: Budget, renders: int):
        self.budget, self.renders = budget, renders

    def allows(self, renders: int) -> bool:
        return self.budget.allows(renders + self.renders)


class RegionFill:
    """modify(observations, states) for CountingSensor: `box` painted with the filler in every image."""

    def __init__(self, box: Rect, filler: Filler, weight: float = 1.0, reference=None):
        self.box, self.filler, self.weight, self.reference = box, filler, weight, reference
        self.renders = 0

    def __call__(self, obs: np.ndarray, states: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs)
        source = None
        if self.filler.kind == "reference":
            source = np.asarray(self.reference.observe(states))
            self.renders += len(source)
        elif self.filler.kind == "blur":
            source = self.filler.prepare(obs)
        return paint(obs, self.box, self.filler.content(obs, self.box, source), self.weight)


def _identity(variant) -> dict:
    """What decides a variant's closed loop: its spec and each plugin's name, version and config."""
    plugins = {k: [c.name, c.registration.version, c.config.model_dump(mode="json")] for k, c in variant.plugins.items()}
    return {"spec": variant.spec.model_dump(mode="json"), "plugins": plugins}


BUDGET_KEYS = ("max_renders", "max_seconds")


def cache_key(fs, mode, actual, reference, options: Options, starts) -> str:
    """What decides the explanation, its budget aside (stored() weighs the budget)."""
    said = {k: v for k, v in options.to_json().items() if k not in BUDGET_KEYS}
    v = [__version__, EXPLAIN_VERSION] + ([DIFFERENCE_VERSION] if fs.kind == "difference" else [])
    blob = json.dumps({"v": v, "set": fs.key, "rep": mode.representative,
                       "starts": starts,
                       "actual": _identity(actual), "reference": _identity(reference), "options": said},
                      sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def stored(folder: Path, tag: str, key: str, options: Options | None = None) -> dict | None:
    """The stored explanation with this key, unless the budget cut it short and `options` give a
    larger one (then it is made again, deeper)."""
    path = folder / f"{tag}.json"
    try:
        j = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not (folder / f"{tag}.npz").exists():
        return None
    return j if reusable(j, key, options) else None


def reusable(j: dict, key: str, options: Options | None = None) -> bool:
    """Whether a stored explanation answers for `key`: made with it, and not cut short by a smaller
    budget than `options` give."""
    if j.get("key") != key:
        return False
    if options is not None and j.get("cut_short"):
        had = j.get("budget") or {}
        if options.max_renders > had.get("renders", 0) or options.max_seconds > had.get("seconds", 0):
            return False
    return True


class FolderStore:
    """Where explanations are kept: FOLDER/TAG.json and TAG.npz. A cluster's worker is given a store
    of its own (analysis/explain_tasks.py), whose saves travel back to the driver, which writes them here."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)

    def stored(self, tag: str, key: str, options: Options | None = None) -> dict | None:
        return stored(self.folder, tag, key, options)

    def save(self, tag: str, out: dict, arrays: dict) -> None:
        from ..core.files import atomic_write

        self.folder.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(self.folder / f"{tag}.npz", **arrays)
        atomic_write(self.folder / f"{tag}.json", json.dumps(out, indent=2) + "\n")  # last: the JSON says done


def mode_tag(fs, mode) -> str:
    """The explanation's file name: the set and the mode, with its sub-mode's letter where split."""
    return f"{fs.key.replace(':', '_')}_M{mode.id}{mode.extra.get('submode', '')}"


def _outcome(ro, sets) -> dict:
    margin = float(np.min(sets.target(ro.states[:, 0]))) if sets.target is not None else None
    ft = float(ro.failure_time[0]) if np.isfinite(ro.failure_time[0]) else None
    return {"failed": bool(ro.failed[0]), "failure_time_s": ft, "min_failure_margin": margin}


def explain_mode(fs, mode, datas: dict, folder: Path, options: Options = Options(), log=print,
                 loops=None, starts: list[dict] | None = None, fill_variant=None, store=None) -> dict:
    """The explanation of one mode of a failure set (or of one of its sub-modes: mode.extra holds its
    letter), from the store when the same one was made before.
    It starts from the first of `starts` (default: the representative) where the actual variant fails
    and the reference succeeds. `store`: where it is looked up and kept (default: `folder`)."""
    actual, reference = datas[fs.actual].variant, datas[fs.reference].variant
    if actual is None or reference is None:
        raise UserError("explain needs the spec (the run folder alone does not say how to simulate)")
    tag = mode_tag(fs, mode)
    key = cache_key(fs, mode, actual, reference, options, starts)
    store = store or FolderStore(folder)
    old = store.stored(tag, key, options)
    if old is not None:
        log(f"explain: {fs.actual} M{mode.id}{mode.extra.get('submode', '')}: reused {Path(folder) / (tag + '.json')}")
        old["reused"] = True
        return old
    loops = {} if loops is None else loops
    own = not loops
    try:
        starts = starts or [dict(mode.representative)]
        label = f"{actual.name} M{mode.id}{mode.extra.get('submode', '')}"
        args = (estimate_map(datas[actual.name]), options, log, loops, label, fill_variant)
        near = lambda s: neighbour_starts(datas[actual.name].tube, datas[actual.name].grid, s, 8)  # noqa: E731
        # the reference's tube on its own grid, at the rollout's states (the same states, in the same order)
        saver = f"the {reference.name} loop" if fs.kind == "difference" else "the true state"
        tube = (ReferenceTube(datas[reference.name], saver) if datas[reference.name].grid.names == actual.grid.names
                else None)
        out = explain_state(actual, reference, starts[0], *args, neighbours=near(starts[0]), no_return=tube)
        tried = 1
        steps = step_count(actual.spec.analysis.horizon, options.dt, "analysis.horizon")
        room = (options.max_renders - out["renders"]) // steps - 1  # leave room for the explanation itself
        if out["status"] == "not confirmed" and len(starts) > 1 and room >= 1:
            others = starts[1:1 + room]
            start, hit, spent = confirming_start(actual, reference, others, loops, options.dt)
            tried += len(others)
            if hit:
                out = explain_state(actual, reference, start, *args, spent=out["renders"] + spent,
                                    neighbours=near(start), no_return=tube)
            else:
                out["renders"] += spent
                out["evidence"].append(f"nor from {len(others)} other cell(s) of the mode")
        if out["status"] == "explained":  # training coverage and conditions beside the above, and the choice
            add_kinds(out, fs, datas, loops, options, log, label, near(dict(out["start"])))
    finally:
        if own:
            for loop, _ in loops.values():
                loop.close()
    out.update({"set": fs.key, "mode": mode.id, "representative": dict(mode.representative),
                "starts_tried": tried})
    if mode.extra.get("submode"):
        out["submode"] = mode.extra["submode"]
    out.update({"key": key, "tag": tag})
    store.save(tag, out, out.pop("_arrays"))
    out["reused"] = False
    return out


def confirming_start(actual, reference, starts: list[dict], loops: dict, dt: float) -> tuple[dict, bool, int]:
    """The first start state where `actual` fails and `reference` succeeds (all tried in one batched
    rollout per variant), else the first one; whether one did; the renders it cost."""
    for v in (actual, reference):
        if v.name not in loops:
            loops[v.name] = open_loop(v)
    x0 = np.array([[s[n] for n in actual.system.states] for s in starts])
    horizon = actual.spec.analysis.horizon
    before = loops[actual.name][1].renders
    fails = loops[actual.name][0].rollout(x0, horizon, dt, hold=True).failed
    safe = ~loops[reference.name][0].rollout(x0, horizon, dt, hold=True).failed
    hit = np.flatnonzero(fails & safe)
    return starts[int(hit[0]) if len(hit) else 0], len(hit) > 0, loops[actual.name][1].renders - before


def explain_state(actual, reference, state: dict, estimates: dict, options: Options = Options(), log=print,
                  loops: dict | None = None, label: str | None = None, fill_variant=None, spent: int = 0,
                  neighbours: list[dict] | None = None, no_return: ReferenceTube | None = None) -> dict:
    """The explanation of the failure of `actual` from one start state, against `reference`; not stored.
    `estimates` maps the policy's diagnostics to the states they estimate; `loops` (variant name ->
    open_loop) lets several explanations share one sensor and policy; `fill_variant` gives the images
    of --fill reference (default: the reference's); `neighbours`: states near the start outside the
    actual tube, nearest first, among which the visibility looks for succeeding loops; `no_return`:
    the reference's tube, whose point of no return bounds the frames (None: the whole rollout)."""
    own = loops is None
    loops = {} if loops is None else loops
    fill_variant = fill_variant or reference
    for v in (actual, reference, fill_variant):
        if v.name not in loops:
            loops[v.name] = open_loop(v)
    try:
        return _explain(actual, reference, state, estimates, loops, options, log, label or actual.name,
                        fill_variant, spent, neighbours or [], no_return)
    finally:
        if own:
            for loop, _ in loops.values():
                loop.close()


def _explain(actual, reference, state, estimates, loops, options: Options, log, label: str, fill_variant,
             spent: int = 0, neighbours: list[dict] = (), no_return: ReferenceTube | None = None) -> dict:
    loop_a, count_a = loops[actual.name]
    loop_r, count_r = loops[reference.name]
    loop_f, count_f = loops[fill_variant.name]
    x0 = np.array([[state[s] for s in actual.system.states]])
    state_reference = not is_image(np.asarray(loop_r.sensor.inner.observe(x0[:, loop_r.pose_index]))[0])
    counters = [count_a] + ([] if state_reference else [count_r])  # a state sensor renders nothing
    if options.fill == "reference" and count_f not in counters:
        counters.append(count_f)
    budget = Budget(options.max_renders, options.max_seconds, counters, spent)
    horizon = actual.spec.analysis.horizon
    steps = step_count(horizon, options.dt, "analysis.horizon")
    out = {"variant": actual.name, "reference": reference.name, "start": dict(state), "options": options.to_json(),
           "evidence": [],
           "budget": {"renders": options.max_renders, "seconds": options.max_seconds}, "_arrays": {}}

    def finish(status: str, verdict: str | None, caused: bool = False) -> dict:
        parts = out.get("parts") or {}
        said = [(parts.get("counterfactual") or {}).get("verdict"), (parts.get("visibility") or {}).get("verdict")]
        out["verdicts"] = [v for v in [*said, verdict] if v]  # in the scene's words first, then occlusion's
        out["parts_caused"] = bool((parts.get("counterfactual") or {}).get("caused"))
        out.update({"status": status, "verdict": verdict, "caused": caused, "renders": budget.spent(),
                    "seconds": round(budget.elapsed(), 2), "cut_short": bool(budget.refused or status == "budget")})
        log(f"explain: {label}: {'; '.join(out['verdicts']) or status} ({budget.spent()} renders, "
            f"{budget.elapsed():.1f} s)")
        return out

    ro = loop_a.rollout(x0, horizon, options.dt, keep_observations=True, hold=True)
    ro_ref = loop_r.rollout(x0, horizon, options.dt, hold=True)
    out["rollout"] = _outcome(ro, loop_a.sets)
    out["reference_rollout"] = _outcome(ro_ref, loop_r.sets)
    if not is_image(np.asarray(ro.observations[0])[0]):
        return finish("no images", None)
    if not ro.failed[0] or ro_ref.failed[0]:
        out["evidence"].append(f"from {_state_text(state)}, {actual.name} {'fails' if ro.failed[0] else 'succeeds'} "
                               f"and {reference.name} {'fails' if ro_ref.failed[0] else 'succeeds'}: not a confirmed "
                               "vision-induced failure, nothing to explain")
        return finish("not confirmed", None)
    end = len(ro.observations)
    if np.isfinite(ro.failure_time[0]):
        end = min(end, int(np.searchsorted(ro.times, ro.failure_time[0] - 1e-9)))
    end = max(end, 1)
    # the frames come from the steps before the point of no return (the failure's own state, at
    # step `end`, counts: it is in the reference tube)
    span = window(ro.states[:end + 1, 0], no_return, options.frames)
    span = replace(span, stop=min(span.stop, end))
    out["frames_window"] = span.to_json(ro.times) | {"text": span.text(ro.times)}
    out["evidence"].append(span.text(ro.times))
    images = np.stack([np.asarray(o)[0] for o in ro.observations[:end]])
    xs = ro.states[:end, 0]
    u = ro.controls[:end, 0]
    u_ref = loop_r.control(xs)
    departure = np.linalg.norm(u - u_ref, axis=1)
    error = policy_error(loop_a.policy, estimates, actual.grid)
    trace = error(images, xs, u_ref)
    out["error_kind"] = error.kind
    out["error_along_rollout"] = [float(e) for e in trace]
    out["departure_along_rollout"] = [float(d) for d in departure]

    h, w = images.shape[1:3]
    patch = options.patch or max(4, min(h, w) // 8)
    stride = options.stride or max(1, patch // 2)
    out["patch"], out["stride"] = patch, stride
    filler = Filler(options.fill, patch)
    ref_sensor = None
    ref_images = None
    if options.fill == "reference":
        f = fill_variant.name
        if tuple(fill_variant.system.depends_on) != tuple(actual.system.depends_on):
            raise UserError(f"--fill reference: the {f} sensor sees other states than {actual.name}'s")
        ref_sensor = loop_f.sensor
        ref_images = np.asarray(ref_sensor.observe(xs[:, loop_f.pose_index]))
        if ref_images.shape != images.shape:
            raise UserError(f"--fill reference: the {f} sensor gives {ref_images.shape[1:]}, not images like "
                            f"{actual.name}'s {images.shape[1:]}; use --fill background or blur, or --fill-from "
                            "a variant with the same camera")
    chosen = [span.first + i for i in pick_frames(departure[span.first:span.stop], options.frames)]
    found = _attribute(images, xs, u_ref, chosen, error, filler, ref_images, patch, stride, options)
    frames, region, maps = found.frames, found.region, found.maps
    parts = error.parts(frames.images, frames.states)
    out["frames"] = [{"step": m.step, "time_s": float(ro.times[m.step]),
                      "state": {n: float(x) for n, x in zip(actual.system.states, xs[m.step])},
                      "departure": float(departure[m.step]), "error": m.base_error,
                      "estimate_errors": {d: float(p[i]) for d, p in parts.items()},
                      "best_box": rect_json(m.best_box), "best_reduction": m.best_reduction}
                     for i, m in enumerate(maps)]
    out["_arrays"] = {"images": frames.images, "maps": np.stack([m.map for m in maps]),
                      "summed": np.sum([m.map for m in maps], axis=0), "steps": np.array(chosen), "error_trace": trace}
    out["region"] = rect_json(region) if region is not None else None
    out["policy_evaluations"] = found.evaluations
    log(f"explain: {label}: occlusion maps of {len(maps)} frames ({patch}-pixel patch, "
        f"stride {stride}, {found.evaluations} policy evaluations in batches); top region {out['region']}")
    if options.parts:
        # the scene's parts first, leaving the occlusion's own two rollouts (region, control box) their renders
        reserved = _Reserve(budget, 2 * steps * (2 if ref_sensor is not None else 1))
        got = explain_in_parts(loop_a, count_a, reserved, x0, horizon, options.dt, xs[:span.stop], frames,
                               out["_arrays"]["maps"], error, list(neighbours), options.part_options(), log, label,
                               region)
        if got is not None:
            out["parts"] = got
    if region is None:
        out["evidence"].append(f"occluding no patch cuts the policy's {error.kind} at the {len(chosen)} frames "
                               f"where it departs most from {reference.name} by more than {options.min_share:.0%} "
                               f"(best: {found.best_cut:.3g} of {found.base:.3g})")
        return finish("explained", NO_REGION)

    def masked_error(weight: float) -> float:
        return float(np.mean(frames.errors(error, region, filler, weight)))

    base_err = found.base / len(maps)
    out["region_error"] = {"original": base_err, "masked": masked_error(1.0)}

    def run(box: Rect, weight: float) -> dict | None:
        """A rollout from x0 with `box` painted in every frame; None when the budget cannot pay for it."""
        if not budget.allows(steps * (2 if ref_sensor is not None else 1)):
            return None
        count_a.modify = RegionFill(box, filler, weight, ref_sensor)
        try:
            r = loop_a.rollout(x0, horizon, options.dt, keep_observations=True, hold=True)
        finally:
            count_a.modify = None
        res = _outcome(r, loop_a.sets)
        seen = np.stack([np.asarray(o)[0] for o in r.observations])
        xs_r = r.states[:len(seen), 0]
        refs = loop_r.control(xs_r) if not error.estimates else np.zeros((len(seen), 1))
        res["mean_error"] = float(np.mean(error(seen, xs_r, refs)))
        return res

    cf = run(region, 1.0)
    if cf is None:
        out["evidence"].append("the render or time budget ran out before the counterfactual rollout")
        return finish("budget", None)
    out["counterfactual"] = cf
    box = control_box(region, h, w, options.seed)
    ctl = run(box, 1.0) if box is not None else None
    out["control"] = None if ctl is None else dict(ctl, box=rect_json(box))
    sweep = sorted({0.0, 1.0, *options.weights, *np.linspace(0, 1, 11).round(2).tolist()})
    rolls = []
    for wt in options.weights:
        res = run(region, wt)
        if res is None:
            out["evidence"].append(f"blend rollouts from weight {wt:g} on skipped: the budget ran out")
            break
        rolls.append(dict(res, weight=wt))
    out["blend"] = {"weights": sweep, "frame_error": [masked_error(wt) for wt in sweep],
                    "rollouts": [dict(out["rollout"], weight=0.0, mean_error=float(np.mean(trace)))] + rolls
                    + [dict(cf, weight=1.0)]}
    out["evidence"].append(f"occluding pixels {out['region']} at the {len(chosen)} frames where the policy departs "
                           f"most from {reference.name} cuts its {error.kind} from {base_err:.3g} to "
                           f"{out['region_error']['masked']:.3g}")
    verdict, caused = _verdict(out["evidence"], out["region"], cf, out["control"],
                               (out.get("parts") or {}).get("region"))
    return finish("explained", verdict, caused)


@dataclass(frozen=True)
class Found:
    frames: Frames
    maps: list
    region: Rect | None
    base: float  # the policy's error summed over the frames
    best_cut: float  # the largest cut of one patch, summed over the frames
    evaluations: int


def _attribute(images, xs, u_ref, chosen, error, filler, ref_images, patch, stride, options) -> Found:
    """Occlusion maps of the chosen frames and the region fitted around their most sensitive patch."""
    h, w = images.shape[1:3]
    # three patch sizes: a large patch removes what a small one cannot (a block-wise maximum in the
    # preprocessing, an object larger than the patch); the box is then fitted to what matters
    cand = [b for k in (1, 2, 4) if patch * k <= min(h, w) for b in boxes(h, w, patch * k, stride * k)]
    maps = [occlusion_map(images[k], xs[k], u_ref[k], error, filler, cand,
                          None if ref_images is None else ref_images[k], step=k) for k in chosen]
    sel = images[chosen]
    frames = Frames(sel, xs[chosen], u_ref[chosen],
                    ref_images[chosen] if ref_images is not None else filler.prepare(sel))
    total = np.sum([m.reductions for m in maps], axis=0)
    base = float(sum(m.base_error for m in maps))
    evals = len(cand) * len(chosen)
    region = None
    if total.max() > options.min_share * base:
        region, _, more = fit_region(cand[int(np.argmax(total))], frames, error, filler, stride,
                                     tol=0.02 * float(total.max()))
        evals += more
    return Found(frames, maps, region, base, float(total.max()), evals)


def _verdict(evidence: list, region, cf: dict, ctl: dict | None, in_parts: dict | None = None) -> tuple[str, bool]:
    """The occlusion verdict; a proved box is said in the scene's parts where the sensor has them."""
    if cf["failed"]:
        evidence.append(f"masked in every frame, the rollout still fails (t = {cf['failure_time_s']:.2f} s)")
        return NO_REGION, False
    evidence.append("masked in every frame, the rollout succeeds")
    if ctl is not None and not ctl["failed"]:
        evidence.append(f"but a box of the same size elsewhere, {ctl['box']}, also removes the failure: the failure "
                        "is fragile, not caused by this region")
        return NO_REGION, False
    if ctl is not None:
        evidence.append(f"a box of the same size elsewhere, {ctl['box']}, does not (the rollout still fails)")
    return CAUSED.format(r=f"{region}{shows_text(in_parts)}") + removal_text(in_parts), True


def _state_text(state: dict) -> str:
    return ", ".join(f"{k} = {v:.3g}" for k, v in state.items())

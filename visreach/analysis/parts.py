"""Explanations in scene parts, for sensors with the SceneParts contract (core/contracts.py): which
part of the scene the policy's error comes from, proved by re-rendering the whole closed loop with the
part taken out of the scene, and which parts the failing loop sees (or misses) against the nearest
succeeding loops of the same variant.

Three steps, each bounded by the explanation's render budget:
- attribution: at the frames the occlusion maps were made on, per part the occlusion map summed over
  its pixels, its image area, and the cut in the policy's error when the part is removed from the
  scene at those frames (one re-render per part and frame);
- counterfactual: for the (up to 3) parts whose removal cuts the error most, a closed-loop rollout from the same
  start with the part removed in every frame; a part that turns the failure into a success is tried
  against `controls` other parts of the most similar image area: it is the cause when none of them
  saves the loop;
- visibility: the share of the failing loop's frames in which each part is in view, against the same
  share over the nearest grid states outside the tube whose rollouts succeed: a failure caused by
  something absent shows as a part the safe loops see and the failing one does not. The finding is
  then proved or refuted by rollouts with that part removed from the scene (visibility_proof.py).

Control parts are the removable parts in view whose image area is nearest the part's, within
`area_ratio` of it either way: a part forty times larger is no control "of similar area"; where fewer
than `controls` are that close, the verdict says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .attribution import rect_json
from .region_parts import shown

VISIBLE_PIXELS = 4  # a part is in view in a frame when it covers at least this many pixels
VISIBLE_SHARE = 0.001  # and at least this share of the image (a few far-off pixels are not "in view")


def visible_pixels(h: int, w: int) -> float:
    return max(VISIBLE_PIXELS, VISIBLE_SHARE * h * w)

CAUSED = ("caused by the {part}: removing it from the scene turns the failure into a success; removing {controls} "
          "does not ({said})")
FRAGILE = ("removing the {part} turns the failure into a success, but so does removing the {control} (a control "
           "part, {ratio:.2g}x its area): no single part explains it")
NONE_TRIED = ("none of the {n} tried explains it: with each removed from the scene ({parts}), the rollout "
              "still fails")
ONE_TRIED = "the one part tried, the {part}, does not explain it: with it removed from the scene the rollout still fails"
NO_CONTROL = ("removing the {part} turns the failure into a success, but no other removable part in view is "
              "within {ratio:g}x its area to compare with: not shown to be the one cause")
NO_CANDIDATE = ("no scene part explains it: removing any one of the {n} in view does not cut the policy's "
                "error at the chosen frames")


def none_tried(parts: list[str]) -> str:
    """The verdict when no part tried saves the loop ("none of the 1 part" reads badly)."""
    if len(parts) == 1:
        return ONE_TRIED.format(part=parts[0])
    return NONE_TRIED.format(n=_count(len(parts), "part"), parts=", ".join(parts))


def _count(k: int, what: str) -> str:
    return f"{k} {what}" if k == 1 else f"{k} {what}s"


def scene_parts_of(sensor):
    """The sensor's SceneParts (through a wrapper such as CountingSensor), or None."""
    get = getattr(sensor, "scene_parts", None)
    return get() if callable(get) else None


@dataclass(frozen=True)
class PartOptions:
    candidates: int = 3  # parts tried by counterfactual rollout, those whose removal cuts the error most
    controls: int = 5  # control parts of similar image area per part that saves the loop
    neighbours: int = 3  # succeeding neighbours whose frames the visibility compares with
    neighbour_tries: int = 8  # nearest states outside the tube rolled out to find them
    area_ratio: float = 10.0  # a control part's image area is within this factor of the part's, either way

    def to_json(self) -> dict:
        return dict(self.__dict__)


def attribution(parts, dep_states: np.ndarray, images: np.ndarray, states: np.ndarray, u_ref: np.ndarray,
                error, maps: np.ndarray | None) -> tuple[list[dict], np.ndarray]:
    """Per part in view at the frames: image share, occlusion sum, the error cut by removing it.
    `dep_states` are the frames' states over the sensor's columns. Returns (rows sorted by the cut,
    the frames' labels)."""
    labels = np.asarray(parts.segment(dep_states))
    base = float(np.sum(error(images, states, u_ref)))
    n, h, w = labels.shape
    rows = []
    for k, name in enumerate(parts.names):
        pixels = (labels == k).sum(axis=(1, 2))
        if pixels.max() < visible_pixels(h, w):
            continue
        row = {"part": name, "area": float(pixels.mean() / (h * w)),
               "frames_in_view": int((pixels >= visible_pixels(h, w)).sum()),
               "occlusion": float(np.sum(maps[labels == k])) if maps is not None else None, "removal_cut": None}
        if name in parts.removable:
            without = np.asarray(parts.observe_without(dep_states, (name,)))
            row["removal_cut"] = base - float(np.sum(error(without, states, u_ref)))
        rows.append(row)
    rows.sort(key=lambda r: (-(r["removal_cut"] if r["removal_cut"] is not None else -math.inf), r["part"]))
    return rows, labels


def controls_for(part: str, area: dict[str, float], removable, k: int, exclude=(),
                 max_ratio: float = PartOptions.area_ratio) -> list[str]:
    """The k removable parts in view (area > 0) whose image area is nearest the part's (in ratio), each
    within `max_ratio` of it either way (fewer than k where fewer are that close)."""
    own = max(area.get(part, 0.0), 1e-9)
    gap = {p: abs(math.log(max(a, 1e-9) / own)) for p, a in area.items()
           if a > 0 and p != part and p in removable and p not in exclude}
    pool = sorted((p for p, g in gap.items() if g <= math.log(max_ratio) + 1e-12), key=lambda p: (gap[p], p))
    return pool[:k]


def controls_text(part: str, controls: list[str], area: dict[str, float], wanted: int,
                  max_ratio: float) -> tuple[str, str]:
    """("any of 5 control parts of the nearest image area", "the X, 1.2x its area, ..."), the second
    saying so where fewer than `wanted` were within `max_ratio` of the part's area."""
    said = ", ".join(f"the {c}, {area[c] / max(area.get(part, 0.0), 1e-12):.2g}x its area" for c in controls)
    if len(controls) < wanted:
        said += f"; no other removable part in view is within {max_ratio:g}x its area"
    if len(controls) == 1:
        return "the one control part of similar image area", said
    return f"any of {len(controls)} control parts of the nearest image area", said


def mean_areas(labels: np.ndarray, names) -> dict[str, float]:
    """Each part's mean share of the image over frames [T, H, W], for the parts in view in some frame."""
    least = visible_pixels(*labels.shape[1:3])
    out = {}
    for k, name in enumerate(names):
        pixels = (labels == k).sum(axis=(1, 2))
        if pixels.max(initial=0) >= least:
            out[name] = float(pixels.mean() / (labels.shape[1] * labels.shape[2]))
    return out


def counterfactuals(rows: list[dict], removable, base_error: float, run, options: PartOptions,
                    areas: dict[str, float] | None = None) -> dict:
    """Rollouts with parts removed; `run(parts)` -> outcome dict, or None when the budget is spent.
    Controls are matched by `areas` (each part's mean image share over the failing rollout's frames;
    default: over the attribution's frames). Returns {"verdict", "caused", "part", "tried", "controls"}."""
    area = dict(areas) if areas else {r["part"]: r["area"] for r in rows}
    candidates = [r["part"] for r in rows if r["removal_cut"] is not None and r["removal_cut"] > 0][:options.candidates]
    out = {"verdict": None, "caused": False, "part": None, "tried": [], "controls": [], "budget": False}
    if not candidates:
        out["verdict"] = NO_CANDIDATE.format(n=_count(len(rows), "part"))
        return out
    for part in candidates:
        res = run((part,))
        if res is None:
            out["budget"] = True
            break
        out["tried"].append(dict(res, part=part))
        if res["failed"]:
            continue
        # any other part may be a control, another candidate too: if removing it saves the loop as well,
        # this part is not the one cause
        controls = controls_for(part, area, removable, options.controls, max_ratio=options.area_ratio)
        saved_by = None
        for c in controls:
            got = run((c,))
            if got is None:
                out["budget"] = True
                break
            out["controls"].append(dict(got, part=c, control_for=part))
            if not got["failed"]:
                saved_by = c
                break
        if out["budget"]:
            break
        if not controls:  # it saves the loop, with nothing of similar area to weigh it against
            out.update(verdict=NO_CONTROL.format(part=part, ratio=options.area_ratio), part=part)
            return out
        if saved_by is None:
            lead, said = controls_text(part, controls, area, options.controls, options.area_ratio)
            out.update(verdict=CAUSED.format(part=part, controls=lead, said=said), caused=True, part=part)
            return out
        if saved_by is not None:
            out["verdict"] = FRAGILE.format(part=part, control=saved_by,
                                            ratio=area.get(saved_by, 0.0) / max(area.get(part, 0.0), 1e-12))
            out["part"] = part
            return out
    if out["budget"] and out["verdict"] is None:
        return out
    out["verdict"] = none_tried([t["part"] for t in out["tried"]])
    return out


def in_view(labels: np.ndarray, names) -> dict[str, float]:
    """The share of frames [T, H, W] in which each part is in view (visible_pixels or more)."""
    t = max(len(labels), 1)
    least = visible_pixels(*labels.shape[1:3])
    return {name: float(((labels == k).sum(axis=(1, 2)) >= least).sum() / t) for k, name in enumerate(names)}


VISIBILITY_GAP = 0.5  # a part's share of frames in view must differ by this much to be a visibility finding


def visibility(names, failing: np.ndarray, safe: np.ndarray | None, min_gap: float = VISIBILITY_GAP) -> dict:
    """Which parts the failing loop's frames show, against the safe neighbours' frames; the verdict
    names the part with the largest difference in either direction when it is at least `min_gap`."""
    fail = in_view(failing, names)
    out = {"failing_frames": int(len(failing)), "safe_frames": 0 if safe is None else int(len(safe)),
           "failing": fail, "safe": None, "verdict": None, "part": None, "missing": None}
    if safe is None or len(safe) == 0:
        out["verdict"] = "no succeeding neighbour found to compare the failing loop's view with"
        return out
    ok = in_view(safe, names)
    out["safe"] = ok
    gaps = sorted(((ok[n] - fail[n], n) for n in names), key=lambda g: (-abs(g[0]), g[1]))
    gap, part = gaps[0]
    if abs(gap) < min_gap:
        out["verdict"] = (f"the failing loop sees the same parts as its safe neighbours (no part's share of frames in "
                          f"view differs by {min_gap:.0%} or more)")
        return out
    out.update(part=part, missing=gap > 0, gap=float(gap))
    out["verdict"] = (f"the {part} is in view in {fail[part]:.0%} of the failing frames and {ok[part]:.0%} of the "
                      f"safe neighbours'")
    # and the largest difference the other way, when it too is large: what the failing loop sees instead
    other = [(g, n) for g, n in gaps if (g < 0) == (gap > 0) and abs(g) >= min_gap]
    if other:
        g, n = other[0]
        out["other_part"] = n
        out["verdict"] += f"; the {n} in {fail[n]:.0%} and {ok[n]:.0%}"
    return out


def neighbour_starts(tube: np.ndarray, grid, state: dict, k: int) -> list[dict]:
    """The k grid nodes outside the tube nearest `state` (in cells of each axis), nearest first."""
    names = [a.name for a in grid.axes]
    outside = np.argwhere(~np.asarray(tube, bool))
    if len(outside) == 0:
        return []
    idx = np.array([[float(np.interp(state[a.name], a.nodes, np.arange(len(a.nodes)))) for a in grid.axes]])
    d = np.linalg.norm(outside - idx, axis=1)
    order = np.lexsort((np.arange(len(d)), d))[:k]
    return [{n: float(a.nodes[i]) for n, a, i in zip(names, grid.axes, outside[j])} for j in order]


class CountedParts:
    """A SceneParts whose renders count on the explanation's render counter."""

    def __init__(self, parts, counter):
        self.parts, self.counter = parts, counter
        self.names, self.removable = tuple(parts.names), tuple(parts.removable)

    def segment(self, states):
        self.counter.renders += len(states)
        return self.parts.segment(states)

    def observe_without(self, states, removed):
        self.counter.renders += len(states)
        return self.parts.observe_without(states, removed)


def _outcome(ro, i: int = 0) -> dict:
    ft = float(ro.failure_time[i]) if np.isfinite(ro.failure_time[i]) else None
    return {"failed": bool(ro.failed[i]), "failure_time_s": ft}


def explain_in_parts(loop, counter, budget, x0: np.ndarray, horizon: float, dt: float, failing_states: np.ndarray,
                     frames, maps: np.ndarray | None, error, neighbours: list[dict], options: PartOptions,
                     log=print, label: str = "", region=None) -> dict | None:
    """The scene-parts explanation of a failing rollout from x0 (`failing_states` [T, n]: its states
    before the failure; `frames`: the occlusion maps' Frames), or None when the sensor has no parts.
    `region`: the occlusion's box (a Rect), whose parts are named and removed together, last.
    `budget.allows(renders)` bounds every step; what a spent budget skipped is said in "notes"."""
    raw = scene_parts_of(loop.sensor)
    if raw is None:
        return None
    parts = CountedParts(raw, counter)
    cols = loop.pose_index
    steps = int(np.ceil(horizon / dt - 1e-9))
    out = {"names": list(parts.names), "options": options.to_json(), "notes": []}
    n_frames = len(frames.images)
    if not budget.allows(n_frames * (len(parts.removable) + 1)):
        out["notes"].append("the render budget ran out before the per-part attribution")
        return out
    rows, frame_labels = attribution(parts, frames.states[:, cols], frames.images, frames.states, frames.u_ref, error,
                                     maps)
    base = float(np.sum(error(frames.images, frames.states, frames.u_ref)))
    out["attribution"] = rows
    out["frames_error"] = base
    log(f"explain: {label}: {len(rows)} scene part(s) in view at the {n_frames} frames; removing "
        + (f"the {rows[0]['part']} cuts the error most ({rows[0]['removal_cut']:.3g} of {base:.3g})" if rows else "none"))

    def rollout(x: np.ndarray, removed: tuple[str, ...]) -> list[dict] | None:
        """One batched rollout from each row of x with `removed` left out of every frame; None when the
        budget cannot pay for every step of every row."""
        if not budget.allows(steps * len(x)):
            return None
        counter.removed = tuple(removed)
        try:
            ro = loop.rollout(x, horizon, dt, hold=True, live_only=len(x) > 1)
        finally:
            counter.removed = ()
        return [_outcome(ro, i) for i in range(len(x))]

    def run(removed: tuple[str, ...]) -> dict | None:
        got = rollout(x0, removed)
        return None if got is None else got[0]

    # the failing rollout's frames, labelled: the control parts' areas and the visibility
    fail_labels = None
    if budget.allows(len(failing_states) + steps):
        fail_labels = np.asarray(parts.segment(failing_states[:, cols]))
    areas = mean_areas(fail_labels, parts.names) if fail_labels is not None else None
    out["areas"] = areas
    cf = counterfactuals(rows, parts.removable, base, run, options, areas)
    if cf["budget"]:
        out["notes"].append("the render budget ran out during the counterfactual rollouts")
    out["counterfactual"] = cf

    # visibility: the failing loop's frames against the nearest succeeding loops'
    tries = neighbours[:options.neighbour_tries]
    safe_labels = None
    found: list[dict] = []
    names = loop.variant.system.states
    if fail_labels is not None and tries and budget.allows(steps * len(tries) + steps * options.neighbours):
        xn = np.array([[s[n] for n in names] for s in tries])
        ro = loop.rollout(xn, horizon, dt, hold=True)
        ok = np.flatnonzero(~ro.failed)[:options.neighbours]
        found = [tries[i] for i in ok]
        if len(ok):
            seen = ro.states[:steps][:, ok]  # [T, K, n]
            safe_labels = np.asarray(parts.segment(seen.reshape(-1, seen.shape[-1])[:, cols]))
    elif fail_labels is not None:
        out["notes"].append("no neighbours outside the tube tried (none given, or the render budget ran out)")
    if fail_labels is None:
        out["notes"].append("the render budget ran out before the visibility comparison")
    else:
        vis = visibility(parts.names, fail_labels, safe_labels)
        vis["neighbours_tried"] = len(tries)
        vis["neighbours"] = found
        out["visibility"] = vis
        if vis.get("part") is not None:
            from .visibility_proof import BUDGET, co_suspects, prove, prove_missing, prove_present  # builds on this

            # single-part removals from the failing start the scene-parts counterfactual already rolled out
            known = {t["part"]: t for t in cf["tried"] + cf["controls"]}
            xf = np.array([[s[n] for n in names] for s in found])

            def attempt(part: str, missing: bool) -> dict:
                suspects = co_suspects(vis, missing)
                if missing:
                    return prove_missing(part, found, lambda removed: rollout(xf, removed),
                                         mean_areas(safe_labels, parts.names), parts.removable, options.controls,
                                         options.area_ratio, suspects)
                return prove_present(part, run, known, areas, parts.removable, options.controls, options.area_ratio,
                                     suspects)

            prove(vis, attempt)
            if any(p["rule"] == BUDGET for p in vis["proofs"]):
                out["notes"].append("the render budget ran out during the rollouts that test the visibility")
    if region is not None:
        out["region"] = _region_in_parts(region, frame_labels, parts, run, cf)
    return out


def _region_in_parts(region, labels: np.ndarray, parts, run, cf: dict) -> dict:
    """The occlusion box's parts at the frames, and one rollout with its removable ones taken out
    together (a single part's outcome reused from the counterfactuals)."""
    rows = shown(labels, parts.names, region)
    removed = [r["part"] for r in rows if r["part"] in parts.removable]
    known = {(t["part"],): t for t in cf["tried"] + cf["controls"]}
    outcome = None
    if removed:
        outcome = known.get(tuple(removed))
        outcome = run(tuple(removed)) if outcome is None else {k: outcome[k] for k in ("failed", "failure_time_s")}
    return {"box": rect_json(region), "shows": rows, "removed": removed, "outcome": outcome}

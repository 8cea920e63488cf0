"""The visibility comparison (parts.visibility) proved or refuted by closed-loop rollouts with the part
removed from the scene, against control parts of similar image area (parts.controls_for).

Two directions, one rule:
- a part MISSING from the failing loop's view (the safe neighbours see it): removed from the scene in
  the rollouts of the succeeding neighbours the comparison found, it should turn their successes into
  failures; removing a control part instead should not;
- a part PRESENT in the failing loop's view (rare in the safe neighbours'): removed from the failing
  loop's scene, it should turn the failure into a success; removing a control part should not (the
  scene-parts counterfactual's rollouts of the same removals are reused, not made again).

The rule (`decide`): the finding is proved when removing the part flips a strict majority of the loops
tried (2 of 3 neighbours; the one failing loop) and at least one control part was tried and none
flips any loop. A control that flips even one loop means the loops are fragile to losing a part of that
size: the part is then not shown to be the cause. The part is tried first (when it flips no majority,
no control is rolled out), then the controls one by one, stopping at the first that flips a loop.

A control is a part the failing loop and its neighbours see alike. A part whose share of frames in view
differs as much as the finding's (`co_suspects`: also out of the failing view, or also seen mostly by it)
is another suspect of the same kind, not a control: removing it says nothing against the part.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

from .parts import VISIBILITY_GAP, controls_for, controls_text

PROVED, NO_EFFECT, NO_CONTROL, CONTROL, BUDGET, NOT_REMOVABLE = (
    "proved", "no effect", "no control", "control flips", "budget", "not removable")


def co_suspects(vis: Mapping, missing: bool, min_gap: float = VISIBILITY_GAP) -> tuple[str, ...]:
    """The parts whose in-view share differs between the failing and the safe frames by `min_gap` or more
    in the finding's direction (the safe ones see them more, for a missing part; less, for a present one)."""
    fail, safe = vis.get("failing") or {}, vis.get("safe") or {}
    sign = 1.0 if missing else -1.0
    return tuple(n for n in fail if n in safe and sign * (safe[n] - fail[n]) >= min_gap)


def decide(by_part: Sequence[bool], by_controls: Mapping[str, Sequence[bool]]) -> str:
    """The rule on outcomes given: `by_part` says for each loop tried whether removing the part flipped
    it (a safe neighbour failed, the failing loop succeeded); `by_controls` the same per control part.
    Returns PROVED, NO_EFFECT (no strict majority flipped), NO_CONTROL (none tried) or CONTROL."""
    if not by_part or 2 * sum(map(bool, by_part)) <= len(by_part):
        return NO_EFFECT
    if not by_controls:
        return NO_CONTROL
    if any(any(map(bool, flips)) for flips in by_controls.values()):
        return CONTROL
    return PROVED


def _suspects_said(part: str, suspects: Sequence[str], missing: bool) -> str:
    others = [n for n in suspects if n != part]
    if not others:
        return ""
    how = "out of the failing view too" if missing else "in the failing view and rarely the safe ones' too"
    return f" (not used as controls, being {how}: {', '.join(f'the {n}' for n in others)})"


def _try_controls(pool: Sequence[str], roll: Callable, flipped: Callable) -> tuple[dict, list, bool]:
    """Each control in turn, stopping at the first that flips a loop: `roll(part)` -> its outcome, or None
    when the budget is spent; `flipped(outcome)` -> per loop whether it flipped. Returns (flips by part,
    [(part, outcome)] in order, whether the budget ran out)."""
    flips: dict[str, list[bool]] = {}
    results = []
    for c in pool:
        res = roll(c)
        if res is None:
            return flips, results, True
        results.append((c, res))
        flips[c] = flipped(res)
        if any(flips[c]):
            break
    return flips, results, False


def _not_compared(lead: str, max_ratio: float, also: str) -> str:
    return (f"not proved: {lead}, but no other removable part in view is within {max_ratio:g}x its area to compare "
            f"with{also}")


def _ratio(area: Mapping[str, float], c: str, part: str) -> float:
    return area.get(c, 0.0) / max(area.get(part, 0.0), 1e-12)


def _controls_said(part: str, controls: list[str], area: Mapping[str, float], wanted: int, max_ratio: float,
                   does_not: str) -> str:
    lead, said = controls_text(part, controls, area, wanted, max_ratio)
    return f"removing {lead} {does_not} ({said})"


def prove_missing(part: str, neighbours: list[dict], run_many: Callable, area: Mapping[str, float], removable,
                  controls: int, max_ratio: float, suspects: Sequence[str] = ()) -> dict:
    """A part the failing loop does not see, tried on the succeeding `neighbours`: `run_many(removed)`
    -> one outcome dict per neighbour ({"failed", "failure_time_s"}), or None when the budget is spent;
    `area`: each part's mean image share over the neighbours' frames (the controls are matched by it)."""
    out = {"part": part, "missing": True, "neighbours": len(neighbours), "proved": False, "rule": None,
           "removed": None, "controls": []}
    k = len(neighbours)
    if part not in removable:
        return dict(out, rule=NOT_REMOVABLE, text=f"not proved: the {part} cannot be removed from the scene")
    got = run_many((part,))
    if got is None:
        return dict(out, rule=BUDGET, text=f"not proved: the render budget ran out before the {k} safe neighbours' "
                                           f"rollouts without the {part}")
    out["removed"] = got
    fails = [g["failed"] for g in got]
    lost = (f"with the {part} removed from the scene, {sum(fails)} of the {k} safe neighbours "
            f"{'fails' if sum(fails) == 1 else 'fail'}")
    if decide(fails, {}) == NO_EFFECT:
        return dict(out, rule=NO_EFFECT, text=f"not proved: {lost} (a majority must)")
    pool = controls_for(part, area, removable, controls, exclude=suspects, max_ratio=max_ratio)
    flips, results, spent = _try_controls(pool, lambda c: run_many((c,)), lambda res: [r["failed"] for r in res])
    out["controls"] = [{"part": c, "ratio": _ratio(area, c, part), "outcomes": res} for c, res in results]
    if spent:
        return dict(out, rule=BUDGET, text=f"not proved: {lost}, but the render budget ran out after "
                                           f"{len(flips)} of {len(pool)} control parts")
    rule = decide(fails, flips)
    out["rule"] = rule
    also = _suspects_said(part, suspects, True)
    if rule == NO_CONTROL:
        return dict(out, text=_not_compared(lost, max_ratio, also))
    if rule == CONTROL:
        c = out["controls"][-1]
        return dict(out, text=f"not proved: {lost}, but removing the {c['part']} (a control part, {c['ratio']:.2g}x "
                              f"its area) fails {sum(flips[c['part']])} of them too{also}")
    said = _controls_said(part, pool, area, controls, max_ratio, "fails none")
    return dict(out, proved=True, text=f"proved: {lost}; {said}{also}")


def prove_present(part: str, run: Callable, known: Mapping[str, dict], area: Mapping[str, float], removable,
                  controls: int, max_ratio: float, suspects: Sequence[str] = ()) -> dict:
    """A part the failing loop sees and its safe neighbours rarely do, removed from the failing loop's
    scene: `run(removed)` -> outcome dict or None when the budget is spent; `known`: outcomes of
    single-part removals already rolled out from the same start (by part), reused; `area`: each part's
    mean image share over the failing loop's frames."""
    out = {"part": part, "missing": False, "proved": False, "rule": None, "removed": None, "controls": [],
           "reused": 0}

    def outcome(p: str) -> dict | None:
        if p in known:
            out["reused"] += 1
            return known[p]
        return run((p,))

    if part not in removable:
        return dict(out, rule=NOT_REMOVABLE, text=f"not proved: the {part} cannot be removed from the scene")
    got = outcome(part)
    if got is None:
        return dict(out, rule=BUDGET,
                    text=f"not proved: the render budget ran out before the rollout without the {part}")
    out["removed"] = got
    if decide([not got["failed"]], {}) == NO_EFFECT:
        return dict(out, rule=NO_EFFECT, text=f"not proved: with the {part} removed from the scene the failing loop "
                                              "still fails")
    saved = f"removing the {part} from the scene turns the failure into a success"
    pool = controls_for(part, area, removable, controls, exclude=suspects, max_ratio=max_ratio)
    flips, results, spent = _try_controls(pool, outcome, lambda res: [not res["failed"]])
    out["controls"] = [dict(res, part=c, ratio=_ratio(area, c, part)) for c, res in results]
    if spent:
        return dict(out, rule=BUDGET, text=f"not proved: {saved}, but the render budget ran out after "
                                           f"{len(flips)} of {len(pool)} control parts")
    rule = decide([True], flips)
    out["rule"] = rule
    also = _suspects_said(part, suspects, False)
    if rule == NO_CONTROL:
        return dict(out, text=_not_compared(saved, max_ratio, also))
    if rule == CONTROL:
        c = out["controls"][-1]
        return dict(out, text=f"not proved: {saved}, but so does removing the {c['part']} (a control part, "
                              f"{c['ratio']:.2g}x its area){also}")
    said = _controls_said(part, pool, area, controls, max_ratio, "does not")
    return dict(out, proved=True, text=f"proved: {saved}; {said}{also}")


def prove(vis: dict, attempt: Callable[[str, bool], dict]) -> None:
    """Prove the comparison `vis` (parts.visibility's) in place: the part it names, then, where that is not
    proved, the part it names the other way (vis["other_part"]); `attempt(part, missing)` -> a proof dict.
    Sets vis["finding"] (the comparison alone), vis["proofs"], vis["proved"], vis["proved_part"] and the
    verdict: the finding, then what each rollout proved or why it did not."""
    vis["finding"] = vis["verdict"]
    vis["proofs"], vis["proved"], vis["proved_part"] = [], False, None
    if vis.get("part") is None:
        return
    order = [(vis["part"], bool(vis["missing"]))]
    if vis.get("other_part"):
        order.append((vis["other_part"], not vis["missing"]))
    for part, missing in order:
        p = attempt(part, missing)
        vis["proofs"].append(p)
        if p["proved"]:
            vis.update(proved=True, proved_part=part)
            break
        if p["rule"] == BUDGET:
            break
    vis["verdict"] = "; ".join([vis["finding"], *(p["text"] for p in vis["proofs"])])

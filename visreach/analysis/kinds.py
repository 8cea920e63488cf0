"""The kinds of explanation of one mode side by side, and the one chosen: besides occlusion and scene
parts (explanation.py, parts.py), training coverage (coverage.py) and conditions (conditions.py), run
here on the start the explanation confirmed, within what is left of its render and time budget.

The chosen verdict is the first kind that names a cause, in this order: those in the scene's own words
and proved by a rollout first: a scene part whose removal saves the loop (controls do not), a proved
visibility finding (the part the failing loop does not see, or sees and its safe neighbours do not:
visibility_proof.py, the part removed from the scene flips the loops, control parts of similar area do
not), the condition whose image blended in saves it (first of all for a mode where two variants differ);
then an image region whose masking saves it (a pixel box, proved but not in the scene's words); last the
training data the loop leaves (not proved by a rollout); else "none of the N kinds tried names a cause".
An unproved visibility finding stays in the kinds as evidence, its verdict saying why it is not proved.
"""

from __future__ import annotations

import numpy as np

from .conditions import condition_partner, explain_conditions, one_condition
from .coverage import explain_coverage
from .no_return import ReferenceTube
from .trajectories import open_loop

NONE = "none of the {n} kinds tried names a cause ({kinds})"


def add_kinds(out: dict, fs, datas: dict, loops: dict, options, log=print, label: str = "",
              neighbours: list[dict] = ()) -> None:
    """Run coverage and conditions for a confirmed explanation `out` (explain_state's) and record
    out["coverage"], out["conditions"], out["kinds"] (each kind tried, its verdict, whether it names
    a cause), out["chosen"] and out["chosen_kind"] (the verdict chosen and its kind); the renders and seconds they cost are added to out's."""
    from .explanation import Budget  # the explanation's own budget type (explanation imports this module)

    actual, reference = datas[fs.actual].variant, datas[fs.reference].variant
    for v in (actual, reference):
        if v.name not in loops:
            loops[v.name] = open_loop(v)
    loop_a, count_a = loops[actual.name]
    loop_r = loops[reference.name][0]
    x0 = np.array([[out["start"][s] for s in actual.system.states]])
    horizon, dt = actual.spec.analysis.horizon, options.dt
    partners = []
    if fs.kind == "difference":
        c = one_condition(actual, reference)
        partners = [(reference.name, c)] if c is not None else []
    else:
        partners = condition_partner(actual, {n: d.variant for n, d in datas.items() if n != reference.name})
    for n, _ in partners[:1]:
        if n not in loops:
            loops[n] = open_loop(datas[n].variant)
    # a state sensor (the ideal reference) renders nothing: its observations are not counted as renders
    # (a loop not used yet, whose kind is not known, is counted, as Loops.image_renders counts it)
    names = dict.fromkeys([actual.name, reference.name, *(n for n, _ in partners[:1])])
    counters = [loops[n][1] for n in names if loops[n][1].images is not False] or [count_a]
    budget = Budget(options.max_renders, max(options.max_seconds - out.get("seconds", 0.0), 0.0), counters,
                    out.get("renders", 0))
    seconds0 = out.get("seconds", 0.0)

    if partners:  # first: its verdict is proved by a rollout
        other, cond = partners[0]
        out["conditions"] = explain_conditions(loop_a, count_a, loops[other][0], other, cond, budget, x0, horizon, dt,
                                               log=log, label=label)
    # the succeeding neighbours the visibility found, where it ran: known to succeed, fewer rollouts
    known = ((out.get("parts") or {}).get("visibility") or {}).get("neighbours")
    if fs.kind == "vision":  # the reference is the ideal loop: its rollouts give the point of no return
        out["coverage"] = explain_coverage(loop_a, loop_r, budget, x0, horizon, dt, list(known or neighbours),
                                           fs.grid, log=log, label=label)
    elif fs.kind == "difference" and datas[reference.name].grid.names == fs.grid.names:
        # the reference is another camera variant: its tube gives the point of no return, as it gave the frames
        tube = ReferenceTube(datas[reference.name], f"the {reference.name} loop")
        out["coverage"] = explain_coverage(loop_a, loop_r, budget, x0, horizon, dt, list(known or neighbours),
                                           fs.grid, log=log, label=label, no_return=tube)
    out["renders"] = budget.spent()
    out["seconds"] = round(seconds0 + budget.elapsed(), 2)
    out["kinds"] = kinds_of(out, fs.kind)
    out["chosen"] = choose(out["kinds"], fs.kind)
    out["chosen_kind"] = chosen_kind(out["kinds"], fs.kind)


def kinds_of(out: dict, set_kind: str) -> list[dict]:
    """Each kind of explanation tried on the mode: its verdict and whether it names a cause."""
    rows = []
    parts = out.get("parts")
    if parts is not None:
        cf = parts.get("counterfactual") or {}
        vis = parts.get("visibility") or {}
        rows.append({"kind": "scene parts", "verdict": cf.get("verdict"), "names_cause": bool(cf.get("caused"))})
        rows.append({"kind": "visibility", "verdict": vis.get("verdict"), "names_cause": bool(vis.get("proved"))})
    rows.append({"kind": "occlusion", "verdict": out.get("verdict"), "names_cause": bool(out.get("caused"))})
    cov = out.get("coverage")
    if cov is not None:
        rows.append({"kind": "training coverage", "verdict": cov.get("verdict"), "names_cause": bool(cov.get("outside")),
                     "notes": cov.get("notes", [])})
    cond = out.get("conditions")
    if cond is not None:
        rows.append({"kind": "conditions", "verdict": cond.get("verdict"), "names_cause": bool(cond.get("caused")),
                     "notes": cond.get("notes", [])})
    return rows


ORDER = {"vision": ("scene parts", "visibility", "conditions", "occlusion", "training coverage"),
         "difference": ("conditions", "scene parts", "visibility", "occlusion", "training coverage")}


def chosen_kind(kinds: list[dict], set_kind: str) -> str | None:
    """The kind whose verdict is chosen: the first in ORDER that names a cause; None where none does."""
    by = {k["kind"]: k for k in kinds}
    for name in ORDER.get(set_kind, ORDER["vision"]):
        k = by.get(name)
        if k is not None and k["names_cause"] and k["verdict"]:
            return name
    return None


def choose(kinds: list[dict], set_kind: str) -> str:
    name = chosen_kind(kinds, set_kind)
    if name is not None:
        return next(k["verdict"] for k in kinds if k["kind"] == name)
    return NONE.format(n=len(kinds), kinds=", ".join(k["kind"] for k in kinds))

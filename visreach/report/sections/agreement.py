"""How often the tube agrees with rollouts of the real sensor and policy (analysis/agreement.py)."""

from __future__ import annotations

from ...analysis.agreement import MARGIN
from .. import html as H
from ..model import SectionBuilder, Sketchbook


def build(ctx) -> list:
    if not ctx.agreement:
        return []
    book = Sketchbook(ctx.log)
    rows, parts, wrong = [], [], []
    for name, a in ctx.agreement.items():
        if a.skipped:
            rows.append([name, 0, "-", "-", "-", H.Raw(f"<i>{H.esc(a.skipped)}</i>")])
            continue
        rows.append([name, a.states, f"{a.agree_inside} of {a.inside}", f"{a.agree_outside} of {a.outside}",
                     f"{a.rate:.0%}", f"seed {a.seed}"])
        wrong += [[name, H.state_text(w["state"], ctx.grid), "in the tube" if w["in_tube"] else "outside the tube",
                   w["rollout"]] for w in a.disagreements]
    parts.append(f"<p>The tube is computed from a field sampled at grid nodes and interpolated, so it approximates the "
                 f"closed loop. Here the tool measured it: from a seeded sample of grid states, each more than "
                 f"{MARGIN:g} cell from the tube's boundary and outside the failure (or goal, obstacle) set, one "
                 "rollout each with the real sensor and policy, with the control held per 0.1 s camera frame. The "
                 "tube agrees where the rollout fails exactly when the state is in the tube. Set the sample with "
                 "<code>report.agreement: {states: N, seed: S}</code>.</p>")
    parts.append(H.table(["variant", "states", "in the tube: rollout fails", "outside: rollout stays safe",
                          "agreement", "sample"], rows, (1,)))
    if wrong:
        parts.append("<h3>Where they disagree</h3>")
        parts.append(H.table(["variant", "start state", "tube says", "rollout"], wrong))
    json = {"agreement": {n: a.to_json() for n, a in ctx.agreement.items()}}
    return [book.section("agreement", "Agreement of the tube with real-sensor rollouts", "".join(parts), json)]


BUILDER = SectionBuilder("agreement", "Agreement of the tube with real-sensor rollouts", build, {"agreement": {}})

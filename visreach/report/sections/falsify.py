"""The falsification baseline (`visreach falsify` into the run folder): random rollouts against the tube."""

from __future__ import annotations

import json

from .. import html as H
from .. import plots
from ..model import SectionBuilder, Sketchbook

HEADING = "Random forward simulation (falsification baseline)"


def build(ctx) -> list:
    ffile = ctx.out / "falsify.json"
    if not ffile.exists():
        return []
    try:
        fj = json.loads(ffile.read_text())
    except ValueError:
        return []
    if not fj:
        return []
    book = Sketchbook(ctx.log)
    summary = {k: v for k, v in fj.items() if k != "records"}
    figure = ""
    if fj.get("records"):
        figure, _ = book.draw("falsify", "falsification curve", "Failing rollouts found against renders spent.",
                              plots.falsify_curve, fj["records"], fj.get("modes_found", {}),
                              f"random forward simulation ({fj['variant']}): {fj['budget']} rollouts")
        summary["figure"] = book.path("falsify")
    return [book.section("falsify", HEADING, _html(summary, figure), {"falsify": summary})]


def _html(fj: dict, figure: str) -> str:
    parts = [f"<p>{fj['budget']} random rollouts of the {H.esc(fj['variant'])} closed loop (real sensor and policy, "
             f"seed {fj['seed']}): <b>{fj['failures']}</b> failed; {fj['renders']} renders, "
             f"{fj['seconds_per_trajectory']:.3g} s per trajectory. Simulating from every one of the "
             f"{fj['grid_cells']:,} grid states would take about <b>{H.esc(fj['grid_estimate_text'])}</b> "
             f"({fj['grid_estimate_renders']:,} renders)"
             + (f"; the verify run took {fj['verify_seconds']:.0f} s for this variant (sampling and solve)"
                if fj.get("verify_seconds") else "") + ".</p>"]
    found = fj.get("modes_found") or {}
    if found:
        rows = []
        for key, hit in found.items():
            rows.append([key, hit["cells"], "yes" if hit["found"] else "no",
                         hit["found_after_rollouts"] if hit["found"] else "-",
                         hit["found_after_renders"] if hit["found"] else "-", hit["rollouts_started_inside"]])
        parts.append(H.table(["failure mode (from the tube)", "cells", "found by random search", "after rollouts",
                              "after renders", "rollouts started inside"], rows, (1, 3, 4, 5)))
    parts.append(figure)
    return "".join(parts)


BUILDER = SectionBuilder("falsify", HEADING, build, {"falsify": None})

"""The verdicts that `visreach explain` stored in the run folder, one per vision-induced mode
(report/attribution.py renders them)."""

from __future__ import annotations

from ..model import Section, SectionBuilder

HEADING = "Why each mode fails (visreach explain)"


def build(ctx) -> list:
    from ..attribution import explanation_section

    spec_file = str(ctx.loaded.file) if ctx.loaded is not None and ctx.loaded.file else None
    got = explanation_section(ctx.out, {"failure_sets": [fs.to_json() for fs in ctx.sets]}, spec_file)
    if got is None:
        return []
    rows, html = got
    return [Section("explain", HEADING, html, {"explanations": rows})]


BUILDER = SectionBuilder("explain", HEADING, build, {"explanations": None})

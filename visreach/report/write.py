"""DIR/report.html (self-contained), DIR/report.json (every number the page shows) and the figures
as PNGs under DIR/report/. Called by `verify` at the end of a run, and by `visreach report`.

The report is built in three steps: the analysis (context.build_context), then the report model
(model.Report: one or more sections from each builder in SECTIONS, in page order), then the files,
rendered from the model alone. A builder that raises, or a figure that cannot be drawn, leaves a note
in the page and a line in the log; the other sections are still written.

Adding a section (e.g. a per-mode explanation) needs no change here: write a module with

    def build(ctx: ReportContext) -> list[Section]:
        book = Sketchbook(ctx.log)
        html, _ = book.draw("explain_M1", "alt text", "caption", some_plot_function, ...)
        return [book.section("explain", "Why each mode fails", html, {"explanations": [...]})]

    BUILDER = SectionBuilder("explain", "Why each mode fails", build, {"explanations": []})

and list it in SECTIONS (as sections/explain.py is) or, from outside the package, register it with
`add_section(BUILDER, after="failure_sets")`. `ctx` holds the spec, every
variant's data, the failure sets with their modes, confirmations and rollouts; the keys of the
section's JSON become top-level keys of report.json (lists from several sections are joined).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from .. import __version__
from ..analysis.data import VariantData, from_h5, with_kept
from . import html as H
from .context import ReportContext, build_context
from .files import atomic_write, plain
from .model import Report, Section, SectionBuilder, failed_section
from .sections import agreement, certificate, explain, failure_sets, falsify, hypotheses, monitor, slices, summary
from .sections import monitor_sweep

REPORT_VERSION = 1

SECTIONS: list[SectionBuilder] = [summary.BUILDER, slices.BUILDER, failure_sets.BUILDER, explain.BUILDER,
                                  hypotheses.BUILDER,
                                  agreement.BUILDER, certificate.BUILDER, monitor.BUILDER, monitor_sweep.BUILDER,
                                  falsify.BUILDER]


def add_section(builder: SectionBuilder, after: str | None = None) -> None:
    """Put a section builder into every report, after the builder named `after` (default: last);
    adding one under a name already present replaces it."""
    names = [b.name for b in SECTIONS]
    if builder.name in names:
        SECTIONS[names.index(builder.name)] = builder
        return
    SECTIONS.insert(names.index(after) + 1 if after in names else len(SECTIONS), builder)


def write_report(loaded, results: list, out: Path, log=print, simulate: bool = True, executor=None) -> Report:
    """The report of a finished `verify` (its VariantResults, and the variants of the run it kept)."""
    return write_report_from(loaded, with_kept(loaded, results, Path(out)), Path(out), log=log, simulate=simulate,
                             executor=executor)


def write_report_from_run(loaded, run: Path, log=print, simulate: bool = True, executor=None) -> Report:
    return write_report_from(loaded, from_h5(Path(run), loaded), Path(run), log=log, simulate=simulate,
                             executor=executor)


def write_report_from(loaded, datas: dict[str, VariantData], out: Path, log=print, simulate: bool = True,
                      reporter=None, sections: list[SectionBuilder] | None = None, executor=None) -> Report:
    """`executor` (a `RayExecutor`): where the rollouts that can run on a cluster run (context.build_context)."""
    t_start = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    ctx = build_context(loaded, datas, out, log=log, simulate=simulate, reporter=reporter, executor=executor)
    if simulate:
        _test_hypotheses(loaded, datas, out, log, executor)
    report = build_report(ctx, SECTIONS if sections is None else sections, t_start)
    figdir = out / "report"
    figdir.mkdir(exist_ok=True)
    for f in report.figures:
        atomic_write(figdir / f"{f.name}.png", f.png)
    atomic_write(out / "report.json", json.dumps(plain(to_json(report)), indent=2) + "\n")
    atomic_write(out / "report.html", to_html(report))
    problems = f", {len(report.problems)} parts not shown" if report.problems else ""
    log(f"report: {out / 'report.html'} ({len(report.figures)} figures, {report.renders} renders, "
        f"{report.seconds:.1f} s{problems})")
    return report


def _test_hypotheses(loaded, datas, out: Path, log, executor=None) -> None:
    """The spec's hypotheses, tested (or their stored answers kept) before the sections read them;
    on `executor`'s workers when it runs jobs, a hypothesis a task."""
    from ..analysis.hypotheses import entries, run_hypotheses

    if not entries(loaded):
        return
    try:
        run_hypotheses(loaded, datas, out, log=log, executor=executor)
    except Exception as exc:  # the section then says which entries have no answer; the rest is written
        log(f"report: testing the hypotheses failed ({type(exc).__name__}: {exc}); the rest of the report is written")


def build_report(ctx: ReportContext, builders: list[SectionBuilder], t_start: float | None = None) -> Report:
    built: list[Section] = []
    for b in builders:
        try:
            built.extend(b.build(ctx))
        except Exception as exc:  # one section's failure must not take the report down
            built.append(failed_section(b, exc, ctx.log))
    loaded = ctx.loaded
    meta = {"report_version": REPORT_VERSION, "visreach_version": __version__, "spec": ctx.name,
            "spec_file": str(loaded.file) if loaded is not None and loaded.file else None,
            "overrides": list(loaded.overrides) if loaded is not None else [], "reference": ctx.reference}
    seconds = round(time.perf_counter() - t_start, 2) if t_start is not None else 0.0
    return Report(meta, ctx.notes, tuple(built), ctx.renders, seconds)


def to_json(report: Report) -> dict:
    out = dict(report.meta) | {"notes": list(report.notes)}
    for b in SECTIONS:
        out.update({k: _copy(v) for k, v in b.json_defaults.items()})
    filled = set()  # keys a section has set: a later section's list is joined to it, not put in its place
    for s in report.sections:
        for k, v in s.json.items():
            out[k] = out[k] + list(v) if k in filled and isinstance(out[k], list) and isinstance(v, list) else _copy(v)
            filled.add(k)
    out["problems"] = [p.to_json() for p in report.problems]
    out["renders_for_report"] = report.renders
    out["report_seconds"] = report.seconds
    return out


def _copy(v):
    return list(v) if isinstance(v, list) else dict(v) if isinstance(v, dict) else v


def to_html(report: Report) -> str:
    m = report.meta
    subtitle = (f"visreach {m['visreach_version']} failure report; spec {m['spec_file'] or m['spec']}"
                + (f"; overrides {' '.join(m['overrides'])}" if m["overrides"] else ""))
    sections = [(s.anchor, s.heading, s.html) for s in report.sections]
    footer = f"<p>Report built in {report.seconds:.1f} s with {report.renders} renders.</p>"
    if sections:
        sections[0] = (sections[0][0], sections[0][1], sections[0][2] + footer)
    return H.page(f"{m['spec']}: closed-loop failures", subtitle, sections, data=None)

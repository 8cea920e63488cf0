"""Everything the report's sections read, computed once before any of them is built: the failure
sets and their modes, the confirming rollouts, the image grouping and the tube's agreement.

Each step that simulates or renders is isolated: when one fails, the report says so in a note and
goes on with what it has.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

from ..analysis.agreement import Agreement, measure, measure_on
from ..analysis.confirm import confirm_modes
from ..analysis.crash_sites import crash_sites
from ..analysis.data import VariantData, reference_of
from ..analysis.failures import FailureSet, Loops, failure_sets, find_modes, image_grouping
from ..analysis.trajectories import topdown_axes
from ..core.progress import Reporter
from . import plots
from .model import describe


@dataclass(frozen=True)
class ReportContext:
    loaded: Any  # the LoadedSpec, or None when only a results file is known
    datas: Mapping[str, VariantData]
    out: Path
    name: str  # the spec's name
    reference: str | None  # None when the spec names no reference variant
    sets: tuple[FailureSet, ...]
    slices: tuple  # ((x, y), {state: value}) per plane
    pairs: tuple  # planes for the mode projections
    styles: Mapping[str, dict]
    agreement: Mapping[str, Agreement]
    notes: tuple[str, ...]
    renders: int
    log: Callable[[str], None]
    explained: Mapping | None = None  # verify's explanations (analysis/verify_explain.py), when the spec asks

    @property
    def first(self) -> VariantData:
        return next(iter(self.datas.values()))

    @property
    def grid(self):
        return self.first.grid


def default_slices(grid) -> list:
    """The first and last states as axes, the others at their 1/4, 1/2, 3/4 nodes; none for a
    one-state system (no plane: its tube is drawn along its one axis where a report draws it)."""
    if grid.ndim < 2:
        return []
    axes = (grid.names[0], grid.names[-1]) if grid.ndim > 2 else grid.names[:2]
    rest = [a for a in grid.axes if a.name not in axes]
    if not rest:
        return [(tuple(axes), {})]
    out = []
    for q in (0.25, 0.5, 0.75):
        out.append((tuple(axes), {a.name: float(a.nodes[int(round(q * (a.points - 1)))]) for a in rest}))
    return out


def _slices(loaded, grid) -> list:
    spec = loaded.base.spec if loaded is not None else None
    if spec is not None and spec.report.slices:
        return [(tuple(s.axes), dict(s.at)) for s in spec.report.slices]
    return default_slices(grid)


def _pairs(grid, slices, variant) -> list[tuple[str, str]]:
    pairs = []
    for axes, _ in slices:
        if tuple(axes) not in pairs:
            pairs.append(tuple(axes))
    if grid.ndim < 2:
        return []  # one state: no plane to project on
    td = topdown_axes(variant, grid)
    if td not in pairs and grid.ndim > 2:
        pairs.append(td)
    return pairs[:3]


def _agreement_settings(loaded) -> tuple[int, int]:
    spec = loaded.base.spec if loaded is not None else None
    a = getattr(getattr(spec, "report", None), "agreement", None)
    return (a.states, a.seed) if a is not None else (0, 0)


def _explain_budget(loaded):
    spec = loaded.base.spec if loaded is not None else None
    return getattr(getattr(getattr(spec, "report", None), "explain", None), "budget", None)


def build_context(loaded, datas: dict[str, VariantData], out: Path, log=print, simulate: bool = True,
                  reporter=None, executor=None) -> ReportContext:
    """`executor`: one that runs jobs (a `RayExecutor`) takes the confirmation's and the agreement's
    rollouts, the same batches as here, and verify's explanations, a mode a task; the crash sites and
    the image grouping run in this process."""
    reference = reference_of(loaded)
    notes: list[str] = []
    sets = _failure_sets(datas, reference, notes, log)
    can_sim = simulate and all(d.variant is not None for d in datas.values())
    if simulate and not can_sim:
        notes.append("Trajectories and images need the spec (run `visreach report SPEC --run DIR`).")
    n_agree, seed = _agreement_settings(loaded) if can_sim else (0, 0)
    agreement: dict[str, Agreement] = {}
    budget = _explain_budget(loaded) if can_sim else None
    explained = None
    remote = 0  # observations made on the executor's workers
    loops = Loops(datas)
    reporter = reporter or Reporter(enabled=sys.stderr.isatty())
    try:
        if can_sim:
            with_modes = [fs for fs in sets if fs.modes]
            users = {v for fs in with_modes for v in (fs.actual, fs.reference)}
            total = len(users) + len(with_modes) + (len(datas) if n_agree else 0)
            with reporter.task("report: trajectories and images", total=total, unit="steps") as advance:
                remote += _isolated(notes, log, "the rollouts from the failure modes", confirm_modes, with_modes, datas,
                                    loops, log=log, advance=advance, executor=executor) or 0
                _isolated(notes, log, "the crash sites of the failure modes", crash_sites, with_modes, datas, loops,
                          log=log)
                for fs in with_modes:
                    log(f"report: grouping the images of {fs.key} ({fs.cells} cells)")
                    _isolated(notes, log, f"the image grouping of {fs.key}", image_grouping, fs, datas[fs.actual], loops)
                    advance(1)
                if n_agree and hasattr(executor, "map"):  # each variant's sample one task on the cluster
                    log(f"report: agreement of the {', '.join(datas)} tube(s) with {n_agree} real-sensor rollouts "
                        f"each (seed {seed}){executor.where}")
                    got = _isolated(notes, log, "the agreement of the tubes", measure_on, datas, n_agree, seed, executor)
                    if got is not None:
                        agreement, made = got
                        remote += made
                    advance(len(datas))
                for name, d in datas.items() if n_agree and not hasattr(executor, "map") else ():
                    log(f"report: agreement of the {name} tube with {n_agree} real-sensor rollouts (seed {seed})")
                    got = _isolated(notes, log, f"the agreement of the {name} tube", measure, d, loops.get(name),
                                    n_agree, seed)
                    if got is not None:
                        agreement[name] = got
                    advance(1)
            if budget is not None:
                from ..analysis.verify_explain import explain_findings

                explained = _isolated(notes, log, "verify's explanations of the failure modes", explain_findings,
                                      sets, datas, loops, budget, Path(out) / "explain", log=log,
                                      executor=executor)
                if explained is not None and hasattr(executor, "map"):  # its image renders, made on the workers
                    remote += explained.get("renders", 0)
    finally:
        renders = loops.renders() + remote
        loops.close()
    slices = _slices(loaded, datas[next(iter(datas))].grid)
    first = next(iter(datas.values()))
    return ReportContext(
        loaded=loaded, datas=dict(datas), out=Path(out), name=loaded.name if loaded is not None else Path(out).name,
        reference=reference, sets=tuple(sets), slices=tuple(slices), pairs=tuple(_pairs(first.grid, slices, first.variant)),
        styles=plots.variant_styles(list(datas), reference), agreement=agreement, notes=tuple(notes), renders=renders,
        log=log, explained=explained)


def _isolated(notes: list, say, what: str, fn, *args, **kwargs):
    try:
        return fn(*args, **kwargs)
    except Exception as exc:  # one failing step must not cost the rest of the report
        notes.append(f"Not shown: {what} ({describe(exc)}).")
        say(f"report: {what} failed ({describe(exc)}); the rest of the report is written")
        return None


def _failure_sets(datas, reference, notes: list, log) -> list[FailureSet]:
    found = _isolated(notes, log, "the failure sets", failure_sets, datas, reference)
    if found is None:
        return []
    sets, more = found
    notes.extend(more)
    for note in more:  # e.g. that there is no reference variant: the log says it too
        log(f"report: {note}")
    kept = []
    for fs in sets:
        if _isolated(notes, log, f"the modes of {fs.key}", find_modes, fs) is None and fs.labels is None:
            continue
        kept.append(fs)
    return kept

"""DIR/report.html (self-contained), DIR/report.json (every number the page shows) and the figures
as PNGs under DIR/report/. Called by `verify` at the end of a run, and by `visreach report`."""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from .. import __version__
from .figures import axis_label
from ..core.progress import Reporter
from . import html as H
from . import plots
from ..analysis.failures import Loops, failure_sets, find_modes, image_grouping, simulate_representatives
from ..analysis.data import IDEAL, VariantData, estimate_map, from_h5, from_results
from ..analysis.trajectories import topdown_axes

REPORT_VERSION = 1


def write_report(loaded, results: list, out: Path, log=print, simulate: bool = True) -> dict:
    """The report of a finished `verify` (its VariantResults)."""
    return write_report_from(loaded, from_results(results), Path(out), log=log, simulate=simulate)


def write_report_from_run(loaded, run: Path, log=print, simulate: bool = True) -> dict:
    return write_report_from(loaded, from_h5(Path(run), loaded), Path(run), log=log, simulate=simulate)


def _atomic_write(path: Path, data: bytes | str) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    if isinstance(data, str):
        tmp.write_text(data, encoding="utf-8")
    else:
        tmp.write_bytes(data)
    tmp.replace(path)


def _slices(loaded, grid):
    spec = loaded.base.spec if loaded is not None else None
    if spec is not None and spec.report.slices:
        return [(tuple(s.axes), dict(s.at)) for s in spec.report.slices]
    return default_slices(grid)


def default_slices(grid) -> list:
    """The first and last states as axes, the others at their 1/4, 1/2, 3/4 nodes."""
    axes = (grid.names[0], grid.names[-1]) if grid.ndim > 2 else grid.names[:2]
    rest = [a for a in grid.axes if a.name not in axes]
    if not rest:
        return [(tuple(axes), {})]
    out = []
    for q in (0.25, 0.5, 0.75):
        out.append((tuple(axes), {a.name: float(a.nodes[int(round(q * (a.points - 1)))]) for a in rest}))
    return out


def _slice_name(axes, at) -> str:
    return f"{axes[0]}-{axes[1]}" + "".join(f"_{n}{v:g}" for n, v in at.items())


def write_report_from(loaded, datas: dict[str, VariantData], out: Path, log=print, simulate: bool = True,
                      reporter=None) -> dict:
    t_start = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    figdir = out / "report"
    figdir.mkdir(exist_ok=True)
    names = list(datas)
    first = datas[names[0]]
    grid = first.grid
    styles = plots.variant_styles(names)
    figures: dict[str, bytes] = {}

    def fig(name: str, data: bytes | None) -> bytes | None:
        if data is not None:
            figures[name] = data
        return data

    sets, notes = failure_sets(datas)
    for fs in sets:
        find_modes(fs)
    loops = Loops(datas)
    can_sim = simulate and all(d.variant is not None for d in datas.values())
    if simulate and not can_sim:
        notes.append("Trajectories and images need the spec (run `visreach report SPEC --run DIR`).")
    reporter = reporter or Reporter(enabled=sys.stderr.isatty())
    try:
        if can_sim:
            with_modes = [fs for fs in sets if fs.modes]
            users = {v for fs in with_modes for v in (fs.actual, fs.reference)}
            with reporter.task("report: trajectories and images", total=len(users) + len(with_modes),
                               unit="steps") as advance:
                simulate_representatives(with_modes, datas, loops, log=log, advance=advance)
                for fs in with_modes:
                    log(f"report: grouping the images of {fs.key} ({fs.cells} cells)")
                    image_grouping(fs, datas[fs.actual], loops)
                    advance(1)
    finally:
        renders = loops.renders()
        loops.close()

    report = {"report_version": REPORT_VERSION, "visreach_version": __version__, "spec": _spec_name(loaded, out),
              "spec_file": str(loaded.file) if loaded is not None and loaded.file else None,
              "overrides": list(loaded.overrides) if loaded is not None else [], "notes": notes,
              "variants": {}, "slices": [], "error_maps": [], "failure_sets": [], "falsify": None}
    for n, d in datas.items():
        report["variants"][n] = {
            "plugins": d.plugins, "analysis": d.mode, "horizon": d.horizon, "solver": d.solver, "timings_s": d.timings,
            "grid": {a.name: {"range": [a.lo, a.hi], "points": a.points, "periodic": a.periodic, "unit": a.unit,
                              "label": a.label} for a in d.grid.axes},
            "sample_grid": {a.name: a.points for a in d.sample_grid.axes},
            "tube_cells": int(d.tube.sum()), "tube_volume_fraction": d.volume_fraction,
            "estimates": estimate_map(d),
        }

    # ---- tube slices with mode representatives near each plane
    slices = _slices(loaded, grid)
    vision_sets = [fs for fs in sets if fs.kind == "vision"]
    for axes, at in slices:
        markers = []
        for fs in vision_sets or sets:
            for m in fs.modes:
                if _near_plane(grid, m.representative, axes, at):
                    markers.append((m.representative, f"{fs.actual} M{m.id}", styles[fs.actual]["colour"]))
        name = f"slice_{_slice_name(axes, at)}"
        fig(name, plots.tube_slice(datas, axes, at, f"{report['spec']}: failing states, every variant", markers, styles))
        report["slices"].append({"axes": list(axes), "at": at, "figure": f"report/{name}.png",
                                 "tube_cells_on_plane": {n: int(_plane(d, axes, at).sum()) for n, d in datas.items()}})
        for n, d in datas.items():
            est = estimate_map(d)
            if not est:
                continue
            ename = f"error_{n}_{_slice_name(axes, at)}"
            data_png, stats = plots.error_maps(d, est, axes, at, f"{n}: estimation error")
            fig(ename, data_png)
            report["error_maps"].append({"variant": n, "axes": list(axes), "at": at, "figure": f"report/{ename}.png",
                                         "errors": stats})

    # ---- failure sets: modes, trajectories, images
    pairs = _pairs(grid, slices, first.variant)
    for fs in sets:
        j = fs.to_json()
        tag = fs.key.replace(":", "_")
        if fs.modes:
            mname = f"modes_{tag}"
            level, level_name = first.failure_level()
            fig(mname, plots.mode_projections(fs.grid, fs.labels, fs.modes, pairs, fs.title, level, level_name))
            j["figure"] = f"report/{mname}.png"
            td = topdown_axes(datas[fs.actual].variant, fs.grid)
            for m, mj in zip(fs.modes, j["modes"]):
                trajs = fs.trajectories.get(m.id, {})
                if not trajs:
                    continue
                lines = []
                trajs = dict(sorted(trajs.items(), key=lambda kv: kv[0] != fs.actual))
                for v, t in trajs.items():
                    lines.append((v, t, styles[v]["colour"], "-" if v == fs.actual else "--"))
                tname = f"traj_{tag}_M{m.id}"
                title = (f"{fs.actual} M{m.id}: from {H.state_text(m.representative, fs.grid)}\n"
                         f"{td[0]} across, {td[1]} along; shaded: the mode's states")
                fig(tname, plots.topdown(fs.grid, td, lines, title, level, fs.labels == m.id,
                                         f"M{m.id} states (projection)", level_name,
                                         goal=first.target if first.mode == "brat" else None))
                mj["trajectory_figure"] = f"report/{tname}.png"
                for v, t in trajs.items():
                    if t.frames:
                        sname = f"frames_{tag}_M{m.id}_{v}"
                        outcome = f"fails at t={t.failure_time:.1f} s" if t.failed else "stays safe"
                        fig(sname, plots.image_strip(t.frames, f"{v} camera along the trajectory from M{m.id} ({outcome})"))
                        mj["trajectories"][v]["frames_figure"] = f"report/{sname}.png"
                        mj["trajectories"][v]["frame_times_s"] = [round(ft, 3) for ft, _ in t.frames]
        if fs.images and "_scores" in fs.images:
            cname = f"images_{tag}"
            fig(cname, plots.cluster_scatter(fs.images["_scores"], fs.images["_labels"], fs.images["_regions"],
                                             f"{fs.actual}: images at {fs.images['samples']} sampled states",
                                             fs.images["_medoids"]))
            j["image_grouping"]["figure"] = f"report/{cname}.png"
        report["failure_sets"].append(j)

    # ---- the falsification baseline, when one has been run into this folder
    ffile = out / "falsify.json"
    if ffile.exists():
        try:
            report["falsify"] = json.loads(ffile.read_text())
        except ValueError:
            report["falsify"] = None
    if report["falsify"] and report["falsify"].get("records"):
        fj = report["falsify"]
        fig("falsify", plots.falsify_curve(fj["records"], fj.get("modes_found", {}),
                                           f"random forward simulation ({fj['variant']}): {fj['budget']} rollouts"))
        report["falsify"] = {k: v for k, v in fj.items() if k != "records"}
        report["falsify"]["figure"] = "report/falsify.png"

    from .attribution import explanation_section  # the verdicts `visreach explain` stored in this folder

    report["explanations"], report["_explanations_html"] = explanation_section(out, report, report["spec_file"]) or (None, "")
    report["renders_for_report"] = renders
    report["report_seconds"] = round(time.perf_counter() - t_start, 2)
    for name, data in figures.items():
        _atomic_write(figdir / f"{name}.png", data)
    _atomic_write(out / "report.json", json.dumps(_plain(report), indent=2) + "\n")
    _atomic_write(out / "report.html", render_html(report, datas, figures, sets))
    log(f"report: {out / 'report.html'} ({len(figures)} figures, {renders} renders, "
        f"{report['report_seconds']:.1f} s)")
    return report


def _spec_name(loaded, out: Path) -> str:
    return loaded.name if loaded is not None else out.name


def _plane(d: VariantData, axes, at) -> np.ndarray:
    from .figures import slice_of

    return slice_of(d.tube, d.grid, axes, at)


def _near_plane(grid, state: dict, axes, at) -> bool:
    for a in grid.axes:
        if a.name in axes:
            continue
        v = at.get(a.name, (a.lo + a.hi) / 2)
        if abs(state[a.name] - v) > 1.01 * a.spacing:
            return False
    return True


def _pairs(grid, slices, variant) -> list[tuple[str, str]]:
    pairs = []
    for axes, _ in slices:
        if tuple(axes) not in pairs:
            pairs.append(tuple(axes))
    td = topdown_axes(variant, grid)
    if td not in pairs and grid.ndim > 2:
        pairs.append(td)
    return pairs[:3]


def _plain(x):
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items() if not str(k).startswith("_")}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating,)):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, float):
        return x if np.isfinite(x) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    return x


# ------------------------------------------------------------------------------------------ HTML

def render_html(report: dict, datas: dict, figures: dict, sets) -> str:
    grid = next(iter(datas.values())).grid
    sections = [("summary", "Summary", _summary_html(report, datas))]
    body = []
    for s in report["slices"]:
        name = s["figure"].split("/")[-1][:-4]
        drawn = plots._nodes_at(grid, s["axes"], s["at"])
        at = H.state_text(s["at"], grid) if s["at"] else "the middle of the other states"
        if drawn and drawn != s["at"]:
            at += f" (nearest grid node: {H.state_text(drawn, grid)})"
        body.append(H.img(figures[name], f"tube slice {name}",
                          f"Failing states on the {s['axes'][0]}-{s['axes'][1]} plane at {at}. Grey fill: ideal "
                          "tube (when present); coloured hatch and outline: each other variant; light grey: the "
                          "failure set itself; stars: representatives of vision-induced failure modes near this plane."))
        for e in report["error_maps"]:
            if e["axes"] == s["axes"] and e["at"] == s["at"]:
                ename = e["figure"].split("/")[-1][:-4]
                errs = "; ".join(f"{k}: mean {v['mean_abs_error']:.3g}, max {v['max_abs_error']:.3g}"
                                 for k, v in e["errors"].items())
                body.append(H.img(figures[ename], f"estimation error {ename}",
                                  f"{e['variant']}: |estimate - true state| on this plane ({errs}); the line is "
                                  f"the {e['variant']} tube boundary."))
    if not report["error_maps"]:
        body.append('<p class="note">No estimation-error maps: no policy reports a diagnostic that estimates a '
                    'state (name a diagnostic like the state, or declare <code>state_estimates = {"diagnostic": "state"}</code> '
                    'on the policy class).</p>')
    sections.append(("slices", "Tube slices and estimation error", "".join(body)))

    for fs, j in zip(sets, report["failure_sets"]):
        sections.append((j["key"].replace(":", "-"), _set_heading(j), _set_html(fs, j, figures, grid)))
    if report.get("_explanations_html"):
        sections.append(("explain", "Why each mode fails (visreach explain)", report["_explanations_html"]))
    if report["falsify"]:
        sections.append(("falsify", "Random forward simulation (falsification baseline)",
                         _falsify_html(report["falsify"], figures)))
    subtitle = (f"visreach {report['visreach_version']} failure report; spec {report['spec_file'] or report['spec']}"
                + (f"; overrides {' '.join(report['overrides'])}" if report["overrides"] else ""))
    return H.page(f"{report['spec']}: closed-loop failures", subtitle, sections, data=None)


def _set_heading(j: dict) -> str:
    if j["kind"] == "vision":
        return f"Vision-induced failures: {j['in_tube_of']}"
    return f"Difference: {j['in_tube_of']} fails, {j['not_in_tube_of']} does not"


def _summary_html(report: dict, datas: dict) -> str:
    parts = []
    for note in report["notes"]:
        parts.append(f'<p class="note">{H.esc(note)}</p>')
    rows = []
    for n, v in report["variants"].items():
        p = v["plugins"]
        plug = "; ".join(f"{k}: {x.get('name')} {x.get('version') or ''}".strip() for k, x in p.items())
        s = v["solver"]
        t = ", ".join(f"{k.replace('_s', '')} {x:.1f} s" for k, x in v["timings_s"].items())
        rows.append([n, plug, f"{v['analysis']}, horizon {v['horizon']:g} s",
                     f"stopped at t={s.get('time_reached', 0):g} s ({s.get('stop_reason')}, {s.get('steps')} steps)",
                     t or "-", f"{v['tube_volume_fraction']:.2%} ({v['tube_cells']} cells)"])
    parts.append(H.table(["variant", "plugins and versions", "analysis", "solver", "timings", "tube volume"], rows, (5,)))
    d = next(iter(datas.values()))
    grows = [[a.name, a.label or "-", a.unit or "-", f"[{a.lo:g}, {a.hi:g}]", a.points,
              d.sample_grid.axis(a.name).points, "yes" if a.periodic else "no"] for a in d.grid.axes]
    parts.append(H.table(["state", "label", "unit", "range", "solve points", "sample points", "periodic"], grows, (4, 5)))
    srows = []
    for j in report["failure_sets"]:
        srows.append([H.Raw(f'<a href="#{H.esc(j["key"].replace(":", "-"))}">{H.esc(_set_heading(j))}</a>'),
                      j["cells"], f"{j['fraction_of_grid']:.2%}", len(j["modes"]), j["regions_total"]])
    if srows:
        parts.append("<h3>Failure sets</h3>")
        parts.append(H.table(["set", "cells", "of grid", "modes listed", "connected regions"], srows, (1, 2, 3, 4)))
    parts.append(f"<p>Report built in {report['report_seconds']:.1f} s with {report['renders_for_report']} renders.</p>")
    return "".join(parts)


def _set_html(fs, j: dict, figures: dict, grid) -> str:
    parts = [f"<p>{H.esc(j['title'])}: <b>{j['cells']}</b> grid cells ({j['fraction_of_grid']:.2%} of the grid), "
             f"{j['regions_total']} connected region(s).</p>"]
    if j.get("note"):
        parts.append(f'<p class="note">{H.esc(j["note"])}</p>')
    if not j["modes"]:
        parts.append("<p>No such states on this grid.</p>")
        return "".join(parts)
    rows = []
    for m in j["modes"]:
        outcomes = []
        for v, t in sorted(m["trajectories"].items(), key=lambda kv: kv[0] != j["in_tube_of"]):
            cls = "bad" if t["failed"] else "ok"
            txt = f"fails at t={t['failure_time_s']:.1f} s" if t["failed"] else "safe"
            outcomes.append(f'{H.esc(v)}: <span class="{cls}">{txt}</span>')
        rows.append([f"M{m['id']}", m["cells"], f"{m['fraction_of_grid']:.2%}", f"{m['share_of_set']:.0%}",
                     H.bbox_text({k: tuple(v) for k, v in m["bbox"].items()}, grid),
                     H.state_text(m["representative"], grid), f"{m['depth_cells']:.1f}",
                     H.Raw("<br>".join(outcomes) or "-")])
    parts.append(H.table(["mode", "cells", "of grid", "of set", "bounding box", "representative (most interior)",
                          "depth [cells]", "closed loop from the representative"], rows, (1, 2, 3, 6)))
    thin = [f"M{m['id']}" for m in j["modes"] if m["depth_cells"] <= 1.0]
    if thin:
        parts.append(f'<p class="note">{", ".join(thin)}: one cell thick at this grid\'s resolution, so the '
                     "representative lies on the tube's boundary and a rollout from it may not fail; a finer grid "
                     "resolves such modes.</p>")
    if "figure" in j:
        parts.append(H.img(figures[j["figure"].split("/")[-1][:-4]], "failure modes",
                           "Each mode's states projected on the planes (union over the other states); stars: "
                           "representatives."))
    for m in j["modes"]:
        if "trajectory_figure" not in m:
            continue
        parts.append(f"<h3>Mode M{m['id']}: trajectories from {H.esc(H.state_text(m['representative'], grid))}</h3>")
        parts.append(H.img(figures[m["trajectory_figure"].split("/")[-1][:-4]], f"trajectory M{m['id']}",
                           f"Solid: {j['in_tube_of']} (real sensor and policy); dashed: {j['not_in_tube_of']}; "
                           "control held for 0.1 s per camera frame."))
        for v, t in sorted(m["trajectories"].items(), key=lambda kv: kv[0] != j["in_tube_of"]):
            if "frames_figure" in t:
                parts.append(H.img(figures[t["frames_figure"].split("/")[-1][:-4]], f"camera images {v} M{m['id']}",
                                   f"What the {v} camera saw along this trajectory."))
    ig = j.get("image_grouping")
    if ig and "clusters" in ig:
        parts.append("<h3>Image-based grouping</h3>")
        sk, sr = ig["silhouette_kmeans"], ig["silhouette_regions"]
        verdict = ("the image clusters separate what the camera saw better than the connected regions do"
                   if ig["separates_better"] == "images" else
                   "the connected regions already separate what the camera saw about as well as k-means")
        parts.append(f"<p>{ig['samples']} states re-rendered with the {H.esc(j['in_tube_of'])} sensor, embedded by "
                     f"{H.esc(ig['features'])}, PCA, k-means with k={ig['k']} (picked by silhouette). Silhouette in "
                     f"image space: k-means {H.fmt(sk)}, connected regions {H.fmt(sr)}: {verdict}.</p>")
        crow = [[f"C{c['id']}", c["samples"], H.bbox_text({k: tuple(v) for k, v in c["bbox"].items()}, grid),
                 H.state_text(c["representative"], grid), ", ".join(f"{k}: {v}" for k, v in c["regions"].items())]
                for c in ig["clusters"]]
        parts.append(H.table(["cluster", "samples", "bounding box of its samples", "typical state", "samples per region"],
                             crow, (1,)))
        if "figure" in ig:
            parts.append(H.img(figures[ig["figure"].split("/")[-1][:-4]], "image clusters",
                               "Images at sampled states in PCA space: colour = k-means cluster, marker = connected "
                               "region; right: the image nearest each cluster's centre."))
    elif ig and "skipped" in ig:
        parts.append(f"<p>Image-based grouping skipped: {H.esc(ig['skipped'])}.</p>")
    return "".join(parts)


def _falsify_html(fj: dict, figures: dict) -> str:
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
    if "figure" in fj:
        parts.append(H.img(figures["falsify"], "falsification curve", "Failing rollouts found against renders spent."))
    return "".join(parts)

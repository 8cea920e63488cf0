"""The monitor's threshold measured in the closed loop (`visreach sweep-monitor`): shown where the run
holds RUN/monitor-sweep/VARIANT.json for a monitored variant of this run (mitigation.threshold_sweep)."""

from __future__ import annotations

import json
from pathlib import Path

from .. import html as H
from .. import plots
from ..model import SectionBuilder, Sketchbook

HEADING = "Monitor threshold in the closed loop"
FOLDER = "monitor-sweep"


def record_path(run: Path, variant: str) -> Path:
    return Path(run) / FOLDER / f"{variant}.json"


def _top(point: dict) -> tuple[str, str, float | None] | None:
    """The false-fire rate at the last node of the first small unseen axis (the top speed), if any."""
    for axis, rates in point["false_fires"].get("by_axis", {}).items():
        if rates:
            node = list(rates)[-1]
            return axis, node, rates[node]
    return None


def curve_png(record: dict) -> bytes:
    """Vision-induced cells removed against false fires on safe states, one point per threshold."""
    plt = plots._plt()
    pts = [p for p in record["points"] if p.get("vision_removed_share") is not None and p["false_fires"]["all"] is not None]
    fig, ax = plt.subplots(figsize=(6.0, 4.4), dpi=100)
    x = [100 * p["false_fires"]["all"] for p in pts]
    y = [100 * p["vision_removed_share"] for p in pts]
    ax.plot(x, y, "-o", color="#0072B2", markersize=4, label="all sampled safe states")
    top = [(_top(p), p) for p in pts]
    if all(t is not None and t[2] is not None for t, _ in top) and top:
        axis, node = top[0][0][0], top[0][0][1]
        ax.plot([100 * t[2] for t, _ in top], y, "--^", color="#009E73", markersize=4,
                label=f"safe states at {axis} = {node}")
    for p, xi, yi in zip(pts, x, y):
        ax.annotate(f"{p['threshold']:g}", (xi, yi), textcoords="offset points", xytext=(4, 4), fontsize=7)
        if p["newly_failing_far"]:
            ax.plot(xi, yi, "x", color="#000000", markersize=8)
        if p["threshold"] == record["run_threshold"]:
            ax.plot(xi, yi, "s", color="#D55E00", markersize=9, alpha=0.8, label=f"the spec's threshold {p['threshold']:g}")
    ax.set_xlabel("monitor fires on states the unmonitored tube calls safe (%)")
    ax.set_ylabel("vision-induced cells removed (%)")
    ax.set_title(f"{record['spec']} / {record['variant']}: threshold in the closed loop\n"
                 f"(x: newly failing cells > 1 cell from the boundary)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    return plots.png(fig)


def _current(record: dict, d) -> str | None:
    """Why the record is not of this run's variant, or None when it is."""
    config = getattr(getattr(d.variant, "policy", None), "config", None)
    threshold = getattr(config, "threshold", None)
    if record.get("run_threshold") != threshold:
        return f"it was made at threshold {record.get('run_threshold')}, the run's is {threshold}"
    if record.get("run_tube_cells") != int(d.tube.sum()):
        return "it was made from another run's tube"
    if not record.get("complete"):
        return "the sweep did not finish"
    return None


def read_record(path: Path) -> dict | None:
    """A record written by `visreach sweep-monitor` (the report reads the file, it does not run the
    sweep), or None where there is none or it cannot be read."""
    try:
        record = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) and isinstance(record.get("points"), list) else None


def build(ctx) -> list:
    book = Sketchbook(ctx.log)
    parts, out = [], {}
    for name, d in ctx.datas.items():
        record = read_record(record_path(ctx.out, name))
        if record is None or "monitor_score" not in d.diagnostics:
            continue
        stale = _current(record, d)
        if stale:
            parts.append(f'<p class="note">{H.esc(name)}: {FOLDER}/{H.esc(name)}.json is not shown: {H.esc(stale)}; '
                         f"run `visreach sweep-monitor` again.</p>")
            continue
        out[name] = record
        rows = []
        for p in record["points"]:
            top = _top(p)
            ff = p["false_fires"]["all"]
            rows.append([f"{p['threshold']:g}" + (" (spec)" if p["threshold"] == record["run_threshold"] else ""),
                         f"{p['tube_volume_fraction']:.2%}",
                         "-" if p.get("vision_removed") is None else f"{p['vision_removed']:,} ({p['vision_removed_share']:.1%})",
                         f"{p['newly_failing']:,} ({p['newly_failing_far']:,})",
                         "-" if ff is None else f"{ff:.1%}", "-" if top is None or top[2] is None else f"{top[2]:.1%}",
                         p["horizon_check"].get("status", "?")])
        top = _top(record["points"][0]) if record["points"] else None
        parts.append(
            f"<h3>{H.esc(name)}</h3><p>Each threshold's tube is solved from the run's own fields (no new renders): "
            f"the monitored loop where its monitor fires, {H.esc(record['inner'])} alone elsewhere; vision-induced "
            f"cells are {H.esc(record['inner'])}'s tube minus {H.esc(record['reference'] or '(no reference)')}'s "
            f"({record['vision_induced_cells'] if record['vision_induced_cells'] is not None else '-'} cells); false "
            f"fires are on the sampled states {H.esc(record['inner'])}'s tube calls safe.</p>")
        best = record.get("recommended") or {}
        if best:
            parts.append(f"<p>Most vision-induced cells removed with at most {best['max_false_fire']:.1%} false fires "
                         "and no newly failing cell more than one cell from the boundary: "
                         + "; ".join(f"false fires {'over all states' if k == 'all' else 'at ' + k}: "
                                     + ("none" if t is None else f"{t:g}") for k, t in best.items() if k != "max_false_fire")
                         + f" (the spec's: {record['run_threshold']:g}).</p>")
        if record["points"] and record.get("reference"):
            html, _ = book.draw(f"monitor_sweep_{name}", f"closed-loop threshold curve of {name}",
                                "One point per threshold: vision-induced cells removed against false fires.",
                                curve_png, record)
            parts.append(html)
        parts.append(H.table(["threshold", "tube", "vision-induced removed", "newly failing (> 1 cell from boundary)",
                              "false fires", "false fires" + (f" at {top[0]} = {top[1]}" if top else ""),
                              "horizon check"], rows, (1, 2, 3, 4, 5)))
    if not parts:
        return []
    return [book.section("monitor-sweep", HEADING, "".join(parts), {"monitor_sweep": out})]


BUILDER = SectionBuilder("monitor-sweep", HEADING, build, {"monitor_sweep": {}})

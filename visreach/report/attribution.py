"""The figures and the report section of `visreach explain`: occlusion maps over the frames, the
blend sweep, and each confirmed mode's verdicts with their evidence: in scene parts (where the sensor
has them: attribution per part, the rollouts with parts removed, what the failing loop sees against
its safe neighbours), then occlusion's."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from . import html as H
from .plots import _plt, png

REGION = "#00E5FF"
PATCH = "#FFFFFF"


def _box(ax, r, colour, style="-", label=None):
    from matplotlib.patches import Rectangle

    x0, y0, x1, y1 = r
    ax.add_patch(Rectangle((x0 - 0.5, y0 - 0.5), x1 - x0, y1 - y0, fill=False, edgecolor=colour, linewidth=1.6,
                           linestyle=style, label=label))


def map_figure(j: dict, arrays) -> bytes:
    """Each chosen frame with its occlusion map over it, the region found (solid) and the frame's best
    patch (dashed); last panel: the map summed over the frames."""
    plt = _plt()
    images, maps, summed = arrays["images"], arrays["maps"], arrays["summed"]
    n = len(images)
    h, w = images.shape[1:3]
    cell = 3.2
    fig, axs = plt.subplots(1, n + 1, figsize=(cell * (n + 1), cell * h / w + 1.1), dpi=100, squeeze=False)
    peak = max(float(np.abs(summed).max()), 1e-12)
    for i in range(n):
        ax = axs[0, i]
        img = images[i]
        ax.imshow(img if img.ndim == 3 else img, cmap=None if img.ndim == 3 else "gray")
        m = np.clip(maps[i], 0, None)
        ax.imshow(np.ma.masked_where(m <= 0.02 * max(m.max(), 1e-12), m), cmap="inferno", alpha=0.55,
                  vmin=0, vmax=max(m.max(), 1e-12))
        f = j["frames"][i]
        _box(ax, f["best_box"], PATCH, "--")
        if j.get("region"):
            _box(ax, j["region"], REGION)
        ax.set_title(f"t = {f['time_s']:.1f} s: error {f['error']:.3g}", fontsize=8)
        ax.axis("off")
    ax = axs[0, n]
    im = ax.imshow(summed, cmap="RdBu_r", vmin=-peak, vmax=peak)
    if j.get("region"):
        _box(ax, j["region"], "black")
    ax.set_title("summed: error cut by occluding (red)", fontsize=8)
    ax.axis("off")
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.02)
    verdict = j.get("verdict") or j.get("status")
    fig.suptitle(f"{j['variant']}" + (f" M{j['mode']}" if "mode" in j else "") + f": {verdict}", fontsize=9)
    fig.tight_layout()
    return png(fig)


def blend_figure(j: dict) -> bytes | None:
    """The paper's blend sweep for the region: the policy's error at the chosen frames, and the
    rollout's outcome, against the weight of the neutral replacement (0: the image as rendered)."""
    b = j.get("blend")
    if not b:
        return None
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(8.4, 3.0), dpi=100)
    a1.plot(b["weights"], b["frame_error"], "o-", color="#0072B2", ms=4)
    a1.set_xlabel(f"blend weight of the {j['options']['fill']} fill\nover {j['region']}")
    a1.set_ylabel(j.get("error_kind", "error"))
    a1.set_title("error at the chosen frames", fontsize=9)
    a1.grid(alpha=0.3)
    rolls = b["rollouts"]
    ws = [r["weight"] for r in rolls]
    margin = [r["min_failure_margin"] for r in rolls]
    if all(m is not None for m in margin):
        a2.plot(ws, margin, "-", color="#7f7f7f")
        for r in rolls:
            a2.plot(r["weight"], r["min_failure_margin"], "X" if r["failed"] else "o",
                    color="#D55E00" if r["failed"] else "#009E73", ms=8)
        a2.axhline(0, color="black", lw=0.8)
        a2.set_ylabel("closest approach to the failure set")
    a2.set_xlabel("blend weight")
    a2.set_title("re-simulated (x: fails, o: succeeds)", fontsize=9)
    a2.grid(alpha=0.3)
    fig.tight_layout()
    return png(fig)


def write_figures(folder: Path, j: dict) -> dict[str, str]:
    """The explanation's figures next to its JSON; returns {kind: file name}."""
    out = {}
    npz = folder / f"{j['tag']}.npz"
    if j.get("frames") and npz.exists():
        with np.load(npz) as arrays:
            data = map_figure(j, arrays)
        (folder / f"{j['tag']}_map.png").write_bytes(data)
        out["map"] = f"{j['tag']}_map.png"
    data = blend_figure(j)
    if data is not None:
        (folder / f"{j['tag']}_blend.png").write_bytes(data)
        out["blend"] = f"{j['tag']}_blend.png"
    return out


def stored_explanations(run: Path) -> dict[tuple[str, int, str], dict]:
    """The stored explanations by (set, mode id, sub-mode letter or "")."""
    out = {}
    for path in sorted((Path(run) / "explain").glob("*.json")):
        try:
            j = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(j, dict) and "set" in j and "mode" in j:
            out[(j["set"], int(j["mode"]), j.get("submode") or "")] = j
    return out


def _budget_html(explained: dict) -> str:
    b = explained["budget"]
    said = " and ".join(x for x in (f"{b['renders']} renders" if b.get("renders") else "",
                                    f"{b['seconds']:g} s" if b.get("seconds") else "") if x)
    made = [e for e in explained["modes"] if not e.get("reused")]
    text = (f"verify explained {len(explained['modes'])} mode(s) and sub-mode(s) within its budget "
            f"(report.explain.budget: {said}): {explained['renders']} renders, {explained['seconds']:.1f} s "
            f"({len(made)} made now, {len(explained['modes']) - len(made)} reused from an earlier run).")
    if explained.get("skipped"):
        text += " Skipped, the budget spent: " + ", ".join(
            f"{s['set'].split(':')[-1]} M{s['mode']}{s.get('submode') or ''}" for s in explained["skipped"]) + "."
    cut = [e for e in explained["modes"] if e.get("cut_short")]
    if cut:
        text += (f" The budget cut {len(cut)} short; <code>visreach explain</code> goes deeper and reuses the "
                 "others.")
    return f"<p>{text}</p>"


def _split_html(fs: dict, m: dict) -> str:
    sp = m.get("mechanisms")
    if not sp:
        return ""
    if not sp.get("split"):
        return f"<p>{H.esc(fs['in_tube_of'])} M{m['id']}, split by mechanism: not split ({H.esc(sp['reason'])}).</p>"
    rows = [[f"M{m['id']}{s['submode']}", s["cells"], s["samples"], H.bbox_text({k: tuple(v) for k, v in s["bbox"].items()}),
             H.state_text(s["start"]), "confirmed" if s["confirmed"] else "unconfirmed", s["trait"]]
            for s in sp["submodes"]]
    return (f"<p>{H.esc(fs['in_tube_of'])} M{m['id']} holds {len(sp['submodes'])} mechanisms ({sp['samples']} "
            f"sampled cells, {H.esc(sp['features'])}; silhouette {H.fmt(sp['silhouette'])}); each is explained on "
            f"its own:</p>" + H.table(["sub-mode", "cells (nearest its samples)", "samples", "bounding box",
                                       "start (confirming)", "rollout check", "what sets it apart"], rows, (1, 2)))


def explanation_section(run: Path, report: dict, spec_file: str | None = None,
                        explained: dict | None = None) -> tuple[list, str] | None:
    """(json rows, html) for the report: every confirmed vision mode's verdict (each sub-mode's, where
    the mode is split by mechanism), where verify or `visreach explain` stored one for the same
    representative; the command to run where neither did. `explained`: verify's own account."""
    found = stored_explanations(run)
    rows, parts = [], []
    folder = Path(run) / "explain"
    if explained:
        parts.append(_budget_html(explained))
    for fs in report.get("failure_sets", []):
        if fs.get("kind") != "vision":
            # a set where two variants differ (night-only) shows where `explain` explained it (conditions)
            for m in fs.get("modes", []) if fs.get("kind") == "difference" else []:
                j = found.get((fs["key"], int(m["id"]), ""))  # explained whole: no sub-mode letter
                if j is not None and j.get("representative") == m.get("representative"):
                    rows.append(_row(j))
                    parts.append(_mode_html(j, folder))
            continue
        for m in fs.get("modes", []):
            if m.get("status") == "unconfirmed":
                continue  # not a finding (no rollout from its cells fails where the reference succeeds)
            sp = m.get("mechanisms") or {}
            if sp.get("split"):
                parts.append(_split_html(fs, m))
                said = [found.get((fs["key"], int(m["id"]), s["submode"])) for s in sp["submodes"]]
                firsts = {(j.get("verdicts") or [None])[0] for j in said if j is not None and j.get("status") == "explained"}
                if len([j for j in said if j is not None and j.get("status") == "explained"]) > 1 and len(firsts) == 1:
                    parts.append('<p class="note">The sub-modes\' explanations agree: the split separates what the '
                                 "camera saw, not what misleads the policy.</p>")
                for s in sp["submodes"]:
                    j = found.get((fs["key"], int(m["id"]), s["submode"]))
                    if j is not None and j.get("representative") != s["start"]:
                        j = None
                    if j is None:
                        why = "its start did not confirm" if not s["confirmed"] else "the budget was spent"
                        rows.append({"set": fs["key"], "mode": m["id"], "submode": s["submode"], "verdict": None,
                                     "status": "not explained"})
                        parts.append(f"<h3>{H.esc(fs['in_tube_of'])} M{m['id']}{s['submode']}</h3><p>Not explained: "
                                     f"{why}.</p>")
                        continue
                    rows.append(_row(j))
                    parts.append(_mode_html(_drawn(j, folder), folder))
                continue
            if sp:
                parts.append(_split_html(fs, m))
            j = found.get((fs["key"], int(m["id"]), ""))
            if j is not None and j.get("representative") != m.get("representative"):
                j = None  # made for an earlier run of this folder
            skipped = (fs.get("image_grouping") or {}).get("skipped")
            if j is None and skipped:
                # explain attributes over images; it has nothing to say for this sensor
                rows.append({"set": fs["key"], "mode": m["id"], "verdict": None, "status": "no images"})
                parts.append(f"<h3>{H.esc(fs['in_tube_of'])} M{m['id']}</h3><p>Not explained: {H.esc(skipped)}, "
                             "and <code>visreach explain</code> works on images.</p>")
                continue
            if j is None:
                rows.append({"set": fs["key"], "mode": m["id"], "verdict": None, "status": "not explained"})
                parts.append(f"<h3>{H.esc(fs['in_tube_of'])} M{m['id']}</h3><p>Not explained yet: "
                             f"<code>visreach explain {H.esc(spec_file or 'SPEC')} --run {H.esc(str(run))} "
                             f"--variant {H.esc(fs['in_tube_of'])} --mode {m['id']}</code></p>")
                continue
            rows.append(_row(j))
            parts.append(_mode_html(_drawn(j, folder), folder))
    if not rows:
        return None
    return rows, "".join(parts)


def _row(j: dict) -> dict:
    return {k: j.get(k) for k in ("set", "mode", "submode", "status", "verdict", "caused", "region", "renders",
                                  "seconds", "evidence", "verdicts", "parts_caused", "frames_window", "cut_short",
                                  "chosen", "chosen_kind", "kinds")}


def _drawn(j: dict, folder: Path) -> dict:
    """The explanation with its figures drawn (verify stores the explanation; the figures are the
    report's)."""
    drawn = j.get("figures") or {}
    if drawn and all((folder / f).exists() for f in drawn.values()):
        return j
    j = dict(j, figures=write_figures(folder, j))
    try:
        (folder / f"{j['tag']}.json").write_text(json.dumps({k: v for k, v in j.items() if k != "reused"}, indent=2)
                                                 + "\n")
    except OSError:
        pass  # a read-only run folder: the figures are drawn again next time
    return j


def _kinds_html(j: dict) -> str:
    """Every kind of explanation tried, its verdict, and the details of coverage and conditions."""
    kinds = j.get("kinds") or []
    if not kinds:
        return ""
    out = ["<h4>Kinds of explanation tried</h4>" + H.table(
        ["kind", "verdict", "names a cause"],
        [[k["kind"], k.get("verdict") or "; ".join(k.get("notes") or []) or "-", "yes" if k["names_cause"] else "no"]
         for k in kinds])]
    cov = j.get("coverage") or {}
    if cov.get("failing"):
        f, safe = cov["failing"], cov.get("safe") or []
        out.append(f"<p>Training coverage: {H.esc(cov['source'])}; compared with {H.esc(cov['compared_with'])} "
                   f"({cov['training_poses']} poses). Distances in widths of the verification box "
                   f"({H.esc(', '.join(f'{n} {w:g}' for n, w in cov['scale'].items()))}): the failing loop, up to its "
                   f"point of no return (t = {cov['point_of_no_return']['time_s']:.1f} s), strays "
                   f"{f['distance']:.3g} from the nearest training pose (at t = {f['time_s']:.1f} s, "
                   f"{H.esc(H.state_text(f['state']))}); its {len(safe)} safe neighbours "
                   f"{', '.join(format(s_['distance'], '.3g') for s_ in safe)}.</p>")
        if cov.get("features"):
            ft = cov["features"]
            out.append(f"<p>In the network's features ({ft['dims']} numbers, {ft['training_images']} training poses "
                       f"rendered by this camera): failing {ft['failing']:.3g}, safe neighbours at most "
                       f"{ft['safe']:.3g} training-image spacings from the nearest training image.</p>")
    elif cov.get("features"):  # trained in other scenes: features alone
        ft = cov["features"]
        out.append(f"<p>Training coverage: {H.esc(cov['source'])}. In the network's features ({ft['dims']} numbers, "
                   f"{ft['training_images']} training images rendered where they were taken), the failing loop, up to "
                   f"its point of no return (t = {cov['point_of_no_return']['time_s']:.1f} s), strays as far as "
                   f"{ft['failing']:.3g} training-image spacings from the nearest training image; "
                   + (f"its safe neighbours as far as {ft['safe']:.3g}." if ft.get("safe") is not None
                      else "no succeeding neighbour was found to compare with.") + "</p>")
    cond = j.get("conditions") or {}
    if cond.get("sweep"):
        out.append(f"<p>Conditions: every image blended with the {H.esc(cond['other'])} image of the same state "
                   f"({H.esc(cond['setting'])} {H.esc(str(cond['values'][1]))} rather than "
                   f"{H.esc(str(cond['values'][0]))}):</p>" + H.table(
                       ["share of the other image", "outcome"],
                       [[f"{r['weight']:.0%}", _fate(r)] for r in cond["sweep"]], num_cols=(0,)))
    return "".join(out)


def _parts_html(p: dict) -> str:
    """The scene-parts explanation: its verdicts, the rollouts with parts removed, the parts'
    attribution at the frames and the parts whose view differs most from the safe neighbours'."""
    out = ["<h4>In the scene's parts</h4>"]
    cf = p.get("counterfactual") or {}
    vis = p.get("visibility") or {}
    said = [f"Removal: {cf['verdict']}." if cf.get("verdict") else None,
            f"Visibility: {vis['verdict']}." if vis.get("verdict") else None]
    out += [f"<p>{H.esc(s_)}</p>" for s_ in said if s_]
    out += [f"<p>{H.esc(n)}.</p>" for n in p.get("notes", [])]
    rolls = [[t["part"], "(candidate)", _fate(t)] for t in cf.get("tried", [])]
    rolls += [[c["part"], f"control for the {c['control_for']}", _fate(c)] for c in cf.get("controls", [])]
    if rolls:
        out.append("<p>Closed-loop rollouts from the same start, every frame re-rendered with one part removed from "
                   "the scene:</p>" + H.table(["part removed", "role", "outcome"], rolls))
    rows = p.get("attribution") or []
    if rows:
        out.append(f"<p>The parts in view at the frames the occlusion maps were made on (policy error there "
                   f"{H.fmt(p.get('frames_error'))}, summed):</p>" + H.table(
                       ["part", "image share", "occlusion summed over its pixels", "error cut by removing it"],
                       [[r["part"], f"{r['area']:.1%}", H.fmt(r.get("occlusion")), H.fmt(r.get("removal_cut"))]
                        for r in rows[:12]], num_cols=(1, 2, 3)))
    tests = _visibility_rollouts(vis)
    if tests:
        out.append("<p>Rollouts that test the visibility, every frame re-rendered with one part removed from the "
                   "scene:</p>" + H.table(["part removed", "role", "loops", "outcome"], tests))
    if vis.get("safe"):
        fail, ok = vis["failing"], vis["safe"]
        gaps = sorted(fail, key=lambda n: (-abs(ok[n] - fail[n]), n))[:6]
        out.append(f"<p>In view in the failing loop's {vis['failing_frames']} frames and the {vis['safe_frames']} "
                   f"frames of its {len(vis.get('neighbours') or [])} nearest succeeding neighbours:</p>" + H.table(
                       ["part", "failing frames", "safe neighbours' frames"],
                       [[n, f"{fail[n]:.0%}", f"{ok[n]:.0%}"] for n in gaps], num_cols=(1, 2)))
    return "".join(out)


def _visibility_rollouts(vis: dict) -> list[list[str]]:
    """One row per removal the visibility's proof rolled out: from the safe neighbours (a part the
    failing loop misses) or from the failing start (a part it sees)."""
    rows = []
    for p in vis.get("proofs") or []:
        if p.get("missing"):
            k = p.get("neighbours", 0)
            said = lambda res: f"{sum(r['failed'] for r in res)} of {k} fail"  # noqa: E731
            if p.get("removed") is not None:
                rows.append([p["part"], "missing from the failing view", f"{k} safe neighbours", said(p["removed"])])
            rows += [[c["part"], f"control for the {p['part']}", f"{k} safe neighbours", said(c["outcomes"])]
                     for c in p.get("controls", [])]
        else:
            if p.get("removed") is not None:
                rows.append([p["part"], "in the failing view", "the failing loop", _fate(p["removed"])])
            rows += [[c["part"], f"control for the {p['part']}", "the failing loop", _fate(c)]
                     for c in p.get("controls", [])]
    return rows


def _fate(r: dict) -> str:
    if not r.get("failed"):
        return "succeeds"
    t = r.get("failure_time_s")
    return f"fails at t = {t:.1f} s" if t is not None else "fails"


# what backs a chosen verdict of each kind: a counterfactual rollout, or only a comparison
BACKED_BY = {"scene parts": "proved by rollouts with parts removed from the scene",
             "occlusion": "proved by rollouts with the region masked",
             "conditions": "proved by rollouts with the other variant's image blended in",
             "training coverage": "a comparison with the safe neighbours, no counterfactual rollout",
             "visibility": "proved by rollouts with the part removed from the scene, against control parts"}


def chosen_note(kind: str | None) -> str:
    """Which kind the chosen verdict is, and what backs it, for the mode's heading."""
    if kind is None:
        return ""
    backed = BACKED_BY.get(kind)
    return f" ({kind}{': ' + backed if backed else ''})"


def _mode_html(j: dict, folder: Path) -> str:
    verdicts = j.get("verdicts") or []
    verdict = j.get("chosen") or (verdicts[0] if verdicts else j.get("verdict"))
    cls = "bad" if j.get("caused") or j.get("parts_caused") or any(k["names_cause"] for k in j.get("kinds") or []) \
        else "ok"
    against = f" (fails where {j['reference']} does not)" if str(j.get("set", "")).startswith("diff:") else ""
    note = ""
    if j.get("chosen"):
        from ..analysis.kinds import chosen_kind

        # explanations stored before chosen_kind was recorded: the same rule from their kinds
        kind = j.get("chosen_kind") or chosen_kind(j.get("kinds") or [], "difference" if against else "vision")
        note = f"<small>{H.esc(chosen_note(kind))}</small>"
    head = f"<h3>{H.esc(j['variant'])} M{j['mode']}{j.get('submode') or ''}{H.esc(against)}: " + (
        f'<span class="{cls}">{H.esc(verdict)}</span>{note}' if verdict else H.esc(j.get("status", ""))) + "</h3>"
    start = j.get("start") or j.get("representative") or {}
    ro = j.get("rollout") or {}
    lead = (f"<p>From {H.esc(H.state_text(start))}"
            + (f" ({j.get('starts_tried')} of the mode's cells tried)" if j.get("starts_tried", 1) > 1 else "")
            + (f": {H.esc(j['variant'])} fails at t = {ro['failure_time_s']:.1f} s, {H.esc(j['reference'])} "
               "succeeds." if ro.get("failed") and ro.get("failure_time_s") is not None else ".") + "</p>")
    window = (j.get("frames_window") or {}).get("text")
    if window:
        lead += f"<p>Attribution and part removal at the {H.esc(window)}.</p>"
    parts = _parts_html(j["parts"]) if j.get("parts") else ""
    occl = (f"<h4>Occlusion: {H.esc(j['verdict'])}</h4>" if parts and j.get("verdict") else "")
    ev = "".join(f"<li>{H.esc(e)}</li>" for e in j.get("evidence", []))
    cost = (f"<p>{j.get('renders', 0)} renders, {j.get('seconds', 0):.1f} s (budget {j['budget']['renders']} renders, "
            f"{j['budget']['seconds']:g} s); error measured: {H.esc(j.get('error_kind', '-'))}.</p>")
    figs = []
    for kind, caption in (("map", "Occlusion sensitivity at the frames where the policy departs most from the "
                                  "reference: brighter = occluding these pixels cuts the policy's error more; solid "
                                  "box: the region; dashed: each frame's best patch."),
                          ("blend", "Blend sweep over the region: the policy's error and the re-simulated outcome "
                                    "against the weight of the neutral replacement.")):
        path = folder / f"{j['tag']}_{kind}.png"
        if path.exists():
            figs.append(H.img(path.read_bytes(), f"{kind} {j['tag']}", caption))
    return head + lead + _kinds_html(j) + parts + occl + (f"<ul>{ev}</ul>" if ev else "") + cost + "".join(figs)

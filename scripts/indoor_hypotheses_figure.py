"""The figure docs/indoor-navigation.md shows for a finished run of an indoor spec with hypotheses
(specs/waypoint-nav-studio.yaml): the floor plan, the share of headings at v = 0.3, omega = 0 that are
vision-induced at each position, each hypothesis's box, and where its vision-induced rollouts ended with
the camera (crosses) and, for those its best counterfactual saved, where they started (rings).

    python scripts/indoor_hypotheses_figure.py SPEC RUN --out docs/images/indoor-studio-hypotheses.png
"""

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon, Rectangle  # noqa: E402

from visreach.analysis.data import from_h5  # noqa: E402
from visreach.core.loader import load_spec  # noqa: E402
from visreach.worlds.layout import load_layout  # noqa: E402

COLOURS = ["tab:blue", "tab:purple", "tab:red", "tab:green", "tab:olive", "tab:cyan"]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("spec")
    ap.add_argument("run")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    loaded = load_spec(args.spec)
    spec = loaded.base.spec
    datas = from_h5(args.run, loaded)
    cam, ideal = datas["nominal"], datas["ideal"]
    grid = cam.grid
    iv, io = grid.axes[3].nearest(0.3), grid.axes[4].nearest(0.0)
    vision = (cam.tube & ~ideal.tube & (cam.obstacle > 0))[..., iv, io]
    share = vision.mean(axis=2)
    layout = load_layout(Path(args.spec).parent / spec.obstacles.config["layout"])

    fig, ax = plt.subplots(figsize=(10, 8.6))
    xs, ys = grid.axes[0].nodes, grid.axes[1].nodes
    im = ax.pcolormesh(xs, ys, share.T, cmap="Oranges", vmin=0, vmax=1, shading="nearest")
    fig.colorbar(im, ax=ax, shrink=0.7, label="share of headings vision-induced (v = 0.3, omega = 0)")
    for fp in layout.footprints:
        ax.add_patch(Polygon(fp.corners(), closed=True, color="0.25", lw=0))
    gx, gy = spec.policy.config["goal"]
    ax.add_patch(plt.Circle((gx, gy), 0.3, color="tab:green", zorder=5))
    ax.annotate("goal", (gx, gy), xytext=(6, 6), textcoords="offset points", color="tab:green", weight="bold")
    handles, labels = [], []
    for k, h in enumerate(spec.report.hypotheses):
        answer = json.loads((Path(args.run) / "hypotheses" / f"{h.name}.json").read_text())
        c = COLOURS[k % len(COLOURS)]
        (x0, x1), (y0, y1) = h.box.get("x", (xs[0], xs[-1])), h.box.get("y", (ys[0], ys[-1]))
        handles.append(ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec=c, lw=2, ls="--", zorder=6)))
        tried = [r for r in answer["counterfactuals"] if r["error"] is None and not r["control"] and r["rolled"]]
        best = max(tried, key=lambda r: r["saved"]) if tried else None
        said = f"{h.name}: {answer['verdict']}"
        if best:
            said += f", {best['name']} saves {best['saved']} of {best['rolled']}"
        labels.append(said)
        ax.text(x0 + 0.05, y1 - 0.05, h.name, color=c, fontsize=8, weight="bold", va="top", zorder=7,
                bbox={"fc": "white", "ec": "none", "alpha": 0.8, "pad": 1})
        ends = np.array([[s["camera"]["end"]["x"], s["camera"]["end"]["y"]] for s in answer["states"]
                         if s["vision_induced"]]).reshape(-1, 2)
        ax.scatter(ends[:, 0], ends[:, 1], marker="x", color=c, s=28, zorder=8)
        if best:
            b = answer["counterfactuals"].index(best)
            saved = np.array([[s["start"]["x"], s["start"]["y"]] for s in answer["states"]
                              if b in s["saved_by"]]).reshape(-1, 2)
            ax.scatter(saved[:, 0], saved[:, 1], facecolors="none", edgecolors=c, s=40, zorder=8)
    ax.set_xlim(xs[0], xs[-1])
    ax.set_ylim(ys[0], ys[-1])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{spec.name}: vision-induced states and the spec's hypotheses\n"
                 "x: where a vision-induced rollout crashed with the camera; o: a start the best counterfactual saves",
                 fontsize=9)
    fig.legend(handles, labels, loc="lower center", ncol=2, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

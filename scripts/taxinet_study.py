"""The TaxiNet case study from a verify run: what docs/taxinet.md shows, printed and drawn.

    python scripts/taxinet_study.py RUN_DIR [--spec specs/taxinet.yaml] [--set KEY=VALUE ...]
        [--figures docs/images] [--rollouts 3] [--worst 4]

For the morning (nominal) and night variants against the ideal one: tube volumes; the vision-induced
cells (failing under vision, safe under the ideal controller) grouped into connected modes, each with
its size, depth (cells from its edge) and representative; a rollout from each of the largest modes'
representatives with the real sensor and network and with the ideal controller (a mode is confirmed
when the first fails and the second does not); the estimation errors on the px-theta slices the
paper shows, and the states with the worst errors with rollouts from them. Figures: tube overlays and
error heat maps per slice.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def _slice_index(axis, value: float) -> int:
    return int(np.argmin(np.abs(axis.nodes - value)))


def main(argv=None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("run", type=Path)
    p.add_argument("--spec", type=Path, default=Path("specs/taxinet.yaml"))
    p.add_argument("--set", dest="overrides", action="append", default=[])
    p.add_argument("--figures", type=Path, default=None)
    p.add_argument("--prefix", default="taxinet")
    p.add_argument("--rollouts", type=int, default=3, help="modes per variant to roll out from")
    p.add_argument("--worst", type=int, default=4, help="worst-error states per variant to roll out from")
    p.add_argument("--slices", type=float, nargs="+", default=[110.0, 160.0, 190.0, 210.0])
    p.add_argument("--json", type=Path, default=None, help="write everything printed as JSON here")
    args = p.parse_args(argv)

    from visreach.analysis.data import from_h5
    from visreach.analysis.modes import connected_modes
    from visreach.analysis.trajectories import simulate
    from visreach.core.loader import load_spec

    loaded = load_spec(args.spec, args.overrides)
    datas = from_h5(args.run, loaded)
    ideal = datas["ideal"]
    grid = ideal.grid
    out: dict = {"volumes": {k: float(d.tube.mean()) for k, d in datas.items()}, "variants": {}}
    print("tube volume: " + ", ".join(f"{k} {100 * v:.2f}%" for k, v in out["volumes"].items()))

    for name in [n for n in ("nominal", "night") if n in datas]:
        d = datas[name]
        vision = d.tube & ~ideal.tube
        rec: dict = {"vision_cells": int(vision.sum()), "ideal_only_cells": int((ideal.tube & ~d.tube).sum())}
        modes, labels = connected_modes(vision, grid, min_cells=2)
        rec["regions"] = int(len(modes))
        rec["modes"] = []
        print(f"\n{name}: {rec['vision_cells']} vision-induced cells ({100 * vision.mean():.2f}% of the grid), "
              f"{rec['ideal_only_cells']} cells failing only under the ideal controller; {len(modes)} regions of 2+ cells")
        per_py = vision.sum(axis=(0, 2))
        rec["vision_cells_by_py"] = {f"{y:.1f}": int(c) for y, c in zip(grid.axes[1].nodes, per_py)}
        top = np.argsort(-per_py)[:5]
        print("  vision-induced cells per py slice: min %d, median %d, max %d; most at py = %s" % (
            per_py.min(), np.median(per_py), per_py.max(), ", ".join(f"{grid.axes[1].nodes[i]:.0f} ({per_py[i]})" for i in top)))
        deep = [m for m in modes if m.depth > 1.0]
        print(f"  regions more than one cell deep: {len(deep)}")
        picks = modes[: args.rollouts] + [m for m in deep if m not in modes[: args.rollouts]][:2]
        x0 = np.array([[m.representative[s] for s in grid.names] for m in picks]) if picks else np.zeros((0, 3))
        trajs_v = simulate(d.variant, x0) if len(x0) else []
        trajs_i = simulate(ideal.variant, x0) if len(x0) else []
        for m, tv, ti in zip(picks, trajs_v, trajs_i):
            confirmed = tv.failed and not ti.failed
            entry = {**m.to_json(), "vision_rollout_failed": bool(tv.failed), "vision_failure_time_s": tv.failure_time,
                     "ideal_rollout_failed": bool(ti.failed), "confirmed": bool(confirmed),
                     "vision_end": tv.end, "ideal_end": ti.end}
            rec["modes"].append(entry)
            rep = ", ".join(f"{k}={v:.2f}" for k, v in m.representative.items())
            box = ", ".join(f"{k} [{a:.1f}, {b:.1f}]" for k, (a, b) in m.bbox.items())
            print(f"  mode {m.id}: {m.cells} cells, depth {m.depth:.2f} cells, {box}; representative {rep}: "
                  f"vision {'FAILS at %.1f s' % tv.failure_time if tv.failed else 'succeeds'}, ideal "
                  f"{'fails' if ti.failed else 'succeeds'} -> {'CONFIRMED' if confirmed else 'not confirmed'}")
        # estimation errors on the sample grid
        sg = d.sample_grid
        X = np.meshgrid(*sg.coordinates, indexing="ij")
        err_cte = d.diagnostics["cte"] - X[0]
        err_he = d.diagnostics["he"] - X[2]
        rec["error"] = {"cte_rmse": float(np.sqrt((err_cte ** 2).mean())), "he_rmse": float(np.sqrt((err_he ** 2).mean()))}
        rec["error_by_slice"] = {}
        for py in args.slices:
            j = _slice_index(sg.axes[1], py)
            rec["error_by_slice"][f"{sg.axes[1].nodes[j]:.1f}"] = {
                "cte_rmse": float(np.sqrt((err_cte[:, j] ** 2).mean())), "he_rmse": float(np.sqrt((err_he[:, j] ** 2).mean()))}
        print(f"  estimation error over the sample grid: cte RMSE {rec['error']['cte_rmse']:.2f} m, "
              f"he RMSE {rec['error']['he_rmse']:.2f} deg")
        # the worst errors (a combined, normalised error) and rollouts from them
        score = np.abs(err_cte) / 10.0 + np.abs(err_he) / 30.0
        worst = np.argsort(-score.ravel())[: args.worst]
        idx = np.unravel_index(worst, score.shape)
        ws = np.stack([sg.coordinates[k][idx[k]] for k in range(3)], axis=1)
        tw, ti = (simulate(d.variant, ws), simulate(ideal.variant, ws)) if len(ws) else ([], [])
        rec["worst"] = []
        for s, a, b, k in zip(ws, tw, ti, worst):
            e = {"state": dict(zip(grid.names, map(float, s))), "cte_error": float(err_cte.ravel()[k]),
                 "he_error": float(err_he.ravel()[k]), "vision_failed": bool(a.failed), "ideal_failed": bool(b.failed),
                 "in_tube": bool(d.tube[grid.nearest_index(dict(zip(grid.names, s)))])}
            rec["worst"].append(e)
            print(f"  worst error at px={s[0]:.1f}, py={s[1]:.1f}, theta={s[2]:.1f}: cte {e['cte_error']:+.1f} m, "
                  f"he {e['he_error']:+.1f} deg; vision {'fails' if a.failed else 'succeeds'}, ideal "
                  f"{'fails' if b.failed else 'succeeds'}")
        out["variants"][name] = rec
        d._vision, d._err = vision, (err_cte, err_he)

    if "night" in datas and "nominal" in datas:
        m_t, n_t = datas["nominal"].tube, datas["night"].tube
        for label, only in (("night only", n_t & ~m_t), ("morning only", m_t & ~n_t)):
            modes, _ = connected_modes(only, grid, min_cells=2)
            per_py = only.sum(axis=(0, 2))
            out[label] = {"cells": int(only.sum()), "modes": [m.to_json() for m in modes[:5]],
                          "cells_by_py": {f"{y:.1f}": int(c) for y, c in zip(grid.axes[1].nodes, per_py)}}
            print(f"\n{label}: {int(only.sum())} cells; largest regions: " + "; ".join(
                f"{m.cells} cells, depth {m.depth:.1f}, " + ", ".join(f"{k} [{a:.1f}, {b:.1f}]" for k, (a, b) in m.bbox.items())
                for m in modes[:4]))
    if args.figures:
        _figures(datas, args)
    if args.json:
        args.json.write_text(json.dumps(out, indent=2, default=float) + "\n")
    return 0


def _figures(datas, args) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    args.figures.mkdir(parents=True, exist_ok=True)
    ideal = datas["ideal"]
    grid = ideal.grid
    names = [n for n in ("nominal", "night") if n in datas]
    ext = [grid.axes[0].nodes[0], grid.axes[0].nodes[-1], grid.axes[2].nodes[0], grid.axes[2].nodes[-1]]
    fig, axs = plt.subplots(len(names), len(args.slices), figsize=(3.2 * len(args.slices), 3.0 * len(names)), squeeze=False)
    for r, name in enumerate(names):
        for c, py in enumerate(args.slices):
            j = _slice_index(grid.axes[1], py)
            ax = axs[r, c]
            img = np.zeros(ideal.tube[:, j].shape + (3,)) + 1.0
            img[datas[name].tube[:, j]] = (0.9, 0.35, 0.3) if name == "nominal" else (0.3, 0.45, 0.9)
            img[ideal.tube[:, j]] = (0.55, 0.55, 0.55)
            img[ideal.tube[:, j] & ~datas[name].tube[:, j]] = (0.8, 0.8, 0.8)
            ax.imshow(np.transpose(img, (1, 0, 2)), origin="lower", extent=ext, aspect="auto")
            ax.set_title(f"{'morning' if name == 'nominal' else name}, py = {grid.axes[1].nodes[j]:.0f} m", fontsize=9)
            ax.set_xlabel("px (m)", fontsize=8)
            ax.set_ylabel("theta (deg)", fontsize=8)
    fig.suptitle("tube: ideal (grey) and with the camera (red: morning, blue: night)", fontsize=10)
    fig.tight_layout()
    fig.savefig(args.figures / f"{args.prefix}-tubes.png", dpi=90)
    plt.close(fig)

    fig, axs = plt.subplots(len(names), len(args.slices), figsize=(3.4 * len(args.slices), 3.0 * len(names)),
                            squeeze=False, constrained_layout=True)
    for r, name in enumerate(names):
        d = datas[name]
        sg = d.sample_grid
        err_cte, err_he = d._err
        sext = [sg.axes[0].nodes[0], sg.axes[0].nodes[-1], sg.axes[2].nodes[0], sg.axes[2].nodes[-1]]
        for c, py in enumerate(args.slices):
            j = _slice_index(sg.axes[1], py)
            ax = axs[r, c]
            combined = np.abs(err_cte[:, j]) / 10.0 + np.abs(err_he[:, j]) / 30.0
            im = ax.imshow(combined.T, origin="lower", extent=sext, aspect="auto", cmap="magma", vmin=0, vmax=1.0)
            ax.contour(grid.axes[0].nodes, grid.axes[2].nodes, d.tube[:, _slice_index(grid.axes[1], py)].T.astype(float),
                       levels=[0.5], colors="cyan", linewidths=0.8)
            ax.set_title(f"{'morning' if name == 'nominal' else name}, py = {sg.axes[1].nodes[j]:.0f} m", fontsize=9)
            ax.set_xlabel("px (m)", fontsize=8)
            ax.set_ylabel("theta (deg)", fontsize=8)
        fig.colorbar(im, ax=axs[r, :].tolist(), shrink=0.9, label="|cte err|/10 + |he err|/30")
    fig.suptitle("estimation error of the network (cyan: its tube's boundary)", fontsize=10)
    fig.savefig(args.figures / f"{args.prefix}-errors.png", dpi=90)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())

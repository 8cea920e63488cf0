"""Tube slices: each named plane of the grid, every variant overlaid, in the spec's units."""

from __future__ import annotations

from pathlib import Path

import numpy as np

# Okabe-Ito: distinguishable with the common colour-vision deficiencies.
PALETTE = ["#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442", "#000000"]
HATCHES = [None, "//", "\\\\", "xx", "..", "++"]


def axis_label(axis) -> str:
    text = axis.label or axis.name
    return f"{text} [{axis.unit}]" if axis.unit else text


def slice_of(values: np.ndarray, grid, axes: tuple[str, str], at: dict[str, float]) -> np.ndarray:
    """The 2-D plane through `at` (nearest nodes; unnamed states at their middle), as [len(x), len(y)]."""
    index = []
    for a in grid.axes:
        if a.name in axes:
            index.append(slice(None))
        else:
            value = at.get(a.name, (a.lo + a.hi) / 2)
            index.append(a.nearest(value))
    plane = values[tuple(index)]
    kept = [a.name for a in grid.axes if a.name in axes]
    return plane if kept == list(axes) else plane.T


def slice_figures(loaded, results: list, folder: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    if not results:
        return []
    folder.mkdir(parents=True, exist_ok=True)
    spec = loaded.base.spec
    slices = spec.report.slices or [_default_slice(results[0].variant.grid)]
    written = []
    for sl in slices:
        fig, ax = plt.subplots(figsize=(6.4, 4.8), dpi=110)
        handles = []
        first = results[0]
        grid = first.variant.grid
        xa, ya = grid.axis(sl.axes[0]), grid.axis(sl.axes[1])
        X, Y = np.meshgrid(xa.nodes, ya.nodes, indexing="ij")
        target = slice_of(first.target, grid, sl.axes, sl.at)
        ax.contourf(X, Y, target, levels=[target.min() - 1, 0], colors=["#bbbbbb"], alpha=0.6)
        handles.append(Patch(facecolor="#bbbbbb", alpha=0.6, label="failure set" if first.variant.spec.analysis.type != "brat" else "goal"))
        for i, r in enumerate(results):
            g = r.variant.grid
            mask = slice_of(r.failing.astype(float), g, sl.axes, sl.at)
            colour = PALETTE[i % len(PALETTE)]
            gx, gy = np.meshgrid(g.axis(sl.axes[0]).nodes, g.axis(sl.axes[1]).nodes, indexing="ij")
            if mask.any():
                ax.contourf(gx, gy, mask, levels=[0.5, 1.5], colors=[colour], alpha=0.25 if i == 0 else 0.0,
                            hatches=[HATCHES[i % len(HATCHES)]])
                ax.contour(gx, gy, mask, levels=[0.5], colors=[colour], linewidths=1.6)
            handles.append(Patch(facecolor=colour, alpha=0.35, hatch=HATCHES[i % len(HATCHES)], edgecolor=colour,
                                 label=f"{r.variant.name} tube ({r.volume_fraction:.1%} of grid)"))
        at_text = ", ".join(f"{n} = {v:g} {grid.axis(n).unit}".strip() for n, v in sl.at.items())
        ax.set_title(f"{spec.name}: failing states" + (f" at {at_text}" if at_text else ""))
        ax.set_xlabel(axis_label(xa))
        ax.set_ylabel(axis_label(ya))
        ax.legend(handles=handles, loc="upper right", fontsize=8, framealpha=0.9)
        fig.tight_layout()
        name = f"{sl.axes[0]}-{sl.axes[1]}" + "".join(f"_{n}{v:g}" for n, v in sl.at.items())
        path = folder / f"{name}.png"
        tmp = path.with_name(f".{path.name}.tmp.png")
        fig.savefig(tmp)
        plt.close(fig)
        tmp.replace(path)
        written.append(path)
    return written


def _default_slice(grid):
    from ..core.spec import SliceSpec

    return SliceSpec(axes=(grid.names[0], grid.names[1]))

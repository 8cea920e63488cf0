"""Failure modes: a set of failing grid cells grouped into connected regions (periodic axes wrapped),
and, where the sensor gives images, into clusters of what the camera saw.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from ..core.grid import Grid


@dataclass
class Mode:
    id: int
    cells: int
    fraction: float  # of the whole grid
    share: float  # of the set it was found in
    bbox: dict[str, tuple[float, float]]  # state -> (lo, hi), in state units; lo > hi wraps a periodic axis
    representative: dict[str, float]
    rep_index: tuple[int, ...]
    depth: float  # distance of the representative to the mode's edge, in cells
    extra: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"id": self.id, "cells": self.cells, "fraction_of_grid": self.fraction, "share_of_set": self.share,
                "bbox": {k: [float(a), float(b)] for k, (a, b) in self.bbox.items()},
                "representative": {k: float(x) for k, x in self.representative.items()},
                "representative_index": [int(i) for i in self.rep_index], "depth_cells": float(self.depth),
                **self.extra}


def label_periodic(mask: np.ndarray, periodic: tuple[bool, ...], connectivity: int = 1) -> tuple[np.ndarray, int]:
    """ndimage.label, with regions that touch across a periodic axis's seam merged. Labels 1..n."""
    mask = np.asarray(mask, bool)
    structure = ndimage.generate_binary_structure(mask.ndim, connectivity)
    labels, n = ndimage.label(mask, structure)
    if n == 0:
        return labels, 0
    parent = np.arange(n + 1)

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for d, per in enumerate(periodic):
        if not per or mask.shape[d] < 2:
            continue
        first = np.take(labels, 0, axis=d)
        last = np.take(labels, mask.shape[d] - 1, axis=d)
        both = (first > 0) & (last > 0)
        for a, b in set(zip(first[both].tolist(), last[both].tolist())):
            ra, rb = find(a), find(b)
            if ra != rb:
                parent[max(ra, rb)] = min(ra, rb)
    roots = np.array([find(i) for i in range(n + 1)])
    uniq = np.unique(roots[1:])
    renum = np.zeros(n + 1, dtype=labels.dtype)
    renum[1:] = np.searchsorted(uniq, roots[1:]) + 1
    return renum[labels], len(uniq)


def interior_distance(mask: np.ndarray, periodic: tuple[bool, ...]) -> np.ndarray:
    """Distance (in cells) of each cell of `mask` to the nearest cell outside it. Periodic axes wrap;
    beyond the edge of a non-periodic axis counts as outside."""
    pad = [(1, 1)] * mask.ndim
    padded = mask
    for d, per in enumerate(periodic):
        width = [(0, 0)] * mask.ndim
        width[d] = pad[d]
        padded = np.pad(padded, width, mode="wrap") if per else np.pad(padded, width, constant_values=False)
    dist = ndimage.distance_transform_edt(padded)
    return dist[tuple(slice(1, -1) for _ in range(mask.ndim))]


def _bbox(grid: Grid, idx: np.ndarray) -> dict[str, tuple[float, float]]:
    out = {}
    for d, a in enumerate(grid.axes):
        present = np.unique(idx[:, d])
        nodes = a.nodes
        if a.periodic and len(present) < a.points and len(present) > 1:
            # the smallest arc that holds every present index: cut at the largest gap
            gaps = np.diff(np.concatenate([present, [present[0] + a.points]]))
            cut = int(np.argmax(gaps))
            lo_i, hi_i = present[(cut + 1) % len(present)], present[cut]
            out[a.name] = (float(nodes[lo_i]), float(nodes[hi_i]))
        else:
            out[a.name] = (float(nodes[present.min()]), float(nodes[present.max()]))
    return out


def _most_interior(idx: np.ndarray, depth: np.ndarray, shape, periodic) -> tuple[int, ...]:
    """The deepest cell; among equally deep ones, the one nearest the region's centre (circular
    mean on periodic axes), so that a thin region gets a middle cell rather than an end."""
    best = np.flatnonzero(depth >= depth.max() - 1e-9)
    centre = np.empty(len(shape))
    for d, n in enumerate(shape):
        if periodic[d]:
            ang = idx[:, d] * 2 * np.pi / n
            centre[d] = (np.arctan2(np.sin(ang).mean(), np.cos(ang).mean()) * n / (2 * np.pi)) % n
        else:
            centre[d] = idx[:, d].mean()
    diff = np.abs(idx[best] - centre)
    for d, n in enumerate(shape):
        if periodic[d]:
            diff[:, d] = np.minimum(diff[:, d], n - diff[:, d])
    scale = np.array([max(n, 1) for n in shape], dtype=float)
    pick = best[int(np.argmin(((diff / scale) ** 2).sum(axis=1)))]
    return tuple(int(i) for i in idx[pick])


def connected_modes(mask: np.ndarray, grid: Grid, min_cells: int = 1, max_modes: int | None = None,
                    connectivity: int | None = None) -> tuple[list[Mode], np.ndarray]:
    """Connected regions of `mask`, largest first, as Modes, and the label array (0 = not in a mode;
    regions below min_cells or beyond max_modes keep label 0). Cells touching at a corner are
    connected by default (connectivity = ndim), so a diagonal strip on the grid is one mode."""
    labels, n = label_periodic(mask, grid.periodic, connectivity or mask.ndim)
    total = int(np.count_nonzero(mask))
    if n == 0:
        return [], labels
    sizes = np.bincount(labels.ravel(), minlength=n + 1)[1:]
    order = [i + 1 for i in np.argsort(-sizes, kind="stable") if sizes[i] >= min_cells]
    if max_modes is not None:
        order = order[:max_modes]
    out_labels = np.zeros_like(labels)
    modes = []
    boxes = ndimage.find_objects(labels)
    for new_id, lab in enumerate(order, start=1):
        # work inside the region's bounding box (one cell of margin; whole axis where it is periodic)
        box = tuple(slice(None) if per else slice(max(0, b.start - 1), min(n_, b.stop + 1))
                    for b, per, n_ in zip(boxes[lab - 1], grid.periodic, mask.shape))
        offset = np.array([b.start or 0 for b in box])
        sub = labels[box] == lab
        out_labels[box][sub] = new_id
        dist = interior_distance(sub, grid.periodic)
        idx = np.argwhere(sub)
        rep = tuple(int(i) for i in np.array(_most_interior(idx, dist[sub], sub.shape, grid.periodic)) + offset)
        idx = idx + offset
        region_size = mask.size
        cells = int(sub.sum())
        modes.append(Mode(
            id=new_id, cells=cells, fraction=cells / region_size, share=cells / max(total, 1),
            bbox=_bbox(grid, idx), representative={a.name: float(a.nodes[i]) for a, i in zip(grid.axes, rep)},
            rep_index=rep, depth=float(dist[tuple(np.array(rep) - offset)]),
        ))
    return modes, out_labels


# ---------------------------------------------------------------- image-based grouping

def image_features(observations: np.ndarray, policy=None, size: tuple[int, int] = (16, 32)) -> tuple[np.ndarray, str]:
    """One feature vector per observation: the policy's own `encode` output when it is a feature
    vector (8 to 4096 numbers per image; an encoder that returns only a few estimates says too little
    about the image), else grayscale pixels downsampled to `size` (rows, cols)."""
    if policy is not None:
        try:
            feats = np.asarray(policy.encode(observations), dtype=np.float64)
            feats = feats.reshape(feats.shape[0], -1)
            if 8 <= feats.shape[1] <= 4096 and np.all(np.isfinite(feats)):
                return feats, "policy features (encode)"
        except Exception:  # an encoder that wants something else: fall back to pixels
            pass
    obs = np.asarray(observations, dtype=np.float64)
    if obs.ndim == 4:
        obs = obs.mean(axis=-1)
    if obs.ndim != 3:
        return obs.reshape(obs.shape[0], -1), "observations"
    b, h, w = obs.shape
    rh, rw = max(1, h // size[0]), max(1, w // size[1])
    h2, w2 = (h // rh) * rh, (w // rw) * rw
    small = obs[:, :h2, :w2].reshape(b, h2 // rh, rh, w2 // rw, rw).mean(axis=(2, 4))
    return small.reshape(b, -1) / 255.0, f"pixels downsampled to {h2 // rh}x{w2 // rw}"


def pca(x: np.ndarray, dims: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Scores on the first `dims` principal components and the explained-variance ratios."""
    xc = x - x.mean(axis=0)
    u, s, _ = np.linalg.svd(xc, full_matrices=False)
    dims = max(1, min(dims, len(s)))
    var = s ** 2
    ratio = var[:dims] / var.sum() if var.sum() > 0 else np.zeros(dims)
    return u[:, :dims] * s[:dims], ratio


def silhouette(x: np.ndarray, labels: np.ndarray) -> float:
    """Mean silhouette (-1..1; higher = better separated); NaN with fewer than 2 groups."""
    uniq = np.unique(labels)
    if len(uniq) < 2 or len(uniq) >= len(labels):
        return float("nan")
    d = np.sqrt(((x[:, None, :] - x[None, :, :]) ** 2).sum(-1))
    s = np.zeros(len(x))
    for i in range(len(x)):
        same = labels == labels[i]
        if same.sum() <= 1:
            continue
        a = d[i, same].sum() / (same.sum() - 1)
        b = min(d[i, labels == other].mean() for other in uniq if other != labels[i])
        s[i] = (b - a) / max(a, b) if max(a, b) > 0 else 0.0
    return float(s.mean())


def kmeans(x: np.ndarray, k: int, seed: int = 0, restarts: int = 5) -> np.ndarray:
    from scipy.cluster.vq import kmeans2

    best, best_inertia = None, np.inf
    for r in range(restarts):
        centres, labels = kmeans2(x, k, minit="++", seed=seed + r)
        inertia = float(((x - centres[labels]) ** 2).sum())
        if inertia < best_inertia and len(np.unique(labels)) == k:
            best, best_inertia = labels, inertia
    return best if best is not None else labels


def cluster_images(features: np.ndarray, k_max: int = 5, seed: int = 0) -> dict:
    """k-means on the PCA scores, k picked by silhouette among 2..k_max."""
    n = features.shape[0]
    scores, ratio = pca(features, dims=min(8, max(1, n - 1)))
    if n < 4 or np.allclose(scores, 0):
        return {"k": 1, "labels": np.zeros(n, int), "silhouette": float("nan"), "scores": scores,
                "explained": ratio, "tried": {}}
    tried = {}
    best = None
    for k in range(2, min(k_max, n - 1) + 1):
        labels = kmeans(scores, k, seed)
        sil = silhouette(scores, labels)
        tried[k] = sil
        if best is None or (np.isfinite(sil) and sil > best[1]):
            best = (labels, sil, k)
    labels, sil, k = best
    return {"k": k, "labels": labels, "silhouette": sil, "scores": scores, "explained": ratio, "tried": tried}


def sample_cells(mask: np.ndarray, labels: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """Up to n flat indices of `mask`, spread over the labelled regions in proportion to size (every
    region gets at least 2 where it has them)."""
    rng = np.random.default_rng(seed)
    flat = np.flatnonzero(mask)
    if len(flat) <= n:
        return flat
    lab = labels.ravel()[flat]
    chosen = []
    for value in np.unique(lab):
        members = flat[lab == value]
        take = max(2, int(round(n * len(members) / len(flat))))
        chosen.append(rng.choice(members, size=min(take, len(members)), replace=False))
    out = np.concatenate(chosen)
    if len(out) > n:
        out = rng.choice(out, size=n, replace=False)
    return np.sort(out)

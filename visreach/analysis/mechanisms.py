"""A failure mode split by mechanism: one connected region of failing states can hold failures with
different causes (TaxiNet's morning mode 1: the runway edge heading out, and the exit taxiway taken
for the runway near py 200). Each is explained on its own.

A seeded sample of the mode's cells is rendered with the failing variant's sensor and described by
what the policy's error there depends on: where the sensor has scene parts, the share of the error
that removing each part from the scene takes away (so samples group by which part misleads the
policy); else the images' features (modes.image_features). k-means on those vectors, k picked by
silhouette (modes.cluster_images); the mode is split when the clusters separate well
(MIN_SILHOUETTE), none is a sliver (MIN_SHARE) and, with scene parts, they are misled by different
parts. A reach-avoid mode is first split by where it fails: the failing loop is rolled out from the
samples, and where at least two obstacles (the set's named parts) each take MIN_SHARE of the crashes,
each such crash site is a sub-mode (the indoor office's one large mode: the glass sill, the cabinet,
the corridor wall...); else it goes on to the scene parts. Each sub-mode's cells are the mode's cells
nearest its samples; its start is the first of its samples deepest inside those cells where the
failing variant's rollout fails and the reference's succeeds.
"""

from __future__ import annotations

import string
from collections import Counter
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from .attribution import policy_error
from .data import estimate_map
from .modes import Mode, _bbox, cluster_images, image_features, interior_distance, sample_cells, silhouette
from .parts import CountedParts, scene_parts_of, visible_pixels
from .trajectories import DEFAULT_DT, is_image

SAMPLES = 48  # cells rendered per mode (a mechanism in a tenth of a mode gets about 5)
MIN_SILHOUETTE = 0.25  # the clusters must separate at least this well (-1..1)
MIN_SHARE = 0.08  # and each hold at least this share of the samples
TRIES = 2  # start states tried per sub-mode to confirm it
WEAK = 0.1  # a part whose removal takes less than this share of the error off does not mislead
MAX_SITES = 4  # a reach-avoid mode is split into at most this many crash sites (the most common)
SITES = "the obstacle each sample's failing rollout ends on"


@dataclass(frozen=True)
class SubMode:
    letter: str
    samples: int
    cells: int  # the mode's cells nearest this sub-mode's samples
    bbox: dict[str, tuple[float, float]]
    start: dict[str, float]  # the confirming start, else the deepest sample
    starts: tuple[dict, ...]  # the samples tried, deepest first
    confirmed: bool
    trait: str  # what sets its samples apart, in words
    part: str | None  # the part whose removal cuts its error most (scene parts only)

    def as_mode(self, mode: Mode) -> Mode:
        """The sub-mode as a Mode for the explanation (which starts from its `start`)."""
        return Mode(id=mode.id, cells=self.cells, fraction=mode.fraction * self.cells / max(mode.cells, 1),
                    share=mode.share * self.cells / max(mode.cells, 1), bbox=self.bbox,
                    representative=dict(self.start), rep_index=mode.rep_index, depth=mode.depth,
                    extra={"submode": self.letter})

    def to_json(self) -> dict:
        return {"submode": self.letter, "samples": self.samples, "cells": self.cells,
                "bbox": {k: [float(a), float(b)] for k, (a, b) in self.bbox.items()},
                "start": self.start, "starts": list(self.starts), "confirmed": self.confirmed,
                "trait": self.trait, "part": self.part}

    @classmethod
    def from_json(cls, j: dict) -> "SubMode":
        return cls(j["submode"], j["samples"], j["cells"], {k: tuple(v) for k, v in j["bbox"].items()}, j["start"],
                   tuple(j["starts"]), j["confirmed"], j["trait"], j.get("part"))


@dataclass(frozen=True)
class Split:
    mode: int
    representative: dict[str, float]  # the mode's: a stored split belongs to the mode with this one
    split: bool
    reason: str  # why it is split, or why not
    samples: int
    features: str
    k: int
    silhouette: float | None
    submodes: tuple[SubMode, ...]
    renders: int
    key: str = ""

    def to_json(self) -> dict:
        return {"mode": self.mode, "representative": self.representative, "split": self.split, "reason": self.reason,
                "samples": self.samples, "features": self.features, "k": self.k, "silhouette": self.silhouette,
                "submodes": [s.to_json() for s in self.submodes], "renders": self.renders, "key": self.key}

    @classmethod
    def from_json(cls, j: dict) -> "Split":
        return cls(j["mode"], j["representative"], j["split"], j["reason"], j["samples"], j["features"], j["k"],
                   j["silhouette"], tuple(SubMode.from_json(s) for s in j["submodes"]), j["renders"], j.get("key", ""))


def _not_split(mode: Mode, reason: str, renders: int = 0, samples: int = 0, features: str = "", k: int = 1,
               sil: float | None = None) -> Split:
    return Split(mode.id, dict(mode.representative), False, reason, samples, features, k, sil, (), renders)


def cost(parts: int, samples: int = SAMPLES, k: int = 3, steps: int = 80) -> int:
    """An upper bound of the renders a split costs: the samples with each part removed, and the
    confirming rollouts."""
    return samples * (parts + 2) + k * TRIES * steps


def split_mode(fs, mode: Mode, datas: dict, loops, max_renders: float, seed: int = 0, dt: float = DEFAULT_DT,
               samples: int = SAMPLES, log=print) -> Split:
    """The mode's split by mechanism (or why it is not split), within `max_renders` renders; `loops`:
    failures.Loops."""
    actual = datas[fs.actual]
    loop, counter = loops.get(fs.actual)
    loop_r, _ = loops.get(fs.reference)
    before = loops.renders()
    inside = fs.labels == mode.id
    flat = sample_cells(inside, inside.astype(int), samples, seed)
    if len(flat) < 8:
        return _not_split(mode, f"too few cells to split ({len(flat)})")
    raw = scene_parts_of(loop.sensor)
    n_parts = len(raw.removable) if raw is not None else 0
    steps = int(np.ceil(actual.variant.spec.analysis.horizon / dt - 1e-9))
    if cost(n_parts, len(flat), 3, steps) > max_renders:
        return _not_split(mode, f"not tried: it would cost up to {cost(n_parts, len(flat), 3, steps)} renders, more "
                          f"than the {int(max_renders)} of the budget left to it")
    grid = fs.grid
    idx = np.stack(np.unravel_index(flat, inside.shape), axis=1)
    states = np.stack([grid.coordinates[d][idx[:, d]] for d in range(grid.ndim)], axis=1)
    pose = states[:, loop.pose_index]
    crash_note = ""
    if actual.variant.spec.analysis.type == "brat":  # a reach-avoid loop fails where it crashes: split by site first
        by_site = _by_crash_site(loop, states, actual.variant, dt, max_renders)
        if by_site is not None and by_site.why is None:
            k = len(by_site.traits)
            subs = _submodes(grid, inside, idx[by_site.keep], states[by_site.keep], by_site.labels, k, by_site.traits,
                             loop, loop_r, actual.variant, dt)
            reason = (f"{k} crash sites: the failing loop's rollouts from the {len(flat)} samples end on different "
                      "obstacles: " + "; ".join(f"{s.letter}: {s.trait}" for s in subs))
            log(f"explain: {fs.actual} M{mode.id}: split into {k} sub-modes ({reason})")
            return Split(mode.id, dict(mode.representative), True, reason, len(flat), SITES, k, None, tuple(subs),
                         loops.renders() - before)
        if by_site is not None:
            crash_note = f"; {by_site.why}"
            max_renders -= loops.renders() - before
            if cost(n_parts, len(flat), 3, steps) > max_renders:
                return _not_split(mode, f"{by_site.why}; the scene-parts split not tried: the budget left to it is "
                                  "spent", loops.renders() - before, len(flat), SITES)
    images = np.asarray(counter.observe(pose))
    if not is_image(images[0]):
        return _not_split(mode, "the sensor gives no images" + crash_note, loops.renders() - before)
    tops = None
    if raw is not None:
        feats, names, how = _part_cuts(CountedParts(raw, counter), images, pose, states, loop, loop_r, actual)
        tops = names
    else:
        feats, how = image_features(images, loop.policy)
    res = cluster_images(feats, k_max=3, seed=seed)
    labels, k, sil = res["labels"], int(res["k"]), res["silhouette"]
    if tops is not None and k > 1:
        # clusters misled by the same part are one mechanism: merged, and the silhouette taken again
        by_part = [_trait(feats[labels == c], tops)[1] for c in range(k)]
        names = sorted(set(by_part), key=lambda p: (p is None, str(p)))
        labels = np.array([names.index(by_part[c]) for c in labels])
        k = len(names)
        sil = silhouette(res["scores"], labels) if k > 1 else float("nan")
    sil_j = float(sil) if np.isfinite(sil) else None
    shares = np.bincount(labels, minlength=k) / len(labels)
    traits = [_trait(feats[labels == c], tops) for c in range(k)]
    why = None
    if k < 2 and tops is not None:
        why = "one mechanism: every cluster of the samples is misled by the same part (or by none)"
    elif k < 2 or sil_j is None or sil_j < MIN_SILHOUETTE:
        why = (f"one mechanism: the samples do not separate (best silhouette {sil_j if sil_j is not None else 'n/a'}"
               f"{'' if sil_j is None else f' at k={k}'}, needs {MIN_SILHOUETTE})")
    elif shares.min() < MIN_SHARE:
        why = f"one mechanism: a cluster holds only {shares.min():.0%} of the samples (needs {MIN_SHARE:.0%})"
    if why is not None:
        return _not_split(mode, why + crash_note, loops.renders() - before, len(flat), how, k, sil_j)
    subs = _submodes(grid, inside, idx, states, labels, k, traits, loop, loop_r, actual.variant, dt)
    reason = (f"{k} mechanisms: the samples' {how} fall into {k} clusters (silhouette {sil_j:.2f}): "
              + "; ".join(f"{s.letter}: {s.trait}" for s in subs))
    log(f"explain: {fs.actual} M{mode.id}: split into {k} sub-modes ({reason})")
    return Split(mode.id, dict(mode.representative), True, reason, len(flat), how, k, sil_j, tuple(subs),
                 loops.renders() - before)


def _submodes(grid, inside, idx, states, labels, k, traits, loop, loop_r, variant, dt) -> list[SubMode]:
    """The sub-modes of a mode whose samples (grid indices `idx`, `states`) fall into k groups `labels`:
    each of the mode's cells goes to the group of its nearest sample; each is confirmed from its
    samples deepest inside its own cells, largest sub-mode first (lettered a, b...)."""
    cells = np.argwhere(inside)
    near = _nearest(cells, idx, grid)
    subs, starts = [], []
    for c in range(k):
        # its starts: its samples deepest inside its own cells (away from the other mechanisms, whose
        # failures a rollout from the seam may end in)
        mine = np.zeros(inside.shape, bool)
        mine[tuple(cells[labels[near] == c].T)] = True
        depth = interior_distance(mine, grid.periodic)[tuple(idx.T)]
        own = np.flatnonzero(labels == c)
        order = own[np.argsort(-depth[own], kind="stable")][:TRIES]
        starts.append([{a.name: float(states[i, d]) for d, a in enumerate(grid.axes)} for i in order])
    confirmed = _confirm(loop, loop_r, [s for group in starts for s in group], variant, dt)
    at = 0
    for c in range(k):
        tried = starts[c]
        hits = confirmed[at:at + len(tried)]
        at += len(tried)
        first = int(np.argmax(hits)) if hits.any() else 0
        mine = cells[labels[near] == c]
        trait, part = traits[c]
        subs.append(SubMode(string.ascii_lowercase[c], int((labels == c).sum()), int(len(mine)),
                            _bbox(grid, mine) if len(mine) else {}, tried[first], tuple(tried), bool(hits.any()),
                            trait, part))
    subs.sort(key=lambda s: -s.cells)
    return [replace(s, letter=string.ascii_lowercase[i]) for i, s in enumerate(subs)]


class Sites(NamedTuple):
    """The samples kept (those that crash on a common site), each one's site index, each site's trait;
    `why`: why the mode is not split by site (then the rest is None)."""

    keep: np.ndarray | None
    labels: np.ndarray | None
    traits: list | None
    why: str | None = None


def _by_crash_site(loop, states: np.ndarray, variant, dt: float, max_renders: float) -> Sites | None:
    """For a reach-avoid mode, its samples grouped by the obstacle their failing rollouts crash on: the
    (up to MAX_SITES) ones that at least MIN_SHARE of them hit, with a reason where fewer than two are
    that common; None where the obstacle set names no parts or the budget cannot pay for the rollouts."""
    if not loop.sets.names_parts():
        return None
    horizon = variant.spec.analysis.horizon
    if len(states) * int(np.ceil(horizon / dt - 1e-9)) > max_renders:
        return None
    site = loop.sets.hits(loop.rollout(states, horizon, dt, hold=True, live_only=True))
    counts = Counter(p for p in site if p is not None)
    n = len(states)
    big = [p for p, c in counts.most_common(MAX_SITES) if c / n >= MIN_SHARE]
    if len(big) < 2:
        said = ", ".join(f"{p} {c}" for p, c in counts.most_common(3))
        return Sites(None, None, None, f"one crash site: of the failing loop's rollouts from the {n} samples, "
                     f"{sum(counts.values())} crash ({said or 'none'}), fewer than two sites with {MIN_SHARE:.0%} "
                     "of them")
    keep = np.array([p in big for p in site])
    labels = np.array([big.index(p) for p in site if p in big])
    return Sites(keep, labels, [(f"the failing loop hits the {p} ({counts[p]} of {n} samples)", None) for p in big])


def _part_cuts(parts, images, pose, states, loop, loop_r, data) -> tuple[np.ndarray, list[str], str]:
    """Per sample, the share of the policy's error that removing each part (in view somewhere) takes off."""
    error = policy_error(loop.policy, estimate_map(data), data.grid)
    u_ref = loop_r.control(states)
    base = error(images, states, u_ref)
    labels = np.asarray(parts.segment(pose))
    h, w = labels.shape[1:3]
    shown = [p for p in parts.removable
             if (labels == parts.names.index(p)).sum(axis=(1, 2)).max() >= visible_pixels(h, w)]
    cuts = np.zeros((len(images), len(shown)))
    for j, p in enumerate(shown):
        cuts[:, j] = (base - error(np.asarray(parts.observe_without(pose, (p,))), states, u_ref)) / np.maximum(base, 1e-9)
    return np.clip(cuts, -1.0, 1.0), shown, "shares of the policy's error taken off by removing each scene part"


def _trait(feats: np.ndarray, names: list[str] | None) -> tuple[str, str | None]:
    if names is None:
        return "images unlike the other sub-modes' (image clusters)", None
    mean = feats.mean(axis=0)
    j = int(np.argmax(mean))
    if mean[j] < WEAK:
        return f"no part's removal takes much of the error off (at most {max(mean[j], 0):.0%})", None
    return f"removing the {names[j]} takes {mean[j]:.0%} of the error off", names[j]


def _nearest(cells: np.ndarray, samples: np.ndarray, grid) -> np.ndarray:
    """For each cell [C, d] the index of its nearest sample [S, d], in cells (periodic axes wrap)."""
    out = np.empty(len(cells), int)
    shape = np.array(grid.shape)
    per = np.array(grid.periodic)
    for s in range(0, len(cells), 4096):
        d = np.abs(cells[s:s + 4096, None, :] - samples[None, :, :]).astype(float)
        d = np.where(per, np.minimum(d, shape - d), d)
        out[s:s + 4096] = np.argmin((d ** 2).sum(-1), axis=1)
    return out


def _confirm(loop, loop_r, starts: list[dict], variant, dt: float) -> np.ndarray:
    """Whether each start fails with the failing variant and succeeds with the reference (one batched
    rollout per variant; the ended rollouts render no more)."""
    x0 = np.array([[s[n] for n in variant.system.states] for s in starts])
    horizon = variant.spec.analysis.horizon
    fails = loop.rollout(x0, horizon, dt, hold=True, live_only=True).failed
    safe = ~loop_r.rollout(x0, horizon, dt, hold=True, live_only=True).failed
    return np.asarray(fails & safe, bool)

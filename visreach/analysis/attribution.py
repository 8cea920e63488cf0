"""Occlusion sensitivity: which pixels of a camera image the policy's error depends on.

A patch slides over the image and is filled with a neutral replacement (the median colour of the
pixels around it, a blur of the image, or the same pixels of the reference variant's image). All
occluded copies of one frame go through the policy in one `encode`. The map holds, per pixel, how
much occluding it reduces the policy's error (positive: the pixels push the policy wrong).

The policy's error is its state-estimate error where it reports estimates (each estimate's error
divided by its state's grid span, so metres and degrees add up), else the distance of its control
from the reference controller's control at the same state.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np
from scipy import ndimage

from .perturb import Rect

FILLS = ("background", "blur", "reference")


def iou(a: Rect, b: Rect) -> float:
    ix = max(0, min(a.x1, b.x1) - max(a.x0, b.x0))
    iy = max(0, min(a.y1, b.y1) - max(a.y0, b.y0))
    inter = ix * iy
    union = (a.x1 - a.x0) * (a.y1 - a.y0) + (b.x1 - b.x0) * (b.y1 - b.y0) - inter
    return inter / union if union > 0 else 0.0


def rect_json(r: Rect) -> list[int]:
    return [int(r.x0), int(r.y0), int(r.x1), int(r.y1)]


@dataclass(frozen=True)
class PolicyError:
    """The policy's error on a batch of images at known true states and reference controls."""

    policy: object
    estimates: Mapping[str, int]  # diagnostic -> column of the state it estimates
    spans: Mapping[str, float]  # diagnostic -> grid span of that state

    @property
    def kind(self) -> str:
        return "estimate error" if self.estimates else "control distance from the reference"

    def __call__(self, images: np.ndarray, states: np.ndarray, u_ref: np.ndarray) -> np.ndarray:
        action = self.policy.act(self.policy.encode(images), states)
        if self.estimates:
            err = np.zeros(len(images))
            for diag, col in self.estimates.items():
                est = np.asarray(action.diagnostics[diag], dtype=np.float64).reshape(-1)
                err += np.abs(est - states[:, col]) / self.spans[diag]
            return err
        u = np.asarray(action.controls, dtype=np.float64).reshape(len(images), -1)
        return np.linalg.norm(u - u_ref.reshape(len(images), -1), axis=1)

    def parts(self, images: np.ndarray, states: np.ndarray) -> dict[str, np.ndarray]:
        """Each estimate's signed error in its state's unit (empty without estimates)."""
        if not self.estimates:
            return {}
        action = self.policy.act(self.policy.encode(images), states)
        return {d: np.asarray(action.diagnostics[d], dtype=np.float64).reshape(-1) - states[:, c]
                for d, c in self.estimates.items()}


def policy_error(policy, estimate_map: Mapping[str, str], grid) -> PolicyError:
    names = list(grid.names)
    est = {d: names.index(s) for d, s in estimate_map.items() if s in names}
    spans = {d: max(grid.axis(s).hi - grid.axis(s).lo, 1e-12) for d, s in estimate_map.items() if s in names}
    return PolicyError(policy, est, spans)


class Filler:
    """The neutral replacement of a box: `content(images, box, reference)` -> float pixels of the box."""

    def __init__(self, kind: str, patch: int):
        if kind not in FILLS:
            raise ValueError(kind)
        self.kind, self.patch = kind, patch
        self._blurred: dict[int, np.ndarray] = {}

    def prepare(self, images: np.ndarray) -> np.ndarray | None:
        """Per-batch source for blur (the blurred images); None otherwise."""
        if self.kind != "blur":
            return None
        sigma = (0, self.patch / 2.0, self.patch / 2.0) + ((0,) if images.ndim == 4 else ())
        return ndimage.gaussian_filter(images.astype(np.float64), sigma=sigma, mode="nearest")

    def content(self, images: np.ndarray, box: Rect, source: np.ndarray | None) -> np.ndarray:
        h, w = images.shape[1:3]
        ys, xs = box.clip(h, w)
        if self.kind in ("blur", "reference"):
            return source[:, ys, xs].astype(np.float64)
        margin = max(2, self.patch // 4)
        ring = np.zeros((h, w), bool)
        ring[max(0, ys.start - margin):min(h, ys.stop + margin), max(0, xs.start - margin):min(w, xs.stop + margin)] = True
        ring[ys, xs] = False
        if not ring.any():
            ring[:] = True
        colour = np.median(images[:, ring].astype(np.float64), axis=1)  # [B] or [B, C]
        block = images[:, ys, xs]
        return np.broadcast_to(colour.reshape((len(images),) + (1, 1) + colour.shape[1:]), block.shape).astype(np.float64)


def paint(images: np.ndarray, box: Rect, content: np.ndarray, weight: float = 1.0) -> np.ndarray:
    """images with the box replaced by `content` at blend weight `weight` (1: fully replaced)."""
    out = np.array(images, copy=True)
    ys, xs = box.clip(out.shape[1], out.shape[2])
    mixed = (1.0 - weight) * out[:, ys, xs].astype(np.float64) + weight * content
    out[:, ys, xs] = np.clip(np.round(mixed), 0, 255).astype(out.dtype) if out.dtype == np.uint8 else mixed
    return out


def boxes(h: int, w: int, patch: int, stride: int) -> list[Rect]:
    ys = list(range(0, max(1, h - patch) + 1, stride))
    xs = list(range(0, max(1, w - patch) + 1, stride))
    if ys[-1] + patch < h:
        ys.append(h - patch)
    if xs[-1] + patch < w:
        xs.append(w - patch)
    return [Rect(x, y, min(w, x + patch), min(h, y + patch)) for y in ys for x in xs]


@dataclass
class FrameMap:
    step: int
    base_error: float
    map: np.ndarray  # [H, W] error reduction per pixel (mean over the patches covering it)
    reductions: np.ndarray  # [len(boxes)] error reduction of each patch position
    best_box: Rect
    best_reduction: float


def occluded(images: np.ndarray, box: Rect, filler: Filler, source: np.ndarray | None, weight: float = 1.0):
    return paint(images, box, filler.content(images, box, source), weight)


def occlusion_map(image: np.ndarray, state: np.ndarray, u_ref: np.ndarray, error: PolicyError, filler: Filler,
                  cand: list[Rect], reference: np.ndarray | None = None, step: int = 0,
                  chunk: int = 256) -> FrameMap:
    """One frame's map: every patch position occluded, the copies through the policy in batches."""
    img = np.asarray(image)[None]
    h, w = img.shape[1:3]
    source = reference[None] if filler.kind == "reference" else filler.prepare(img)
    base = float(error(img, state[None], u_ref[None])[0])
    reductions = np.empty(len(cand))
    for start in range(0, len(cand), chunk):
        batch = np.concatenate([occluded(img, b, filler, source) for b in cand[start:start + chunk]])
        n = len(batch)
        reductions[start:start + n] = base - error(batch, np.repeat(state[None], n, 0), np.repeat(u_ref[None], n, 0))
    total = np.zeros((h, w))
    count = np.zeros((h, w))
    for b, r in zip(cand, reductions):
        ys, xs = b.clip(h, w)
        total[ys, xs] += r
        count[ys, xs] += 1
    best = int(np.argmax(reductions))
    return FrameMap(step, base, total / np.maximum(count, 1), reductions, cand[best], float(reductions[best]))


@dataclass(frozen=True)
class Frames:
    """The frames an explanation works on, with what the policy's error needs at each."""

    images: np.ndarray
    states: np.ndarray
    u_ref: np.ndarray
    sources: np.ndarray | None  # the fill's source images (blur, reference), or None

    def errors(self, error: PolicyError, box: Rect | None = None, filler: Filler | None = None,
               weight: float = 1.0) -> np.ndarray:
        images = self.images if box is None else occluded(self.images, box, filler, self.sources, weight)
        return error(images, self.states, self.u_ref)


def fit_region(seed: Rect, frames: Frames, error: PolicyError, filler: Filler, step: int, tol: float,
               max_fraction: float = 0.5) -> tuple[Rect, float, int]:
    """The box around the most sensitive patch that explains its effect: first grown one side at a
    time by `step` pixels while that cuts the summed error by more than `tol` (a small patch inside a
    large bright object is filled with the object's own colour, so an object is found by growing a box
    over it), then shrunk one side at a time while it keeps all but `tol` of the best cut (a large
    patch that covers the object and its surroundings is tightened to the object).
    Returns the box, its summed error reduction and the number of policy evaluations."""
    h, w = frames.images.shape[1:3]
    n = len(frames.images)
    base = float(frames.errors(error).sum())
    evals = [2 * n]

    def cut(box: Rect) -> float:
        evals[0] += n
        return base - float(frames.errors(error, box, filler).sum())

    def best_of(tries):
        scored = [(cut(t), (t.x0, t.y0, t.x1, t.y1), t) for t in tries]
        return max(scored, key=lambda s: (s[0], s[1])) if scored else None

    box, best = seed, base - float(frames.errors(error, seed, filler).sum())
    while True:
        tries = [t for t in {Rect(max(0, box.x0 - step), box.y0, box.x1, box.y1),
                             Rect(box.x0, box.y0, min(w, box.x1 + step), box.y1),
                             Rect(box.x0, max(0, box.y0 - step), box.x1, box.y1),
                             Rect(box.x0, box.y0, box.x1, min(h, box.y1 + step))}
                 if t != box and (t.x1 - t.x0) * (t.y1 - t.y0) <= max_fraction * h * w]
        got = best_of(tries)
        if got is None or got[0] - best <= tol:
            break
        best, _, box = got
    peak = best
    while True:
        tries = [t for t in {Rect(box.x0 + step, box.y0, box.x1, box.y1), Rect(box.x0, box.y0, box.x1 - step, box.y1),
                             Rect(box.x0, box.y0 + step, box.x1, box.y1), Rect(box.x0, box.y0, box.x1, box.y1 - step)}
                 if t.x1 - t.x0 >= step and t.y1 - t.y0 >= step]
        got = best_of(tries)
        if got is None or got[0] < peak - tol:
            break
        best, _, box = got
    return box, best, evals[0]


def control_box(region: Rect, h: int, w: int, seed: int, tries: int = 64) -> Rect | None:
    """A box of the region's size elsewhere in the image (seeded), not overlapping it: the control
    experiment that tells a cause from a policy that any occlusion of that size would rescue."""
    rng = np.random.default_rng(seed)
    bw, bh = region.x1 - region.x0, region.y1 - region.y0
    if bw >= w or bh >= h:
        return None
    for _ in range(tries):
        x, y = int(rng.integers(0, w - bw + 1)), int(rng.integers(0, h - bh + 1))
        r = Rect(x, y, x + bw, y + bh)
        if iou(r, region) == 0.0 and (r.x1 <= region.x0 or r.x0 >= region.x1 or r.y1 <= region.y0 or r.y0 >= region.y1):
            return r
    return None


def pick_frames(departure: np.ndarray, k: int) -> list[int]:
    """The k steps where the policy departs most from the reference, at least a few steps apart."""
    n = len(departure)
    gap = max(1, n // (3 * max(k, 1)))
    chosen: list[int] = []
    for i in np.argsort(-departure, kind="stable"):
        if all(abs(int(i) - j) >= gap for j in chosen):
            chosen.append(int(i))
        if len(chosen) == k:
            break
    return sorted(chosen)

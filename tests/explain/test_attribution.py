"""Occlusion maps and the fitted region on single images, against policies whose cause is known."""

import numpy as np
import pytest

from visreach.analysis.attribution import (Filler, Frames, boxes, control_box, fit_region, iou, occlusion_map,
                                           pick_frames)
from visreach.analysis.perturb import Rect
from visreach.core.contracts import Action

H, W, BLOCK = 64, 128, 16
SQUARE = Rect(84, 18, 104, 38)


class BlockMaxPolicy:
    """Estimates px from the centroid of each 16x16 block's brightest pixel, as TinyTaxiNet's
    preprocessing keeps a block's brightest pixels: occluding part of a bright square changes nothing."""

    def encode(self, images):
        g = np.asarray(images, np.float64).mean(axis=-1)
        blocks = g.reshape(len(g), H // BLOCK, BLOCK, W // BLOCK, BLOCK).max(axis=(2, 4)) - 40
        weight = np.clip(blocks, 0, None).sum(axis=1)
        centres = (np.arange(W // BLOCK) + 0.5) * BLOCK
        return ((weight * centres).sum(axis=1) / np.maximum(weight.sum(axis=1), 1e-9) - W / 2)[:, None] / 4

    def act(self, features, states):
        return Action(-features[:, :1], {"cte": features[:, 0].copy()})


class Error:
    estimates = {"cte": 0}
    kind = "estimate error"

    def __init__(self, policy):
        self.policy = policy

    def __call__(self, images, states, u_ref):
        return np.abs(self.policy.encode(images)[:, 0] - states[:, 0])


def scene(square: bool = True) -> np.ndarray:
    img = np.full((H, W, 3), 40, np.uint8)
    img[:, 62:66] = 200  # the centreline, at px = 0
    if square:
        img[SQUARE.y0:SQUARE.y1, SQUARE.x0:SQUARE.x1] = 255
    return img


@pytest.mark.parametrize("fill", ["background", "blur"])
def test_the_fitted_region_is_the_square_despite_block_maxima(fill):
    img, state, u_ref = scene(), np.zeros(3), np.zeros(1)
    error = Error(BlockMaxPolicy())
    filler = Filler(fill, 8)
    cand = [b for k in (1, 2, 4) for b in boxes(H, W, 8 * k, 4 * k)]
    fm = occlusion_map(img, state, u_ref, error, filler, cand)
    assert fm.base_error > 3  # the square drags the estimate by metres
    small = [i for i, b in enumerate(cand) if b.x1 - b.x0 == 8]
    # no single small patch inside the square moves the estimate: the block keeps its maximum
    inside = [i for i in small if cand[i].x0 >= SQUARE.x0 + 4 and cand[i].x1 <= SQUARE.x1 - 4
              and cand[i].y0 >= SQUARE.y0 + 4 and cand[i].y1 <= SQUARE.y1 - 4]
    assert inside and all(abs(fm.reductions[i]) < 1e-9 for i in inside)
    frames = Frames(img[None], state[None], u_ref[None], filler.prepare(img[None]))
    region, cut, evals = fit_region(cand[int(np.argmax(fm.reductions))], frames, error, filler, 4,
                                    tol=0.02 * fm.reductions.max())
    assert iou(region, SQUARE) >= 0.5, region
    assert evals > 0
    # the median colour around the box removes the square; a blur only dims it
    assert cut > (0.9 if fill == "background" else 0.02) * fm.base_error


def test_no_patch_helps_when_the_estimate_is_right():
    img = scene(square=False)
    error = Error(BlockMaxPolicy())
    fm = occlusion_map(img, np.zeros(3), np.zeros(1), error, Filler("background", 8), boxes(H, W, 8, 4))
    assert fm.base_error < 1e-9 and fm.reductions.max() <= 1e-9


def test_the_control_box_is_elsewhere_and_seeded():
    a = control_box(SQUARE, H, W, seed=3)
    assert a == control_box(SQUARE, H, W, seed=3)
    assert iou(a, SQUARE) == 0 and (a.x1 - a.x0, a.y1 - a.y0) == (20, 20)
    assert control_box(Rect(0, 0, W, H), H, W, seed=0) is None


def test_frames_are_the_largest_departures_spread_out():
    d = np.zeros(36)
    d[[5, 6, 15, 30]] = [9, 8.9, 5, 7]  # 6 is next to 5: a frame a few steps away says more
    assert pick_frames(d, 3) == [5, 15, 30]

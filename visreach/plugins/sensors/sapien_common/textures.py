"""Procedural texture building blocks (numpy): tileable value noise and linear RGBA uint8 images."""

from __future__ import annotations

import numpy as np


def _tileable_noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """Smooth value noise in [0, 1] on a size x size tile that wraps at its edges."""
    grid = rng.random((cells, cells))
    t = np.arange(size) * cells / size
    i0 = np.floor(t).astype(int)
    f = t - i0
    f = f * f * (3 - 2 * f)
    i1 = (i0 + 1) % cells
    rows0, rows1 = grid[i0], grid[i1]  # [size, cells]
    rows = rows0 * (1 - f)[:, None] + rows1 * f[:, None]
    out = rows[:, i0] * (1 - f)[None, :] + rows[:, i1] * f[None, :]
    return out


def fractal_noise(rng: np.random.Generator, size: int, octaves=((4, 0.5), (16, 0.3), (64, 0.2))) -> np.ndarray:
    out = np.zeros((size, size))
    for cells, amp in octaves:
        out += amp * _tileable_noise(rng, size, cells)
    return out / sum(a for _, a in octaves)


def rgba(rgb: np.ndarray) -> np.ndarray:
    """Linear RGB [H, W, 3] in [0, 1] (clipped) -> opaque RGBA uint8 [H, W, 4]."""
    rgb = np.clip(rgb, 0.0, 1.0)
    a = np.ones(rgb.shape[:2] + (1,))
    return np.round(np.concatenate([rgb, a], axis=2) * 255).astype(np.uint8)

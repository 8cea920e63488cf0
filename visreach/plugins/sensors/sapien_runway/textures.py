"""Procedural, seeded, tileable textures made with numpy (linear RGBA uint8 arrays)."""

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


def _rgba(rgb: np.ndarray) -> np.ndarray:
    rgb = np.clip(rgb, 0.0, 1.0)
    a = np.ones(rgb.shape[:2] + (1,))
    return np.round(np.concatenate([rgb, a], axis=2) * 255).astype(np.uint8)


def asphalt(seed: int, size: int = 256) -> np.ndarray:
    """Dark grey asphalt: broad patches plus fine grain; linear albedo about 0.1-0.2."""
    rng = np.random.default_rng([seed, 1])
    patches = fractal_noise(rng, size)
    grain = rng.random((size, size))
    v = 0.135 + 0.06 * (patches - 0.5) + 0.035 * (grain - 0.5)
    rgb = np.stack([v, v * 0.99, v * 0.97], axis=2)
    return _rgba(rgb)


def grass(seed: int, size: int = 256) -> np.ndarray:
    """Green-brown grass: patches of different greens plus grain; linear albedo."""
    rng = np.random.default_rng([seed, 2])
    patches = fractal_noise(rng, size)
    tint = fractal_noise(rng, size, octaves=((3, 0.7), (9, 0.3)))
    grain = rng.random((size, size))
    g = 0.16 + 0.07 * (patches - 0.5) + 0.04 * (grain - 0.5)
    r = g * (0.42 + 0.25 * tint)
    b = g * 0.22
    return _rgba(np.stack([r, g, b], axis=2))

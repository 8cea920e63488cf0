"""Procedural, seeded, tileable textures made with numpy (linear RGBA uint8 arrays)."""

from __future__ import annotations

import numpy as np

from ..sapien_common.textures import fractal_noise, rgba


def asphalt(seed: int, size: int = 256) -> np.ndarray:
    """Dark grey asphalt: broad patches plus fine grain; linear albedo about 0.1-0.2."""
    rng = np.random.default_rng([seed, 1])
    patches = fractal_noise(rng, size)
    grain = rng.random((size, size))
    v = 0.135 + 0.06 * (patches - 0.5) + 0.035 * (grain - 0.5)
    rgb = np.stack([v, v * 0.99, v * 0.97], axis=2)
    return rgba(rgb)


def grass(seed: int, size: int = 256) -> np.ndarray:
    """Green-brown grass: patches of different greens plus grain; linear albedo."""
    rng = np.random.default_rng([seed, 2])
    patches = fractal_noise(rng, size)
    tint = fractal_noise(rng, size, octaves=((3, 0.7), (9, 0.3)))
    grain = rng.random((size, size))
    g = 0.16 + 0.07 * (patches - 0.5) + 0.04 * (grain - 0.5)
    r = g * (0.42 + 0.25 * tint)
    b = g * 0.22
    return rgba(np.stack([r, g, b], axis=2))

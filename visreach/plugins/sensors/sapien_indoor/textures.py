"""Procedural floor and furniture textures (linear RGBA uint8), seeded and tileable."""

from __future__ import annotations

import numpy as np

from ..sapien_common.textures import fractal_noise, rgba


def pattern(kind: str, color, seed: int, size: int = 128) -> np.ndarray:
    color = np.asarray(color, dtype=np.float64)
    rng = np.random.default_rng([seed, 7])
    if kind == "carpet":
        n = fractal_noise(rng, size, ((8, 0.4), (32, 0.3), (64, 0.3)))
        grain = rng.random((size, size))
        shade = 1.0 + 0.25 * (n - 0.5) + 0.2 * (grain - 0.5)
    elif kind == "wood":
        y = np.arange(size)[:, None] / size
        n = fractal_noise(rng, size, ((4, 0.6), (16, 0.4)))
        rings = 0.5 + 0.5 * np.sin(2 * np.pi * (8 * y + 1.5 * n))
        planks = (np.floor(y * 4) % 2) * 0.08
        shade = 0.85 + 0.25 * rings + planks + 0.0 * np.arange(size)[None, :]
        seam = (np.arange(size) % (size // 4) == 0)[:, None]
        shade = np.where(seam, 0.55, shade)
    elif kind == "tiles":
        i = np.arange(size)
        grout = ((i % (size // 2)) < 3)
        g = grout[:, None] | grout[None, :]
        n = fractal_noise(rng, size, ((4, 0.5), (16, 0.5)))
        shade = np.where(g, 0.6, 1.0 + 0.08 * (n - 0.5))
    else:
        shade = np.ones((size, size))
    return rgba(shade[..., None] * color[None, None, :])

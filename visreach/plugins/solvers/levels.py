"""Level functions rescaled for a solver: the same sets, a value whose jumps a scheme smears evenly."""

from __future__ import annotations

import math

import numpy as np


def scaled_level(level: np.ndarray) -> np.ndarray:
    """`level` divided by its depth on the grid (the largest -level) and clipped to [-1, 1].

    The reach-avoid value is min over time of max(l, running max of -g), so any increasing map of l or
    of g that keeps the sign leaves its zero level set as it is. The raw level functions of a small goal
    and a large region are lopsided: inside the goal l is at least -r^2 (-0.09 for the indoor case's
    0.3 m disc), outside it grows to tens, and the value jumps by that much where a path stops reaching
    the goal (it crashes, or turns away). A scheme's numerical diffusion (or an interpolation's) smears
    that jump over a few cells; with a lopsided jump the smeared value crosses zero far on the reaching
    side, so the set shrinks by a few cells at every such edge and step, and thin funnels (doorways)
    close. Scaled and clipped, both sides of the jump are of the same size and the smeared zero stays
    near the middle.
    """
    depth = float(-level.min()) if level.size else 0.0
    if not (depth > 0 and math.isfinite(depth)):
        return level  # no node inside: nothing to balance
    return np.clip(level / level.dtype.type(depth), -1, 1).astype(level.dtype, copy=False)

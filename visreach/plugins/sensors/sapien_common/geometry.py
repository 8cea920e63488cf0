"""Camera geometry the SAPIEN sensors share (plain numpy): rotations as quaternions and the pinhole
focal length."""

from __future__ import annotations

import math

import numpy as np


def quat_yaw_pitch(yaw, pitch_down: float) -> np.ndarray:
    """Quaternions [..., 4] (w, x, y, z): yaw about Z (rad, counter-clockwise seen from above), then
    pitch about the rotated Y axis (positive `pitch_down` tilts the +X view axis downwards)."""
    yaw = np.asarray(yaw, dtype=np.float64)
    cz, sz = np.cos(yaw / 2), np.sin(yaw / 2)
    cy, sy = math.cos(pitch_down / 2), math.sin(pitch_down / 2)
    # Hamilton product (cz, 0, 0, sz) * (cy, 0, sy, 0)
    return np.stack([cz * cy, -sz * sy, cz * sy, sz * cy], axis=-1)


def focal_length(cam) -> float:
    """Focal length in pixels of a camera config with `width` and `fov_deg` (horizontal), square pixels."""
    return (cam.width / 2) / math.tan(math.radians(cam.fov_deg) / 2)

"""Coordinate conventions of the runway sensor, in plain numpy (no renderer needed).

Runway coordinates: px = cross-track (m, positive = right of the centreline looking downtrack),
py = downtrack (m), z = up. World frame of the scene: X = py, Y = -px (left), Z = z.

Aircraft at state (px, py, theta): at world (py, -px, 0), yawed by -theta about Z, so theta > 0
turns the nose right (towards +px), matching px' = v sin(theta), py' = v cos(theta).

Camera (SAPIEN convention: looks along its local +X, +Y left, +Z up): child of the aircraft at
(forward_offset, -lateral_offset, mount_height) in the aircraft frame (lateral_offset > 0 = right wing),
yawed by -yaw_deg about Z (yaw_deg > 0 looks right) then pitched about its Y by -pitch_deg
(pitch_deg < 0 looks down). Pinhole intrinsics with square pixels: fx = fy = (W / 2) / tan(fov / 2),
principal point at the image centre; pixel (u, v) has u to the right and v down, pixel centres at
half-integers.
"""

from __future__ import annotations

import math

import numpy as np

from ..sapien_common.geometry import focal_length, quat_yaw_pitch
from .config import CameraConfig


def _rot_yaw_pitch(yaw, pitch_down: float) -> np.ndarray:
    """Rotation matrices [..., 3, 3] matching `quat_yaw_pitch`."""
    yaw = np.asarray(yaw, dtype=np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    cp, sp = math.cos(pitch_down), math.sin(pitch_down)
    rz = np.zeros(yaw.shape + (3, 3))
    rz[..., 0, 0], rz[..., 0, 1] = c, -s
    rz[..., 1, 0], rz[..., 1, 1] = s, c
    rz[..., 2, 2] = 1.0
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    return rz @ ry


def runway_to_world(px, py, z=0.0) -> np.ndarray:
    px, py, z = np.broadcast_arrays(np.asarray(px, float), np.asarray(py, float), np.asarray(z, float))
    return np.stack([py, -px, z], axis=-1)


def aircraft_pose(px, py, heading_rad) -> tuple[np.ndarray, np.ndarray]:
    """World positions [B, 3] and quaternions [B, 4] of the aircraft reference point."""
    heading_rad = np.asarray(heading_rad, dtype=np.float64)
    return runway_to_world(px, py, 0.0), quat_yaw_pitch(-heading_rad, 0.0)


def camera_mount(cam: CameraConfig) -> tuple[np.ndarray, np.ndarray]:
    """Camera position (3,) and quaternion (4,) in the aircraft frame."""
    pos = np.array([cam.forward_offset, -cam.lateral_offset, cam.mount_height])
    return pos, quat_yaw_pitch(-math.radians(cam.yaw_deg), -math.radians(cam.pitch_deg))


def project(cam: CameraConfig, px, py, heading_rad, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project runway-frame points [N, 3] (px, py, z) into the image seen from each state.

    Returns u [B, N], v [B, N] (pixel coordinates, u right, v down) and depth [B, N] along the view
    axis (<= 0 means behind the camera)."""
    px, py, heading_rad = (np.atleast_1d(np.asarray(a, dtype=np.float64)) for a in (px, py, heading_rad))
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    P = runway_to_world(pts[:, 0], pts[:, 1], pts[:, 2])  # [N, 3]
    A = runway_to_world(px, py, 0.0)  # [B, 3]
    Ra = _rot_yaw_pitch(-heading_rad, 0.0)  # [B, 3, 3]
    mount = np.array([cam.forward_offset, -cam.lateral_offset, cam.mount_height])
    Rm = _rot_yaw_pitch(np.array(-math.radians(cam.yaw_deg)), -math.radians(cam.pitch_deg))
    C = A + Ra @ mount  # [B, 3]
    Rc = Ra @ Rm  # [B, 3, 3]
    d = np.einsum("bji,bnj->bni", Rc, P[None, :, :] - C[:, None, :])  # camera-frame coordinates
    f = focal_length(cam)
    x = np.where(np.abs(d[..., 0]) < 1e-9, 1e-9, d[..., 0])
    u = cam.width / 2 - f * d[..., 1] / x
    v = cam.height / 2 - f * d[..., 2] / x
    return u, v, d[..., 0]


def ray_sin_elevation(cam: CameraConfig) -> np.ndarray:
    """sin(elevation) [H, W] of the ray through each pixel centre (the camera never rolls and its
    pitch is fixed by the mount, so this does not depend on the state)."""
    f = focal_length(cam)
    u = np.arange(cam.width) + 0.5
    v = np.arange(cam.height) + 0.5
    dx, dy, dz = np.broadcast_arrays(1.0, -(u[None, :] - cam.width / 2) / f, -(v[:, None] - cam.height / 2) / f)
    p = -math.radians(cam.pitch_deg)
    z = -math.sin(p) * dx + math.cos(p) * dz
    return z / np.sqrt(dx**2 + dy**2 + dz**2)

"""SAPIEN scene building blocks the two sensors share: textures, textured quads, many boxes in one
mesh, the pinhole camera and compositing a picture over a background."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import sapien

from .geometry import focal_length

SHADER_NAME = "minimal"  # forward shading, no shadows: about twice as fast as "default" on lavapipe
SHADER = str(Path(sapien.__file__).parent / "vulkan_shader" / SHADER_NAME)

# unit-cube faces: outward normal, and the four corners counter-clockwise seen from outside (the
# renderer culls faces wound the other way: a wrongly wound face is invisible from outside)
FACES = {
    "top": ((0, 0, 1), ((-1, -1, 1), (1, -1, 1), (1, 1, 1), (-1, 1, 1))),
    "bottom": ((0, 0, -1), ((-1, -1, -1), (-1, 1, -1), (1, 1, -1), (1, -1, -1))),
    "front": ((1, 0, 0), ((1, -1, -1), (1, 1, -1), (1, 1, 1), (1, -1, 1))),
    "back": ((-1, 0, 0), ((-1, -1, -1), (-1, -1, 1), (-1, 1, 1), (-1, 1, -1))),
    "left": ((0, 1, 0), ((-1, 1, -1), (-1, 1, 1), (1, 1, 1), (1, 1, -1))),
    "right": ((0, -1, 0), ((-1, -1, -1), (1, -1, -1), (1, -1, 1), (-1, -1, 1))),
}


def texture(rgba: np.ndarray) -> sapien.render.RenderTexture2D:
    """A tiling, mipmapped texture from a square linear RGBA uint8 image."""
    levels = int(math.log2(rgba.shape[0])) + 1
    return sapien.render.RenderTexture2D(
        rgba, "R8G8B8A8Unorm", mipmap_levels=levels, filter_mode="linear", address_mode="repeat", srgb=False
    )


def quad(x0, x1, y0, y1, z, tile, material) -> sapien.render.RenderShapeTriangleMesh:
    """An upward-facing rectangle [x0, x1] x [y0, y1] at height z, with texture coordinates in units
    of `tile` metres."""
    v = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], dtype=np.float32)
    tri = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32)
    n = np.tile(np.array([[0, 0, 1]], dtype=np.float32), (4, 1))
    uv = (v[:, :2] / tile).astype(np.float32)
    return sapien.render.RenderShapeTriangleMesh(v, tri, n, uv, material)


def box_mesh(boxes, material, faces=tuple(FACES), tile: float | None = None) -> sapien.render.RenderShapeTriangleMesh:
    """One mesh (one draw call) for many boxes [(center, half_size, yaw)] sharing a material, with
    the given faces; texture coordinates in units of `tile` metres along each face (none if None)."""
    normals = np.array([FACES[f][0] for f in faces], dtype=np.float64)  # [F, 3]
    corners = np.array([FACES[f][1] for f in faces], dtype=np.float64)  # [F, 4, 3]
    center = np.array([b[0] for b in boxes], dtype=np.float64)  # [N, 3]
    half = np.array([b[1] for b in boxes], dtype=np.float64)
    yaw = np.array([b[2] for b in boxes], dtype=np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.zeros((len(boxes), 3, 3))
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = c, -s, s, c, 1.0
    local = corners[None] * half[:, None, None, :]  # [N, F, 4, 3]
    v = np.einsum("nij,nfkj->nfki", rot, local) + center[:, None, None, :]
    n = np.broadcast_to(np.einsum("nij,fj->nfi", rot, normals)[:, :, None, :], v.shape)
    if tile is None:
        uv = np.zeros(v.shape[:3] + (2,))
    else:
        # the two axes each face spans, in the box's own frame
        axes = np.array([[i for i in range(3) if normal[i] == 0] for normal in normals])  # [F, 2]
        uv = np.take_along_axis(local, np.broadcast_to(axes[None, :, None, :], v.shape[:3] + (2,)), axis=-1) / tile
    quads = np.array([[0, 1, 2], [0, 2, 3]])
    base = 4 * np.arange(len(boxes) * len(faces))
    tris = (base[:, None, None] + quads[None]).reshape(-1, 3)
    return sapien.render.RenderShapeTriangleMesh(
        v.reshape(-1, 3).astype(np.float32), tris.astype(np.uint32), n.reshape(-1, 3).astype(np.float32),
        uv.reshape(-1, 2).astype(np.float32), material,
    )


def camera(cam, position, quaternion) -> sapien.render.RenderCameraComponent:
    """A pinhole camera (square pixels, principal point at the centre) from a config with width,
    height, fov_deg, near and far, at `position` and `quaternion` in its parent entity's frame."""
    component = sapien.render.RenderCameraComponent(cam.width, cam.height, SHADER)
    f = focal_length(cam)
    component.set_perspective_parameters(cam.near, cam.far, f, f, cam.width / 2, cam.height / 2, 0.0)
    component.local_pose = sapien.Pose([float(c) for c in position], [float(c) for c in quaternion])
    return component


def picture(component: sapien.render.RenderCameraComponent, background: np.ndarray) -> np.ndarray:
    """The camera's last picture over `background` ([H, W, 3] or [3], in [0, 1]) as uint8 [H, W, 3].
    The renderer has already blended its colour onto black by alpha."""
    rgba = component.get_picture("Color")
    rgb = rgba[..., :3] + background * (1.0 - rgba[..., 3:4])
    return np.clip(rgb * 255.0 + 0.5, 0, 255).astype(np.uint8)

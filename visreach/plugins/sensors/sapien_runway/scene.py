"""The procedural SAPIEN runway scene and the wing camera that moves through it.

Coordinates are those of `geometry.py`: world X = downtrack (+py), Y = left (-px), Z = up; the runway
surface is the plane Z = 0 and its centreline the X axis. The camera is a child of an "aircraft"
entity; `render` only moves that entity (and the taxi light on it), everything else is fixed at
construction, so one scene serves every state.

What is in the scene: a textured asphalt strip (runway plus shoulders) from `runway.start_py` to
`runway.end_py`; a dashed white centreline; solid white edge lines centred at px = +-width/2; the
configured ground elements of `runway.markings` (by default the airport furniture of `furniture.py`:
threshold, designation, touchdown-zone side stripes, taxiway lead-ins and pavement, patches, skid marks);
edge-light fixtures just outside the edge lines, emissive when dark; four textured grass quads around
the asphalt (they do not overlap it, so there is no depth fighting); a sun (directional light) and
ambient light from `lighting.py`; at night a taxi light (spot light) on the aircraft's nose; and a sky
composited where no surface was hit, as a gradient over each pixel's ray elevation. Each named scene
part (`part_name`: centreline, left and right edge lines, each marking by its note, grass, runway asphalt,
edge lights) is its own entity, so the camera's actor-level segmentation names the part every pixel
shows and a part can be left out of a render; within a part, boxes sharing a material are one mesh
(few draw calls). The "minimal" SAPIEN shader
(forward shading, no shadows) renders it about twice as fast as "default" on lavapipe.
"""

from __future__ import annotations

import math
import os
import re
from typing import Collection

import numpy as np
import sapien

from visreach.core.signals import held

from ..sapien_common.meshes import FACES as _FACES
from ..sapien_common.meshes import box_mesh as _boxes
from ..sapien_common.meshes import SHADER, camera, picture  # noqa: F401  (SHADER: for tests)
from ..sapien_common.meshes import quad as _quad
from ..sapien_common.parts import PartBodies
from ..sapien_common.meshes import texture as _texture
from . import geometry, textures
from .config import KIND_COLORS, PAINT_KINDS, RunwaySensorConfig
from .lighting import Lighting, lighting_for

GRASS_EXTENT = 4000.0  # metres of grass around the runway in every direction
ASPHALT_TILE = 4.0  # metres covered by one asphalt texture tile
GRASS_TILE = 8.0
MARK_Z = 0.03  # painted lines are drawn this high above the asphalt
WHITE = (0.8, 0.8, 0.78)
# Height of the top of each kind of ground element: pavement under rubber under paint, all under the
# centreline and edge lines' MARK_Z except extra paint, which lies just over them where they cross.
LAYER_TOP = {
    "pavement": 0.008, "skid-mark": 0.016,
    **{k: MARK_Z + 0.002 for k in PAINT_KINDS},
    "cover": MARK_Z + 0.004,
}
TAXI_LIGHT_POSE = (3.0, 0.0, 1.6)  # on the aircraft: ahead, left, up (m)
SKY = "sky"  # the part of every pixel where no surface was hit (segmentation id 0); not removable


def part_name(m) -> str:
    """The scene part a marking belongs to, from its note: up to the first comma, without remarks in
    parentheses, keeping a trailing (left)/(right) ("touchdown-zone bars 150 m past the threshold (left)",
    "right exit lead-in line"); elements whose notes agree form one part (the designation's digits)."""
    note = (m.note or "").strip()
    side = re.search(r"\((left|right)\)\s*$", note)
    base = re.sub(r"\([^)]*\)", "", note.split(",")[0]).strip()
    base = re.sub(r"\s+", " ", base)
    if not base:
        base = f"{m.kind} at py {m.py_start:g}-{m.py_end:g}"
    return f"{base} ({side.group(1)})" if side else base


def _material(rgb, emission=(0.0, 0.0, 0.0), roughness=0.9) -> sapien.render.RenderMaterial:
    return sapien.render.RenderMaterial(
        base_color=[*map(float, rgb), 1.0], emission=[*map(float, emission), 1.0], roughness=roughness
    )


_RENDERER = None
_RENDERER_PID = None


def _keep_renderer_alive():
    """Hold SAPIEN's render engine for the life of the process: while it lives, compiled shader
    pipelines survive the scenes that use them, so only the first scene in a process pays the
    several seconds of shader compilation (without it, every new scene after the last one closed
    pays again)."""
    global _RENDERER, _RENDERER_PID
    if _RENDERER is not None and _RENDERER_PID != os.getpid():
        raise RuntimeError(
            "sapien-runway: this process was forked after SAPIEN's renderer started in its parent; a Vulkan "
            "device cannot be shared across fork, so start worker processes with the 'spawn' method"
        )
    if _RENDERER is None:
        _RENDERER = sapien.render.SapienRenderer()
        _RENDERER_PID = os.getpid()


class RunwayScene:
    """One SAPIEN scene and camera; `render(px, py, heading_rad)` -> uint8 images [B, H, W, 3]."""

    def __init__(self, config: RunwaySensorConfig):
        self.config = config
        self.lighting: Lighting = lighting_for(config.time_of_day, config.runway.heading_deg)
        _keep_renderer_alive()
        self.scene = sapien.Scene()  # render + physx systems (the wrapper's teardown expects physx)
        self._parts = PartBodies("sapien-runway", SKY)
        self._build_ground()
        self._build_markings()
        self._build_edge_lights()
        self._build_lights()
        self._build_aircraft()
        self.sky = self._sky_image()

    # --- building ---------------------------------------------------------------------------
    def _add_static(self, shapes, name: str):
        return self._parts.add_entity(self.scene, name, shapes)

    def _build_ground(self):
        rw = self.config.runway
        half = rw.width / 2 + rw.shoulder + rw.line_width / 2
        x0, x1 = rw.start_py, rw.end_py
        asphalt = _material((1, 1, 1))
        asphalt.base_color_texture = _texture(textures.asphalt(rw.texture_seed))
        grass = _material((1, 1, 1), roughness=1.0)
        grass.base_color_texture = _texture(textures.grass(rw.texture_seed))
        E = GRASS_EXTENT
        self._add_static([_quad(x0, x1, -half, half, 0.0, ASPHALT_TILE, asphalt)], "runway asphalt")
        shapes = [
            _quad(x0 - E, x1 + E, half, half + E, 0.0, GRASS_TILE, grass),  # left
            _quad(x0 - E, x1 + E, -half - E, -half, 0.0, GRASS_TILE, grass),  # right
            _quad(x0 - E, x0, -half, half, 0.0, GRASS_TILE, grass),  # before the start
            _quad(x1, x1 + E, -half, half, 0.0, GRASS_TILE, grass),  # past the end
        ]
        self._add_static(shapes, "grass")

    def _build_markings(self):
        """Painted lines: flat rectangles MARK_Z above the asphalt (only their tops can be seen)."""
        rw = self.config.runway
        hz = MARK_Z / 2
        lw = rw.line_width / 2
        length = rw.end_py - rw.start_py
        paint = _material(WHITE, roughness=0.8)
        # edge lines, the full length (world Y = -px: the line at Y < 0 is the right one)
        for side, name in ((-1.0, "right edge line"), (1.0, "left edge line")):
            line = ((rw.start_py + length / 2, side * rw.width / 2, hz), (length / 2, lw, hz), 0.0)
            self._add_static([_boxes([line], paint, faces=("top",))], name)
        # dashed centreline; the first dash starts `dash_gap` after the start of the paved surface
        dashes = []
        if rw.dash_gap <= 0:
            dashes.append(((rw.start_py + length / 2, 0.0, hz), (length / 2, lw, hz), 0.0))
        else:
            x = rw.start_py + rw.dash_gap
            while x + rw.dash_length <= rw.end_py:
                dashes.append(((x + rw.dash_length / 2, 0.0, hz), (rw.dash_length / 2, lw, hz), 0.0))
                x += rw.dash_length + rw.dash_gap
        self._add_static([_boxes(dashes, paint, faces=("top",))], "centreline")
        by_part: dict[str, dict[tuple, list]] = {}
        for m in [*rw.markings, *rw.extra]:
            dx = m.py_end - m.py_start
            dy = -(m.px_end - m.px_start)  # world Y = -px
            top = LAYER_TOP[m.kind]
            looks = by_part.setdefault(self._free_name(part_name(m)), {})
            for k in range(m.count):
                shift = k * m.spacing
                center = ((m.py_start + m.py_end) / 2, -((m.px_start + m.px_end) / 2 + shift), top / 2)
                box = (center, (math.hypot(dx, dy) / 2, m.width / 2, top / 2), math.atan2(dy, dx))
                looks.setdefault((top, m.albedo), []).append(box)
        materials: dict[tuple, sapien.render.RenderMaterial] = {}
        for name, looks in by_part.items():
            shapes = []
            for (_, color), boxes in looks.items():
                rough = 1.0 if color in (KIND_COLORS["pavement"], KIND_COLORS["skid-mark"]) else 0.8
                mat = materials.setdefault((color, rough), _material(color, roughness=rough))
                shapes.append(_boxes(boxes, mat, faces=("top",)))
            self._add_static(shapes, name)

    def _free_name(self, name: str) -> str:
        """A marking's part name, unless a built-in part has it (a user's note "centreline")."""
        return name if name not in self._parts.bodies and name != SKY else f"{name} (marking)"

    def _build_edge_lights(self):
        rw = self.config.runway
        fixture = _material((0.55, 0.5, 0.3), emission=self.lighting.edge_light_emission, roughness=0.5)
        s = rw.edge_light_size / 2
        y = rw.width / 2 + rw.line_width / 2 + rw.edge_light_offset
        n = int(math.floor((rw.end_py - rw.start_py) / rw.edge_light_spacing)) + 1
        boxes = []
        for i in range(n):
            x = rw.start_py + i * rw.edge_light_spacing
            for side in (-1.0, 1.0):
                boxes.append(((x, side * y, 0.25 + s), (s, s, s), 0.0))
        faces = ("top", "front", "back", "left", "right")
        self._add_static([_boxes(boxes, fixture, faces=faces)], "edge lights")

    def _build_lights(self):
        L = self.lighting
        self.scene.set_ambient_light(list(L.ambient))
        if max(L.sun_color) > 0:
            light = sapien.render.RenderDirectionalLightComponent()
            light.color = list(L.sun_color)
            light.shadow = False
            entity = sapien.Entity()
            entity.name = "sun"
            entity.add_component(light)
            light.set_local_pose(sapien.Pose([0, 0, 0], sapien.math.shortest_rotation([1, 0, 0], L.sun_direction)))
            self.scene.add_entity(entity)

    def _build_aircraft(self):
        cam = self.config.camera
        self.aircraft = sapien.Entity()
        self.aircraft.name = "aircraft"
        self.camera = camera(cam, *geometry.camera_mount(cam))
        self.aircraft.add_component(self.camera)
        if self.config.taxi_light and max(self.lighting.taxi_light) > 0:
            spot = sapien.render.RenderSpotLightComponent()
            spot.color = list(self.lighting.taxi_light)
            spot.shadow = False
            spot.inner_fov = math.radians(20.0)
            spot.outer_fov = math.radians(50.0)
            down = math.radians(4.0)
            q = geometry.quat_yaw_pitch(0.0, down)
            spot.set_local_pose(sapien.Pose(list(TAXI_LIGHT_POSE), [float(c) for c in q]))
            self.aircraft.add_component(spot)
        self.scene.add_entity(self.aircraft)

    def _sky_image(self) -> np.ndarray:
        """sRGB sky [H, W, 3] in [0, 1] over each pixel's ray elevation (the camera never rolls and its
        pitch is fixed, so one image serves every pose)."""
        t = np.clip(geometry.ray_sin_elevation(self.config.camera), 0.0, 1.0) ** 0.45
        zen = np.array(self.lighting.sky_zenith)
        hor = np.array(self.lighting.sky_horizon)
        return (hor[None, None, :] * (1 - t[..., None]) + zen[None, None, :] * t[..., None]).astype(np.float32)

    # --- rendering ---------------------------------------------------------------------------
    @property
    def part_names(self) -> tuple[str, ...]:
        return self._parts.names

    @property
    def parts(self) -> tuple[str, ...]:
        """The removable parts: all but the sky."""
        return tuple(self._parts.bodies)

    def render(self, px: np.ndarray, py: np.ndarray, heading_rad: np.ndarray, removed: Collection[str] = ()) -> np.ndarray:
        return self._render(px, py, heading_rad, removed, labels=False)

    def segment(self, px: np.ndarray, py: np.ndarray, heading_rad: np.ndarray) -> np.ndarray:
        """int32 labels [B, H, W]: the index into `part_names` of the part each pixel shows."""
        return self._render(px, py, heading_rad, (), labels=True)

    def _render(self, px, py, heading_rad, removed: Collection[str], labels: bool) -> np.ndarray:
        pos, quat = geometry.aircraft_pose(px, py, heading_rad)
        cam = self.config.camera
        shape = (len(pos), cam.height, cam.width)
        out = np.empty(shape, dtype=np.int32) if labels else np.empty(shape + (3,), dtype=np.uint8)
        sky = self.sky
        with self._parts.without(removed):
            for i in range(len(pos)):
                with held():  # closing a scene mid-frame crashes it (core.signals.held)
                    self.aircraft.set_pose(sapien.Pose(pos[i].tolist(), quat[i].tolist()))
                    self.scene.update_render()
                    self.camera.take_picture()
                    out[i] = self._parts.labels(self.camera) if labels else picture(self.camera, sky)
        return out

    def close(self):
        self.camera = None
        self.aircraft = None
        self.scene = None

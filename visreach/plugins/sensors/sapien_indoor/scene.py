"""The SAPIEN office scene built from a layout, and the robot camera that moves through it.

World frame = the layout's: x east, y north, z up (m). The robot at (x, y, theta) stands at
(x, y, 0) with yaw theta about z. The camera (SAPIEN convention: looks along its local +x, +y left,
+z up) is a child of the robot at (forward_offset, 0, mount_height), pitched down by tilt_deg.

What is drawn: the layout's floors (textured quads, later ones slightly higher so they do not
flicker), every visible box of the layout merged into one mesh per material (one draw call each;
built with `parts=True`, one entity per named part instead, `part_names`, for the scene-parts
contract: the same images, about a fifth slower to render),
the ceiling lights as point lights, an overhead directional light and ambient light; where nothing
is hit the layout's background colour is composited. Clear glass panes are not drawn (they are in
the obstacle set; only their frames and sills are visible) unless the layout makes them frosted. Everything is fixed at construction;
`render` only moves the robot.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import sapien

from visreach.core.signals import held
from visreach.worlds.layout import Box, Layout, part_label

from ..sapien_common.geometry import quat_yaw_pitch
from ..sapien_common.meshes import box_mesh, camera, picture, quad, texture
from ..sapien_common.parts import PartBodies
from . import textures
from .config import IndoorSensorConfig


def camera_local_pose(cam) -> tuple[list[float], list[float]]:
    q = quat_yaw_pitch(0.0, math.radians(cam.tilt_deg))
    return [float(cam.forward_offset), 0.0, float(cam.mount_height)], [float(c) for c in q]


BACKGROUND = "background"  # the part of every pixel where no surface was hit; not removable


def part_names(layout: Layout) -> list[str]:
    """The scene part of each box of `layout.parts`, named like the obstacle set names what a rollout hit:
    "chair at (12.6, 10.2)", "wall at (3.0, 6.0)" (its midpoint), "glass pane at (...)" and the "glass
    frame at (...)" around it, "recess at (...)"; furniture whose obstacles are its parts by part, at the
    part's own centre: "table leg at (...)", "coat stand pole at (...)"; floors are named by material in
    _build_static."""
    return list(layout.part_names)


class IndoorScene:
    """One SAPIEN scene and robot camera; `render(x, y, theta_rad)` -> uint8 images [B, H, W, 3]."""

    def __init__(self, layout: Layout, config: IndoorSensorConfig, parts: bool = False):
        self.layout = layout
        self.config = config
        self.merged = not parts  # one mesh per material, no parts (SapienSensor.scene_parts builds another)
        self.scene = sapien.Scene()
        self._parts = PartBodies("sapien-indoor", BACKGROUND)
        self._materials: dict[str, sapien.render.RenderMaterial] = {}
        self._tiles: dict[str, float] = {}
        self._build_static()
        self._build_lights()
        self._build_robot()
        self.background = np.asarray(layout.spec.background, dtype=np.float32)

    def _material(self, name: str) -> sapien.render.RenderMaterial:
        if name in self._materials:
            return self._materials[name]
        spec = self.layout.materials[name]
        color = tuple(self.config.materials.get(name, spec.color))
        if spec.pattern == "plain":
            m = sapien.render.RenderMaterial(base_color=[*map(float, color), 1.0], roughness=spec.roughness,
                                             metallic=spec.metallic)
        else:
            m = sapien.render.RenderMaterial(base_color=[1.0, 1.0, 1.0, 1.0], roughness=spec.roughness,
                                             metallic=spec.metallic)
            m.base_color_texture = texture(textures.pattern(spec.pattern, color, spec.seed))
        self._materials[name] = m
        self._tiles[name] = spec.scale
        return m

    def _drawn(self) -> list[Box | None]:
        """Each box of `layout.parts` as drawn (None: not drawn): clear glass only with `show_glass`, and the
        parts `widen` names (by name, or by kind: part_label) at least that wide."""
        out = []
        for b, name in zip(self.layout.parts, part_names(self.layout)):
            if not (b.visible or (self.config.show_glass and b.kind == "glass")):
                out.append(None)
                continue
            w = self.config.widen.get(name, self.config.widen.get(part_label(name)))
            if w is not None:
                b = dataclasses.replace(b, half=(max(b.half[0], w / 2), max(b.half[1], w / 2), b.half[2]))
            out.append(b)
        return out

    def _build_static(self):
        """One entity per named part (part_names), within it one mesh per material; merged: one entity."""
        if self.merged:
            return self._build_merged()
        shapes: dict[str, list] = {}
        for i, f in enumerate(self.layout.spec.floors):
            mat = self._material(f.material)
            x0, y0, x1, y1 = f.rect
            shapes.setdefault(f"{f.material} floor", []).append(
                quad(x0, x1, y0, y1, 0.0005 * i, self._tiles[f.material], mat))
        by_part: dict[str, dict[str, list[Box]]] = {}
        for b, name in zip(self._drawn(), part_names(self.layout)):
            if b is not None:
                by_part.setdefault(name, {}).setdefault(b.material, []).append(b)
        for name, looks in by_part.items():
            for material, boxes in looks.items():
                mat = self._material(material)
                shapes.setdefault(name, []).append(
                    box_mesh([(b.center, b.half, b.yaw) for b in boxes], mat, tile=self._tiles[material]))
        for name, group in shapes.items():
            self._parts.add_entity(self.scene, name, group)

    def _build_merged(self):
        body = sapien.render.RenderBodyComponent()
        for i, f in enumerate(self.layout.spec.floors):
            mat = self._material(f.material)
            x0, y0, x1, y1 = f.rect
            body.attach(quad(x0, x1, y0, y1, 0.0005 * i, self._tiles[f.material], mat))
        by_material: dict[str, list[Box]] = {}
        for b in self._drawn():
            if b is not None:
                by_material.setdefault(b.material, []).append(b)
        for name, boxes in by_material.items():
            mat = self._material(name)
            body.attach(box_mesh([(b.center, b.half, b.yaw) for b in boxes], mat, tile=self._tiles[name]))
        entity = sapien.Entity()
        entity.name = "office"
        entity.add_component(body)
        self.scene.add_entity(entity)

    def _build_lights(self):
        k = self.config.brightness
        spec = self.layout.spec
        self.scene.set_ambient_light([float(c) * k for c in spec.ambient])
        if max(spec.sun) > 0:
            light = sapien.render.RenderDirectionalLightComponent()
            light.color = [float(c) * k for c in spec.sun]
            light.shadow = False
            entity = sapien.Entity()
            entity.add_component(light)
            direction = np.array([0.3, 0.2, -1.0])
            light.set_local_pose(sapien.Pose([0, 0, 0], sapien.math.shortest_rotation([1, 0, 0], direction / np.linalg.norm(direction))))
            self.scene.add_entity(entity)
        for L in spec.lights[:10]:
            pl = sapien.render.RenderPointLightComponent()
            pl.color = [float(c) * k * 2.0 for c in L.color]
            pl.shadow = False
            entity = sapien.Entity()
            entity.add_component(pl)
            entity.set_pose(sapien.Pose([float(c) for c in L.position]))
            self.scene.add_entity(entity)

    def _build_robot(self):
        cam = self.config.camera
        self.robot = sapien.Entity()
        self.robot.name = "robot"
        self.camera = camera(cam, *camera_local_pose(cam))
        self.robot.add_component(self.camera)
        self.scene.add_entity(self.robot)

    def _shoot(self, x, y, theta):
        self.robot.set_pose(sapien.Pose([float(x), float(y), 0.0], [math.cos(theta / 2), 0.0, 0.0, math.sin(theta / 2)]))
        self.scene.update_render()
        self.camera.take_picture()

    @property
    def part_names(self) -> tuple[str, ...]:
        return self._parts.names

    @property
    def parts(self) -> tuple[str, ...]:
        """The removable parts: all but the background."""
        return tuple(self._parts.bodies)

    def render(self, x: np.ndarray, y: np.ndarray, theta: np.ndarray, removed=()) -> np.ndarray:
        return self._render(x, y, theta, removed, labels=False)

    def segment(self, x: np.ndarray, y: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """int32 labels [B, H, W]: the index into `part_names` of the part each pixel shows."""
        return self._render(x, y, theta, (), labels=True)

    def _render(self, x, y, theta, removed, labels: bool) -> np.ndarray:
        cam = self.config.camera
        shape = (len(x), cam.height, cam.width)
        out = np.empty(shape, dtype=np.int32) if labels else np.empty(shape + (3,), dtype=np.uint8)
        bg = self.background
        with self._parts.without(removed):
            for i in range(len(x)):
                with held():  # closing a scene mid-frame crashes it (core.signals.held)
                    self._shoot(x[i], y[i], theta[i])
                    out[i] = self._parts.labels(self.camera) if labels else picture(self.camera, bg)
        return out

    def points(self, x: float, y: float, theta: float) -> tuple[np.ndarray, np.ndarray]:
        """World coordinates [H, W, 3] of the surface seen through each pixel, and a mask [H, W] of
        the pixels that hit something (for checking the scene against the layout)."""
        with held():
            self._shoot(x, y, theta)
            ps = self.camera.get_picture("PositionSegmentation")
            alpha = self.camera.get_picture("Color")[..., 3]
        local = ps[..., :3].astype(np.float64) / 1000.0  # OpenGL camera frame, millimetres
        model = np.asarray(self.camera.get_model_matrix(), dtype=np.float64)
        world = local @ model[:3, :3].T + model[:3, 3]
        return world, alpha > 0.5

    def close(self):
        self.camera = None
        self.robot = None
        self.scene = None

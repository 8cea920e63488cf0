"""The `sapien-runway` sensor: RGB images of a procedural runway from a right-wing camera."""

from __future__ import annotations

import math
from importlib import metadata

import numpy as np

from visreach import __version__
from visreach.core.contracts import Sensor, System
from visreach.core.errors import UserError

from ..sapien_common import is_no_device, no_device_error, pose_columns, pose_of
from .config import RunwaySensorConfig

# Bump when the scene, its lighting or the image pipeline changes what a state renders to: the
# version is part of what keys a stored field, so stale fields are not reused.
SCENE_VERSION = 2


def _sapien_version() -> str:
    try:
        return metadata.version("sapien")
    except metadata.PackageNotFoundError:  # pragma: no cover
        return "?"


class RunwaySensor(Sensor):
    """RGB images [B, H, W, 3] uint8 of a procedural runway seen from a camera on the right wing.

    States arrive as [B, k] over `system.depends_on`; the pose columns are looked up by name
    (`pose.x`, `pose.y`, `pose.heading`, default px, py, theta). px > 0 is right of the centreline,
    py is downtrack, theta > 0 turns the nose right (towards +px). One SAPIEN scene per instance,
    created on construction; the same state always gives the same image.
    """

    name = "sapien-runway"
    renders = True
    Config = RunwaySensorConfig
    version = f"{__version__}+scene{SCENE_VERSION}.sapien{_sapien_version()}"

    @classmethod
    def pose_states(cls, config: RunwaySensorConfig) -> tuple[str, ...]:
        return config.pose.states

    @classmethod
    def check(cls, config: RunwaySensorConfig, system: System) -> None:
        pose_columns(cls.name, config.pose, system)

    def __init__(self, config: RunwaySensorConfig, system: System):
        super().__init__(config, system)
        self.columns = columns = pose_columns(self.name, config.pose, system)
        self._ix = columns.index(config.pose.x)
        self._iy = columns.index(config.pose.y)
        self._ih = columns.index(config.pose.heading)
        self._heading_scale = math.pi / 180.0 if config.heading_unit == "deg" else 1.0
        self._scene = None
        self._scene = _make_scene(config)

    def observe(self, states: np.ndarray) -> np.ndarray:
        if self._scene is None:
            raise RuntimeError("sapien-runway: observe() after close()")
        pose = pose_of("sapien-runway", states, self.columns, [self._ix, self._iy, self._ih])
        return _render(
            self._scene,
            pose[:, 0],
            pose[:, 1],
            pose[:, 2] * self._heading_scale,
        )

    def close(self) -> None:
        if self._scene is not None:
            self._scene.close()
            self._scene = None


def _make_scene(config: RunwaySensorConfig):
    try:
        import sapien  # noqa: F401  (import errors here are installation problems, not Vulkan)
    except ImportError as e:  # pragma: no cover - sapien is a dependency
        raise UserError(f"sapien-runway: SAPIEN is not importable ({e}); `pip install sapien>=3.0`") from None
    from .scene import RunwayScene

    try:
        return RunwayScene(config)
    except RuntimeError as e:
        if is_no_device(e):
            raise no_device_error("sapien-runway", e) from None
        raise


def _render(scene, px, py, heading):
    try:
        return scene.render(px, py, heading)
    except RuntimeError as e:
        if is_no_device(e):
            raise no_device_error("sapien-runway", e) from None
        raise

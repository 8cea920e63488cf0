"""The `sapien-indoor` sensor: RGB images from a robot's camera in an office built from a layout."""

from __future__ import annotations

import math

import numpy as np

from visreach.core.contracts import Sensor, System
from visreach.core.errors import UserError
from visreach.worlds.layout import load_layout

from ..sapien_common import is_no_device, no_device_error, pose_columns, pose_of
from .config import IndoorSensorConfig

class IndoorSensor(Sensor):
    """RGB images [B, H, W, 3] uint8 from a camera on a ground robot in an office.

    States arrive as [B, k] over `system.depends_on`; the pose columns are looked up by name
    (`pose.x`, `pose.y`, `pose.heading`, default x, y, theta; theta counter-clockwise from +x, rad).
    Other columns are ignored, so the sensor should depend only on (x, y, theta). The scene is built
    from `layout` once, on construction; the same pose always gives the same image.
    """

    name = "sapien-indoor"
    renders = True
    Config = IndoorSensorConfig

    @classmethod
    def pose_states(cls, config: IndoorSensorConfig) -> tuple[str, ...]:
        return config.pose.states

    @classmethod
    def check(cls, config: IndoorSensorConfig, system: System) -> None:
        pose_columns(cls.name, config.pose, system)
        layout = load_layout(config.layout)
        unknown = [m for m in config.materials if m not in layout.materials]
        if unknown:
            raise UserError(f"sensor.config.materials: the layout {config.layout} has no materials {unknown}")

    def __init__(self, config: IndoorSensorConfig, system: System):
        super().__init__(config, system)
        self.columns = pose_columns(self.name, config.pose, system)
        self._ix = self.columns.index(config.pose.x)
        self._iy = self.columns.index(config.pose.y)
        self._ih = self.columns.index(config.pose.heading)
        self._heading_scale = math.pi / 180.0 if config.heading_unit == "deg" else 1.0
        self.layout = load_layout(config.layout)
        self._scene = None
        self._scene = _make_scene(self.layout, config)

    @property
    def scene(self):
        return self._scene

    def observe(self, states: np.ndarray) -> np.ndarray:
        if self._scene is None:
            raise RuntimeError("sapien-indoor: observe() after close()")
        pose = pose_of("sapien-indoor", states, self.columns, [self._ix, self._iy, self._ih])
        try:
            return self._scene.render(pose[:, 0], pose[:, 1], pose[:, 2] * self._heading_scale)
        except RuntimeError as e:
            if is_no_device(e):
                raise no_device_error("sapien-indoor", e) from None
            raise

    def close(self) -> None:
        if self._scene is not None:
            self._scene.close()
            self._scene = None


def _make_scene(layout, config: IndoorSensorConfig):
    try:
        import sapien  # noqa: F401
    except ImportError as e:  # pragma: no cover - sapien is a dependency
        raise UserError(f"sapien-indoor: SAPIEN is not importable ({e}); `pip install sapien>=3.0`") from None
    from .scene import IndoorScene

    try:
        return IndoorScene(layout, config)
    except RuntimeError as e:
        if is_no_device(e):
            raise no_device_error("sapien-indoor", e) from None
        raise

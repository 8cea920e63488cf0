"""The `pendulum-camera` sensor: a grayscale picture of the pendulum, drawn with numpy.

The pivot sits at the centre of a square image; the rod points up at theta = 0 and turns to the
right (towards +x in the picture) for theta > 0. Each pixel's grey level is the area-weighted
coverage of the rod and the bob at the rod's tip (one-pixel anti-aliasing), so small angle
changes change the picture smoothly. An optional glare spot, fixed in the image, stands in for a
reflection a real camera might see. Images are uint8 [B, size, size]; the same angle always gives
the same picture, and one image depends only on its own angle.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from visreach.core.contracts import Sensor, System
from visreach.core.errors import UserError


class PendulumGlare(BaseModel):
    model_config = ConfigDict(extra="forbid")

    x: float = Field(0.8, ge=0, le=1, description="horizontal position, as a fraction of the image width")
    y: float = Field(0.15, ge=0, le=1, description="vertical position from the top, as a fraction of the height")
    radius: float = Field(2.0, gt=0, description="radius in pixels")
    level: int = Field(200, ge=0, le=255, description="grey level of the spot")


class PendulumCameraConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    size: int = Field(32, ge=8, le=512, description="image width and height in pixels")
    angle: str = Field("theta", description="state holding the angle from upright (rad); must be in depends_on")
    rod_length: float = Field(0.4, gt=0, le=0.5, description="rod length as a fraction of the image size")
    rod_width: float = Field(2.0, gt=0, description="rod width in pixels")
    bob_radius: float = Field(2.5, ge=0, description="radius of the bob at the rod's tip in pixels (0: no bob)")
    rod_level: int = Field(255, ge=0, le=255, description="grey level of the rod and bob")
    background: int = Field(20, ge=0, le=255, description="grey level of the background")
    glare: PendulumGlare | None = Field(None, description="a bright spot fixed in the image (a reflection); none by default")


class PendulumCamera(Sensor):
    """A size x size grayscale picture (uint8) of the pendulum rod and bob."""

    name = "pendulum-camera"
    Config = PendulumCameraConfig
    chunk = 1024  # images drawn at once, to bound the memory of the float work arrays

    @classmethod
    def check(cls, config: PendulumCameraConfig, system: System) -> None:
        columns = system.depends_on or system.states
        if config.angle not in columns:
            raise UserError(f"sensor.config.angle: the camera needs the angle state {config.angle!r} in "
                            f"sensor.depends_on (got {list(columns)})")

    def __init__(self, config: PendulumCameraConfig, system: System):
        super().__init__(config, system)
        self.check(config, system)
        self._column = (system.depends_on or system.states).index(config.angle)
        n = config.size
        centres = np.arange(n, dtype=np.float64) + 0.5
        self._cols, self._rows = np.meshgrid(centres, centres, indexing="xy")  # [row, col] arrays
        self._pivot = (n / 2.0, n / 2.0)
        glare = config.glare
        if glare is not None:
            d = np.hypot(self._cols - glare.x * n, self._rows - glare.y * n)
            self._glare = np.clip(glare.radius + 0.5 - d, 0.0, 1.0) * glare.level
        else:
            self._glare = None

    def observe(self, states: np.ndarray) -> np.ndarray:
        states = np.asarray(states, dtype=np.float64)
        out = np.empty((states.shape[0], self.config.size, self.config.size), dtype=np.uint8)
        for start in range(0, states.shape[0], self.chunk):
            stop = min(start + self.chunk, states.shape[0])
            out[start:stop] = self._draw(states[start:stop, self._column])
        return out

    def _draw(self, theta: np.ndarray) -> np.ndarray:
        cfg = self.config
        length = cfg.rod_length * cfg.size
        px, py = self._pivot
        dx = (length * np.sin(theta))[:, None, None]   # tip minus pivot, in pixels (y down)
        dy = (-length * np.cos(theta))[:, None, None]
        qx, qy = self._cols[None] - px, self._rows[None] - py
        t = np.clip((qx * dx + qy * dy) / (length * length), 0.0, 1.0)
        dist = np.hypot(qx - t * dx, qy - t * dy)
        cover = np.clip(cfg.rod_width / 2 + 0.5 - dist, 0.0, 1.0)
        if cfg.bob_radius > 0:
            bob = np.clip(cfg.bob_radius + 0.5 - np.hypot(qx - dx, qy - dy), 0.0, 1.0)
            cover = np.maximum(cover, bob)
        image = cfg.background + (cfg.rod_level - cfg.background) * cover
        if self._glare is not None:
            image = np.maximum(image, self._glare[None])
        return np.clip(np.rint(image), 0, 255).astype(np.uint8)

"""The `pendulum-moments` policy: the angle from image moments, then a saturated PD law.

encode (once per image): the pixels brighter than `threshold`, weighted by how much brighter, have
a centroid; the rod and bob are symmetric about the rod's axis, so the direction from the pivot (the
image centre) to that centroid is the rod's angle. Anything else bright in the picture (a glare
spot) pulls the centroid, and the estimate, towards it.

act: u = clip(-(gains.angle * theta_est + gains.rate * omega), -max_torque, max_torque), with the
true rate omega (the camera gives no velocity).
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from visreach.core.contracts import Action, Policy, System
from visreach.core.errors import UserError


class MomentsGains(BaseModel):
    model_config = ConfigDict(extra="forbid")

    angle: float = Field(20.0, description="torque (N m) per radian of estimated angle")
    rate: float = Field(5.0, description="torque (N m) per rad/s of angular rate")


class MomentsConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    threshold: int = Field(100, ge=0, le=254, description="grey level above which a pixel counts as the rod")
    gains: MomentsGains = Field(default_factory=MomentsGains, description="PD gains of the law")
    max_torque: float = Field(6.0, gt=0, description="the torque saturates at +-max_torque (N m)")
    rate: str = Field("omega", description="state holding the angular rate (rad/s)")
    angle: str = Field("theta", description="state the estimate theta_est estimates (rad from upright)")


class MomentsPolicy(Policy):
    """Angle from the image's first moments; saturated PD torque on the estimate and the true rate."""

    name = "pendulum-moments"
    Config = MomentsConfig
    diagnostics = ("theta_est",)

    @classmethod
    def state_estimates(cls, config: MomentsConfig) -> dict[str, str]:
        return {"theta_est": config.angle}

    @classmethod
    def check(cls, config: MomentsConfig, system: System) -> None:
        for key in ("rate", "angle"):
            if getattr(config, key) not in system.states:
                raise UserError(f"{key}: {getattr(config, key)!r} is not a state ({', '.join(system.states)})")
        if len(system.controls) != 1:
            raise UserError(f"policy: the law gives one torque, but the system has {len(system.controls)} "
                            f"controls ({', '.join(system.controls) or 'none'})")

    def __init__(self, config: MomentsConfig, system: System):
        super().__init__(config, system)
        self.check(config, system)
        self._rate = system.states.index(config.rate)

    def encode(self, observations: np.ndarray) -> np.ndarray:
        images = np.asarray(observations, dtype=np.float64)
        if images.ndim != 3:
            raise ValueError(f"{self.name}: expected grayscale images [B, H, W], got shape {images.shape}")
        b, h, w = images.shape
        weight = np.maximum(images - self.config.threshold, 0.0).reshape(b, h * w)
        cols = (np.arange(w, dtype=np.float64) + 0.5 - w / 2.0)[None, :].repeat(h, 0).reshape(h * w)
        rows = (np.arange(h, dtype=np.float64) + 0.5 - h / 2.0)[:, None].repeat(w, 1).reshape(h * w)
        total = weight.sum(axis=1)
        mx = (weight * cols).sum(axis=1)  # row by row: each estimate depends on its own image only
        my = (weight * rows).sum(axis=1)
        # up in the picture is -rows; an empty picture (nothing above threshold) reads as upright
        theta = np.where(total > 0, np.arctan2(mx, -my), 0.0)
        return theta[:, None]

    def act(self, features: np.ndarray, states: np.ndarray) -> Action:
        theta_est = np.asarray(features, dtype=np.float64)[:, 0]
        omega = np.asarray(states, dtype=np.float64)[:, self._rate]
        g = self.config.gains
        u = np.clip(-(g.angle * theta_est + g.rate * omega), -self.config.max_torque, self.config.max_torque)
        return Action(controls=u[:, None], diagnostics={"theta_est": theta_est.copy()})

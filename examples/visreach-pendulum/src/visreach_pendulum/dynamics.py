"""The `pendulum` dynamics: an inverted pendulum with viscous damping, torque at the pivot.

    theta' = omega
    omega' = (g / l) sin(theta) - b / (m l^2) omega + u / (m l^2)

theta is measured from upright (rad), so theta = 0 is the unstable equilibrium the controller holds.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from visreach.core.contracts import Dynamics, System
from visreach.core.errors import UserError


class PendulumConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    gravity: float = Field(9.81, gt=0, description="gravitational acceleration g (m/s^2)")
    length: float = Field(1.0, gt=0, description="rod length l (m), pivot to bob")
    mass: float = Field(1.0, gt=0, description="bob mass m (kg); the rod is massless")
    damping: float = Field(0.1, ge=0, description="viscous damping b at the pivot (N m s/rad)")
    angle: str = Field("theta", description="state holding the angle from upright (rad)")
    rate: str = Field("omega", description="state holding the angular rate (rad/s)")
    torque: str = Field("u", description="control holding the pivot torque (N m)")


class PendulumDynamics(Dynamics):
    """An inverted pendulum: angle from upright and rate, driven by a pivot torque."""

    name = "pendulum"
    Config = PendulumConfig

    @classmethod
    def check(cls, config: PendulumConfig, system: System) -> None:
        # "policy.config.x: message" and "system.dynamics.config.x: message" name the place in the
        # spec; `visreach validate` then points at that key's line.
        for key, group, names in (("angle", "states", system.states), ("rate", "states", system.states),
                                  ("torque", "controls", system.controls)):
            value = getattr(config, key)
            if value not in names:
                raise UserError(f"system.dynamics.config.{key}: {value!r} is not one of the {group} "
                                f"({', '.join(names) or 'none'})")
        if len(system.states) != 2 or config.angle == config.rate:
            raise UserError(f"system.dynamics.config: the pendulum has two states (angle and rate), "
                            f"the spec declares {', '.join(system.states)}")

    def __init__(self, config: PendulumConfig, system: System):
        super().__init__(config, system)
        self.check(config, system)
        self._angle = system.states.index(config.angle)
        self._rate = system.states.index(config.rate)
        self._torque = system.controls.index(config.torque)
        inertia = config.mass * config.length**2
        self._k = (config.gravity / config.length, config.damping / inertia, 1.0 / inertia)

    def f(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        states = np.asarray(states, dtype=np.float64)
        controls = np.asarray(controls, dtype=np.float64)
        theta, omega = states[:, self._angle], states[:, self._rate]
        u = controls[:, self._torque]
        gl, damp, inv = self._k
        out = np.empty_like(states)
        out[:, self._angle] = omega
        out[:, self._rate] = gl * np.sin(theta) - damp * omega + inv * u
        return out

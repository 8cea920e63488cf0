"""The `expert-waypoint` policy: the indoor case's ideal controller.

It knows the map and the true pose: the map expert's waypoint (fast marching on the layout's
occupancy) goes through the same spline planner as `waypoint-nav`'s network, so the difference
between the two tubes is what the camera and the network cost.

    policy:
      type: expert-waypoint
      config: {layout: layouts/office.yaml, goal: [11.0, 9.5]}

Pair it with the state sensor over the pose: `sensor: {type: state, depends_on: [x, y, theta]}`.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from visreach.core.contracts import Action, Policy, SpecPath, System
from visreach.core.errors import UserError
from visreach.worlds.layout import load_layout

from .expert import Expert
from .policy import StateNames
from .spline import Limits, first_controls


class ExpertWaypointConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    layout: SpecPath = Field(..., description="floor layout the expert plans on, relative to the spec's folder")
    goal: tuple[float, float] = Field(..., description="goal position (x, y) in the world frame (m)")
    inflate: float = Field(0.18, ge=0, description="robot radius the expert keeps clear of obstacles (m)")
    lookahead: float = Field(1.0, gt=0, description="distance along the optimal path to the waypoint (m)")
    clearance: float = Field(0.3, ge=0, description="the expert's path keeps about this clearance (m) from the inflated obstacles where it can; 0: the shortest path")
    slow: float = Field(0.25, gt=0, le=1, description="relative path speed at zero clearance: how strongly the path avoids hugging obstacles")
    states: StateNames = Field(default_factory=StateNames, description="names of the states the policy reads")
    limits: Limits = Field(default_factory=Limits, description="speed, turn-rate and acceleration limits of the planner")


class ExpertWaypointPolicy(Policy):
    """The map expert's waypoint from the true pose, planned with waypoint-nav's spline."""

    name = "expert-waypoint"
    Config = ExpertWaypointConfig
    diagnostics = ("wp_x", "wp_y", "wp_theta", "plan_T", "feasible")

    @classmethod
    def check(cls, config: ExpertWaypointConfig, system: System) -> None:
        pose = (config.states.x, config.states.y, config.states.theta)
        observed = system.depends_on or system.states
        missing = [n for n in pose if n not in observed]
        if missing:
            raise UserError(f"policy.config.states: the sensor does not observe {', '.join(missing)}; "
                            f"use sensor: {{type: state, depends_on: [{', '.join(pose)}]}}")
        for n in (config.states.v, config.states.omega):
            if n not in system.states:
                raise UserError(f"policy.config.states: the system has no state {n!r}")
        load_layout(config.layout)

    def __init__(self, config: ExpertWaypointConfig, system: System):
        super().__init__(config, system)
        self.check(config, system)
        self.expert = Expert(load_layout(config.layout), config.goal, inflate=config.inflate,
                             lookahead=config.lookahead, clearance=config.clearance, slow=config.slow)
        observed = system.depends_on or system.states
        s = config.states
        self._pose = [observed.index(n) for n in (s.x, s.y, s.theta)]
        self._vel = [system.states.index(s.v), system.states.index(s.omega)]

    def encode(self, observations: np.ndarray) -> np.ndarray:
        """The true pose -> the expert's robot-frame waypoint, once per pose."""
        poses = np.asarray(observations, dtype=np.float64)[:, self._pose]
        if poses.shape[0] == 0:
            return np.zeros((0, 3))
        _, local, _ = self.expert.waypoints(poses)
        return np.asarray(local, dtype=np.float64)

    def act(self, features: np.ndarray, states: np.ndarray) -> Action:
        states = np.asarray(states, dtype=np.float64)
        wp = np.asarray(features, dtype=np.float64).reshape(len(states), 3)
        v, om = states[:, self._vel[0]], states[:, self._vel[1]]
        a, alpha, T, feasible = first_controls(v, om, wp, self.config.limits)
        return Action(np.stack([a, alpha], axis=1), {
            "wp_x": wp[:, 0], "wp_y": wp[:, 1], "wp_theta": wp[:, 2], "plan_T": T, "feasible": feasible.astype(np.float64),
        })

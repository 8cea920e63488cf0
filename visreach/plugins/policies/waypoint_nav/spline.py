"""The third-order spline planner of the waypoint navigation pipeline (after LB-WayPtNav).

In the robot's frame (x ahead, y left) a cubic Hermite curve P(s), s in [0, 1], runs from the robot
(0, 0), leaving along its heading with the robot's speed, to the waypoint (wx, wy), arriving along
the waypoint heading wtheta. With s = t / T the planned speed is |P'(s)| / T and the planned turn
rate is the curvature times the speed. The duration T is the smallest of `durations` (1.5 s to 6 s)
at which the plan keeps v <= v_max and |omega| <= omega_max everywhere; when none does, T = t_max
and the plan is marked infeasible (its speeds are then clipped to the limits when it is followed).

The control is the plan's first step, as in the paper's code: the accelerations that take the
robot's (v, omega) to the plan's (v, omega) at t = control_dt, clipped to the acceleration limits:
a = (v_plan(dt) - v) / dt, alpha = (omega_plan(dt) - omega) / dt.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator


class Limits(BaseModel):
    model_config = ConfigDict(extra="forbid")

    v_max: float = Field(0.6, gt=0.0, description="speed limit (m/s); speeds are in [0, v_max]")
    omega_max: float = Field(1.1, gt=0.0, description="turn-rate limit (rad/s)")
    t_min: float = Field(1.5, gt=0.0, description="shortest plan duration (s)")
    t_max: float = Field(6.0, gt=0.0, description="longest plan duration (s)")
    durations: int = Field(19, ge=2, le=200, description="candidate durations between t_min and t_max")
    samples: int = Field(41, ge=5, le=1000, description="points per plan at which the limits are checked")
    v_start_min: float = Field(0.15, ge=0.0, description="the curve leaves the robot at least this fast (m/s)")
    control_dt: float = Field(0.1, gt=0.0, le=2.0, description="time step whose accelerations are the control (s)")
    a_max: float = Field(1.0, gt=0.0, description="limit on the linear acceleration control (m/s^2)")
    alpha_max: float = Field(2.0, gt=0.0, description="limit on the angular acceleration control (rad/s^2)")

    @model_validator(mode="after")
    def _order(self):
        if self.t_max < self.t_min:
            raise ValueError(f"t_max ({self.t_max}) must be at least t_min ({self.t_min})")
        return self


@dataclass(frozen=True)
class Plan:
    duration: np.ndarray  # [B] s
    feasible: np.ndarray  # [B] bool
    t: np.ndarray  # [B, N] s
    x: np.ndarray  # [B, N] robot frame
    y: np.ndarray
    theta: np.ndarray
    v: np.ndarray
    omega: np.ndarray


def _basis(s):
    s2, s3 = s * s, s * s * s
    h = (2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2)
    d = (6 * s2 - 6 * s, 3 * s2 - 4 * s + 1, -6 * s2 + 6 * s, 3 * s2 - 2 * s)
    dd = (12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2)
    return h, d, dd


def _curve(s, T, v0, wx, wy, wt, v_start_min):
    """Positions, first and second s-derivatives of the Hermite curves. s [..., N]; T, v0, w* [...]."""
    k0 = np.maximum(v0, v_start_min) * T
    d = np.maximum(np.hypot(wx, wy), 1e-3)
    m0 = (k0, np.zeros_like(k0))
    m1 = (d * np.cos(wt), d * np.sin(wt))
    h, dh, ddh = _basis(s)
    ex = lambda a: np.asarray(a)[..., None]  # noqa: E731
    out = []
    for basis in (h, dh, ddh):
        px = basis[1] * ex(m0[0]) + basis[2] * ex(wx) + basis[3] * ex(m1[0])
        py = basis[1] * ex(m0[1]) + basis[2] * ex(wy) + basis[3] * ex(m1[1])
        out.append((px, py))
    return out


def _rates(T, v0, wx, wy, wt, s, v_start_min):
    (_, _), (dx, dy), (ddx, ddy) = _curve(s, T, v0, wx, wy, wt, v_start_min)
    speed2 = dx * dx + dy * dy
    v = np.sqrt(speed2) / np.asarray(T)[..., None]
    omega = (dx * ddy - dy * ddx) / np.maximum(speed2, 1e-12) / np.asarray(T)[..., None]
    return v, omega


def choose_duration(v0, waypoints, limits: Limits) -> tuple[np.ndarray, np.ndarray]:
    """The shortest feasible duration [B] of each plan and whether one was feasible [B]."""
    v0 = np.asarray(v0, dtype=np.float64)
    wx, wy, wt = (np.asarray(waypoints[:, i], dtype=np.float64) for i in range(3))
    Ts = np.linspace(limits.t_min, limits.t_max, limits.durations)
    s = np.linspace(0.0, 1.0, limits.samples)
    B = len(v0)
    best = np.full(B, limits.t_max)
    feasible = np.zeros(B, dtype=bool)
    for T in Ts:  # ascending: the first feasible one is the shortest
        todo = ~feasible
        if not todo.any():
            break
        Tb = np.full(int(todo.sum()), T)
        v, om = _rates(Tb, v0[todo], wx[todo], wy[todo], wt[todo], s, limits.v_start_min)
        ok = (v.max(axis=1) <= limits.v_max + 1e-9) & (np.abs(om).max(axis=1) <= limits.omega_max + 1e-9)
        idx = np.flatnonzero(todo)[ok]
        best[idx] = T
        feasible[idx] = True
    return best, feasible


def plan(v0, waypoints, limits: Limits, samples: int | None = None) -> Plan:
    """Plans [B] from the robot (speed v0 [B]) to robot-frame waypoints [B, 3] (x, y, theta)."""
    waypoints = np.asarray(waypoints, dtype=np.float64).reshape(-1, 3)
    v0 = np.asarray(v0, dtype=np.float64).reshape(-1)
    T, feasible = choose_duration(v0, waypoints, limits)
    s = np.linspace(0.0, 1.0, samples or limits.samples)
    wx, wy, wt = waypoints[:, 0], waypoints[:, 1], waypoints[:, 2]
    (px, py), (dx, dy), (ddx, ddy) = _curve(s, T, v0, wx, wy, wt, limits.v_start_min)
    speed2 = dx * dx + dy * dy
    v = np.sqrt(speed2) / T[:, None]
    omega = (dx * ddy - dy * ddx) / np.maximum(speed2, 1e-12) / T[:, None]
    theta = np.arctan2(dy, dx)
    return Plan(T, feasible, s[None, :] * T[:, None], px, py, theta, v, omega)


def first_controls(v0, omega0, waypoints, limits: Limits) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(a [B], alpha [B], duration [B], feasible [B]) of the plans' first control step."""
    waypoints = np.asarray(waypoints, dtype=np.float64).reshape(-1, 3)
    v0 = np.asarray(v0, dtype=np.float64).reshape(-1)
    omega0 = np.asarray(omega0, dtype=np.float64).reshape(-1)
    T, feasible = choose_duration(v0, waypoints, limits)
    s1 = np.minimum(limits.control_dt / T, 1.0)[:, None]
    v1, om1 = _rates(T, v0, waypoints[:, 0], waypoints[:, 1], waypoints[:, 2], s1, limits.v_start_min)
    v1 = np.clip(v1[:, 0], 0.0, limits.v_max)
    om1 = np.clip(om1[:, 0], -limits.omega_max, limits.omega_max)
    dt = limits.control_dt
    a = np.clip((v1 - v0) / dt, -limits.a_max, limits.a_max)
    alpha = np.clip((om1 - omega0) / dt, -limits.alpha_max, limits.alpha_max)
    return a, alpha, T, feasible

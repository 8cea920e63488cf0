"""Closed-loop rollouts with the real sensor and policy at every step (no grid interpolation)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import plugin_outputs as outputs
from .errors import UserError
from .loader import Variant
from .sets import ProblemSets

# The most steps one rollout takes: 8 s at a step of 0.1 ms. Each step runs the sensor (a render) and
# the policy, so a horizon of 1e7 s or a step of 1e-300 s would otherwise run for ever, or overflow.
MAX_STEPS = 100_000


def step_count(horizon: float, dt: float, options: str = "the horizon and the step") -> int:
    """The number of steps of `dt` that cover `horizon`; a UserError naming `options` where that is not
    a finite number of at most MAX_STEPS."""
    if not (math.isfinite(horizon) and math.isfinite(dt) and horizon > 0 and dt > 0):
        raise UserError(f"{options}: the horizon ({horizon:g} s) and the step ({dt:g} s) must be positive, finite numbers")
    ratio = horizon / dt
    if not math.isfinite(ratio) or ratio > MAX_STEPS:
        count = f"{ratio:.3g}" if math.isfinite(ratio) else "over 1e308"
        raise UserError(f"{options}: a horizon of {horizon:g} s in steps of {dt:g} s is {count} steps, more than "
                        f"the {MAX_STEPS:,} a rollout may take (each step renders and runs the policy); use a larger "
                        "step or a shorter horizon")
    return int(math.ceil(ratio - 1e-9))


@dataclass(frozen=True)
class Rollout:
    times: np.ndarray  # [T]
    states: np.ndarray  # [T, B, n]
    controls: np.ndarray  # [T, B, m]
    failed: np.ndarray  # [B] bool
    failure_time: np.ndarray  # [B], NaN where it did not fail
    observations: list | None = None  # per step, [B, ...], when kept


class ClosedLoop:
    """x' = f(x, pi(S(x))) with the variant's own plugins, in this process."""

    def __init__(self, variant: Variant):
        self.variant = variant
        s = variant.system
        self.sensor = variant.sensor.create(s)
        self.policy = variant.policy.create(s)
        self.dynamics = variant.dynamics.create(s)
        self.pose_index = [s.states.index(n) for n in s.depends_on]
        self.sets = ProblemSets.of(variant)

    def control(self, states: np.ndarray, keep: list | None = None) -> np.ndarray:
        v, b = self.variant, states.shape[0]
        sensor, policy = f"sensor {v.sensor.name!r}", f"policy {v.policy.name!r}"
        observations = outputs.batch(self.sensor.observe(states[:, self.pose_index]), b, f"{sensor} observe()",
                                     "observations")
        if keep is not None:
            keep.append(observations)
        features = outputs.batch(self.policy.encode(observations), b, f"{policy} encode()", "features")
        return outputs.controls(self.policy.act(features, states), b, len(v.system.controls), policy)[0]

    def derivative(self, states: np.ndarray, keep: list | None = None) -> tuple[np.ndarray, np.ndarray]:
        u = self.control(states, keep)
        f = outputs.derivatives(self.dynamics.f(states, u), states.shape[0], states.shape[1],
                                f"dynamics {self.variant.dynamics.name!r}")
        return f, u

    def failing(self, states: np.ndarray) -> np.ndarray:
        """True where a state counts as failed: in the failure set (brt) or in an obstacle (brat)."""
        if self.variant.spec.analysis.type == "brat":
            if self.sets.obstacle is None:
                return np.zeros(states.shape[0], bool)
            return self.sets.obstacle(states) <= 0
        return self.sets.target(states) <= 0

    def reached_goal(self, states: np.ndarray) -> np.ndarray:
        return self.sets.target(states) <= 0

    def rollout(self, x0: np.ndarray, horizon: float, dt: float, keep_observations: bool = False,
                hold: bool = False, live_only: bool = False) -> Rollout:
        """RK4 from each row of x0. hold=True keeps the control fixed over each step (one
        observation per step, like a camera at 1/dt Hz); otherwise the policy is queried at every
        RK stage, which matches the continuous-time feedback that the tube assumes.

        live_only=True (with hold) observes only the rollouts that have not ended, in one sensor and
        policy call per step: the ended ones keep their last control and stay where they ended, so
        the outcomes are those of hold=True, with fewer renders."""
        if live_only and (keep_observations or not hold):
            raise ValueError("live_only needs hold=True and keep_observations=False")
        x = np.array(x0, dtype=np.float64, copy=True)
        steps = step_count(horizon, dt)
        times, xs, us = [0.0], [x.copy()], []
        kept = [] if keep_observations else None
        failed = self.failing(x)
        t_fail = np.where(failed, 0.0, np.nan)
        done = failed.copy()
        if self.variant.spec.analysis.type == "brat":
            done |= self.reached_goal(x)
        for k in range(steps):
            if done.all():  # every rollout has ended: more steps would only repeat where they stopped
                break
            h = min(dt, horizon - k * dt)
            if live_only:
                u = us[-1].copy() if us else np.zeros((x.shape[0], len(self.variant.system.controls)))
                u[~done] = self.control(x[~done])
                k1 = np.asarray(self.dynamics.f(x, u), dtype=np.float64)
            else:
                k1, u = self.derivative(x, kept)
            if hold:
                f = lambda s: np.asarray(self.dynamics.f(s, u))  # noqa: E731
                k2 = f(x + 0.5 * h * k1)
                k3 = f(x + 0.5 * h * k2)
                k4 = f(x + h * k3)
            else:
                k2, _ = self.derivative(x + 0.5 * h * k1)
                k3, _ = self.derivative(x + 0.5 * h * k2)
                k4, _ = self.derivative(x + h * k3)
            step = h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            x = np.where(done[:, None], x, x + step)  # finished rollouts stay where they ended
            us.append(u)
            times.append(times[-1] + h)
            xs.append(x.copy())
            now = self.failing(x) & ~done
            t_fail[now] = times[-1]
            failed |= now
            done |= now
            if self.variant.spec.analysis.type == "brat":
                done |= self.reached_goal(x)
        us.append(us[-1] if us else np.zeros((x.shape[0], len(self.variant.system.controls))))
        if self.variant.spec.analysis.type == "brat":
            failed = failed | ~self.reached_goal(x)  # neither reached the goal nor crashed: still a failure
        return Rollout(np.array(times), np.stack(xs), np.stack(us), failed, t_fail, kept)

    def close(self) -> None:
        for p in (self.sensor, self.policy, self.dynamics, self.sets):
            p.close()

"""Plugins for the kit's own tests: one good example of each kind, and ones that break one rule each.

They live at module level so that the kit's spawned worker can import them (by this module's name,
which pytest's rootdir-relative import puts on sys.path).
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from visreach.core.contracts import Action, Dynamics, Policy, Sensor, SetSource, Solver
from visreach.core.errors import UserError
from visreach.core.problem import Solution

OFFSET = 0.0  # set in the main process only by a test: a spawned worker sees 0


class GainConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")
    gain: float = Field(2.0, description="factor")


class GoodSensor(Sensor):
    name = "kit-good-sensor"
    Config = GainConfig

    @classmethod
    def check(cls, config, system):
        if config.gain == 0:
            raise UserError("sensor.config.gain: must not be 0")

    def observe(self, states):
        return self.config.gain * np.asarray(states, dtype=np.float64)


class NoisySensor(GoodSensor):
    name = "kit-noisy"

    def observe(self, states):
        return states + np.random.default_rng().normal(size=states.shape)


class EmptyCrashSensor(GoodSensor):
    name = "kit-empty-crash"

    def observe(self, states):
        return states / np.abs(states).max()  # max of an empty array raises


class WrongRowsSensor(GoodSensor):
    name = "kit-wrong-rows"

    def observe(self, states):
        return np.zeros((states.shape[0] + 1, 2))


class ListSensor(GoodSensor):
    name = "kit-list"

    def observe(self, states):
        return states.tolist()


class ObjectSensor(GoodSensor):
    name = "kit-object"

    def observe(self, states):
        return np.array([object()] * len(states), dtype=object)


class LooseConfig(BaseModel):
    gain: float = Field(2.0, description="factor")


class LooseSensor(GoodSensor):
    name = "kit-loose"
    Config = LooseConfig


class BareConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")
    gain: float = 2.0


class BareSensor(GoodSensor):
    name = "kit-bare"
    Config = BareConfig


class BatchMeanSensor(GoodSensor):
    name = "kit-batch-mean"

    def observe(self, states):
        return states - states.mean(axis=0) if len(states) else states.copy()


class BatchLeakSensor(GoodSensor):
    """Each row takes a thousandth of the batch's mean: far less than the output, far more than rounding."""

    name = "kit-batch-leak"

    def observe(self, states):
        return states + 1e-3 * states.mean(axis=0) if len(states) else states.copy()


class MainProcessSensor(GoodSensor):
    name = "kit-main-process"

    def observe(self, states):
        return states + OFFSET


class BadCloseSensor(GoodSensor):
    name = "kit-bad-close"

    def __init__(self, config, system):
        super().__init__(config, system)
        self.closed = False

    def close(self):
        if self.closed:
            raise RuntimeError("already closed")
        self.closed = True


class CrashingCheckSensor(GoodSensor):
    name = "kit-crashing-check"

    @classmethod
    def check(cls, config, system):
        if config.gain == 0:
            raise ZeroDivisionError("gain 0")


class GoodPolicy(Policy):
    name = "kit-good-policy"
    Config = GainConfig
    diagnostics = ("est",)

    def encode(self, observations):
        return np.asarray(observations, dtype=np.float64)[:, :1] * 1.0

    def act(self, features, states):
        u = -self.config.gain * features[:, :1]
        return Action(u, {"est": features[:, 0].copy()})


class UndeclaredPolicy(GoodPolicy):
    name = "kit-undeclared"
    diagnostics = ()


class FlatControlsPolicy(GoodPolicy):
    name = "kit-flat-controls"

    def act(self, features, states):
        return Action(-features[:, 0], {"est": features[:, 0].copy()})


class NotActionPolicy(GoodPolicy):
    name = "kit-not-action"

    def act(self, features, states):
        return -features


class NaNPolicy(GoodPolicy):
    name = "kit-nan"

    def act(self, features, states):
        u = np.where(features[:, :1] > 0, np.nan, 0.0)
        return Action(u, {"est": features[:, 0].copy()})


class GoodDynamics(Dynamics):
    name = "kit-good-dynamics"

    def f(self, states, controls):
        out = np.zeros_like(states)
        out[:, 0] = controls[:, 0]
        return out


class IntDynamics(GoodDynamics):
    name = "kit-int-dynamics"

    def f(self, states, controls):
        return np.zeros(states.shape, dtype=np.int64)


class HopefulSolver(Solver):
    """Claims nothing fails: value +1 everywhere, so its brt tube misses the failure set."""

    name = "kit-hopeful"

    def solve(self, problem, progress=None):
        if progress:
            progress(problem.horizon)
        snaps = {t: np.ones(problem.grid.shape) for t in problem.output_times}
        return Solution(np.ones(problem.grid.shape), problem.horizon, 1, "horizon", snaps)


class TargetSolver(HopefulSolver):
    """The value is the target itself (a zero horizon's answer): a valid, if lazy, brt solution."""

    name = "kit-target"

    def solve(self, problem, progress=None):
        if progress:
            progress(0.0)
            progress(problem.horizon)
        snaps = {t: problem.target.copy() for t in problem.output_times}
        return Solution(problem.target.copy(), problem.horizon, 1, "horizon", snaps)


class BackwardsProgressSolver(TargetSolver):
    name = "kit-backwards"

    def solve(self, problem, progress=None):
        if progress:
            progress(problem.horizon)
            progress(0.0)
        return super().solve(problem, None)


class NoSnapshotSolver(TargetSolver):
    name = "kit-no-snapshots"

    def solve(self, problem, progress=None):
        s = super().solve(problem, progress)
        return Solution(s.value, s.time, s.steps, s.stop_reason, {})


class NamedConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")
    names: list[str] = Field(["a", "b"], description="diagnostic names")


class ConfigDiagnosticsPolicy(GoodPolicy):
    """Its diagnostics come from its config, declared through diagnostics_for."""

    name = "kit-config-diagnostics"
    Config = NamedConfig
    diagnostics = ()

    @classmethod
    def diagnostics_for(cls, config):
        return tuple(config.names)

    def act(self, features, states):
        return Action(-features[:, :1], {n: features[:, 0].copy() for n in self.config.names})


class RepeatedDiagnosticsPolicy(ConfigDiagnosticsPolicy):
    name = "kit-repeated-diagnostics"

    @classmethod
    def diagnostics_for(cls, config):
        return ("a", "a")


class HalfPlane(SetSource):
    """The set x0 <= 0 (a set source needs no file to be one)."""

    name = "kit-half-plane"

    def level(self, states):
        return np.asarray(states, dtype=np.float64)[:, 0].copy()


class EstimatingPolicy(GoodPolicy):
    """Declares that its diagnostic `est` estimates the state x."""

    name = "kit-estimating"

    @classmethod
    def state_estimates(cls, config):
        return {"est": "x"}


class StrayEstimatesPolicy(GoodPolicy):
    name = "kit-stray-estimates"

    @classmethod
    def state_estimates(cls, config):
        return {"not_a_diagnostic": "x"}


class EstimatesNoStatePolicy(GoodPolicy):
    name = "kit-estimates-no-state"

    @classmethod
    def state_estimates(cls, config):
        return {"est": "speed"}


class PosedSensor(GoodSensor):
    name = "kit-posed"

    @classmethod
    def pose_states(cls, config):
        return ("x", "y", "x")


class WrongLengthSet(HalfPlane):
    name = "kit-wrong-length-set"

    def level(self, states):
        return np.zeros((len(states), 2))


class NaNSet(HalfPlane):
    name = "kit-nan-set"

    def level(self, states):
        return np.full(len(states), np.nan)


class WrongPartsSet(HalfPlane):
    """Names its parts, but one name short."""

    name = "kit-wrong-parts-set"

    def parts(self, states):
        return ["the half plane"] * (len(states) - 1)

"""The `monitored` policy: an inner policy watched by a failure classifier, with a fallback that takes
over when the classifier fires (Gupta, Chakraborty and Bansal 2023).

    policy:
      type: monitored
      config:
        inner: {type: tiny-taxinet, config: {weights: models/tiny_taxinet.pt, law: {phi: ..., v: 5}}}
        classifier: models/taxinet_monitor.pt      # from `visreach train-monitor`
        threshold: 0.5
        fallback: {law: {phi: "-0.74 * cte - 0.44 * he", v: 1.0}}   # or {policy: {type, config}}
        armed: "v > 0"          # optional: where the monitor is consulted at all (default: everywhere)

A fallback law is written over the inner policy's diagnostics (its estimates), the states and the
parameters. `armed` is an expression over the states and parameters, true (non-zero) where the monitor
may fire: a controller knows its own speed without the camera, and a stopped aircraft's fallback
changes nothing, so a monitor that fires there raises an alarm with nothing to mitigate. Every state's
diagnostics hold the inner's, plus `monitor_score` (the classifier's failure
probability) and `monitor_fires` (1 where the fallback acted), so the report maps where it fires.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, ValidationError, ValidationInfo, field_validator, model_validator

from ...core.contracts import Action, Policy, System
from ...core.collector import validation_issues
from ...core.errors import UserError
from ...core.source import dotted
from ...core.expr import BatchFunction
from ...core.hookspecs import hookimpl

DIAGNOSTICS = ("monitor_score", "monitor_fires")


class PolicyChoice(BaseModel):
    model_config = ConfigDict(extra="forbid")
    type: str = Field(description="A registered policy plugin (see `visreach plugins`).")
    config: dict[str, Any] = Field(default_factory=dict, description="That policy's own config.")
    _validated: BaseModel = PrivateAttr()

    @model_validator(mode="after")
    def _known(self, info: ValidationInfo):
        try:
            registration = _registration(self.type)
        except UserError as exc:
            raise ValueError(str(exc)) from None
        try:
            self._validated = registration.cls.Config.model_validate(self.config, context=info.context)
        except ValidationError as exc:
            # in the spec's terms, as the loader says the outer config's problems
            problems = "; ".join(f"config.{dotted(loc)}: {message}" if loc else f"config: {message}"
                                 for loc, message, _, _ in validation_issues(exc, self.config, registration.cls.Config))
            raise ValueError(f"the {self.type} policy's {problems}") from None
        return self

    @property
    def validated(self) -> BaseModel:
        """The inner plugin's own config model."""
        return self._validated


class Fallback(BaseModel):
    model_config = ConfigDict(extra="forbid")
    law: dict[str, str | float] | None = Field(
        None, description="One expression per control over the inner policy's diagnostics, the states and parameters.")
    policy: PolicyChoice | None = Field(None, description="Or a second policy that takes over.")

    @model_validator(mode="after")
    def _one(self):
        if (self.law is None) == (self.policy is None):
            raise ValueError("give the fallback as either a law or a policy")
        return self


class MonitoredConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")
    inner: PolicyChoice = Field(description="The policy being monitored.")
    classifier: str = Field(description="Monitor file from `visreach train-monitor`, relative to the spec's folder.")
    threshold: float = Field(0.5, ge=0.0, le=1.0, description="The fallback acts where the failure probability >= this.")
    fallback: Fallback = Field(description="What acts when the monitor fires.")
    armed: str | None = Field(
        None, description="Where the monitor may fire: an expression over the states and parameters, true where "
                          "non-zero (e.g. \"v > 0\"); everywhere when omitted.")

    @field_validator("classifier")
    @classmethod
    def _path(cls, value: str, info: ValidationInfo) -> str:
        from pathlib import Path

        base = (info.context or {}).get("spec_dir")
        p = Path(value).expanduser()
        return str(p if p.is_absolute() or base is None else Path(base) / p)


def _armed_mask(fn: BatchFunction | None, states: np.ndarray) -> np.ndarray:
    states = np.asarray(states, dtype=np.float64)
    if fn is None:
        return np.ones(len(states), dtype=bool)
    return fn(states).reshape(len(states)) != 0.0


def _registration(name: str):
    from ...core.registry import get_registry

    if name == MonitoredPolicy.name:
        raise ValueError("a monitored policy cannot monitor another monitored policy")
    return get_registry().get("policies", name)


class MonitoredPolicy(Policy):
    name = "monitored"
    Config = MonitoredConfig

    @classmethod
    def diagnostics_for(cls, config: MonitoredConfig) -> tuple[str, ...]:
        inner = _registration(config.inner.type).cls.diagnostics_for(config.inner.validated)
        return tuple(inner) + DIAGNOSTICS

    @classmethod
    def state_estimates(cls, config: MonitoredConfig):
        return _registration(config.inner.type).cls.state_estimates(config.inner.validated)

    @classmethod
    def files_read(cls, config: MonitoredConfig, system: System):
        choices = [config.inner] + ([config.fallback.policy] if config.fallback.policy is not None else [])
        return tuple(p for c in choices for p in _registration(c.type).cls.files_read(c.validated, system))

    @classmethod
    def _fallback_law(cls, config: MonitoredConfig, system: System) -> BatchFunction:
        law = config.fallback.law or {}
        unknown = [c for c in law if c not in system.controls]
        missing = [c for c in system.controls if c not in law]
        if unknown or missing:
            parts = [f"{', '.join(map(repr, unknown))} is not a control"] if unknown else []
            parts += [f"no expression for {', '.join(map(repr, missing))}"] if missing else []
            raise UserError(f"policy.config.fallback.law: {'; '.join(parts)} "
                            f"(controls: {', '.join(system.controls)})")
        diags = _registration(config.inner.type).cls.diagnostics_for(config.inner.validated)
        return BatchFunction([law[c] for c in system.controls], inputs=list(diags) + list(system.states),
                             parameters=system.parameters,
                             where=[f"policy.config.fallback.law.{c}" for c in system.controls])

    @classmethod
    def armed_function(cls, config: MonitoredConfig, system: System) -> BatchFunction | None:
        """`armed` compiled over the states: [B, n_states] -> [B, 1], non-zero where the monitor may fire."""
        if config.armed is None:
            return None
        return BatchFunction([config.armed], inputs=list(system.states), parameters=system.parameters,
                             where=["policy.config.armed"])

    @classmethod
    def armed_at(cls, config: MonitoredConfig, system: System, states: np.ndarray) -> np.ndarray:
        """Where the monitor may fire, per state [B] (all True without `armed`)."""
        return _armed_mask(cls.armed_function(config, system), states)

    @classmethod
    def check(cls, config: MonitoredConfig, system: System) -> None:
        from pathlib import Path

        inner = _registration(config.inner.type).cls
        inner.check(config.inner.validated, system)
        if config.fallback.law is not None:
            cls._fallback_law(config, system)
        else:
            fb = config.fallback.policy
            _registration(fb.type).cls.check(fb.validated, system)
        # Read as a weights-only load reads it, without torch (docs/security.md).
        from .monitor_file import check as check_monitor

        check_monitor(Path(config.classifier))
        cls.armed_function(config, system)

    def __init__(self, config: MonitoredConfig, system: System):
        from pathlib import Path

        from . import monitor_net

        super().__init__(config, system)
        self.inner = _registration(config.inner.type).cls(config.inner.validated, system)
        self.inner_diagnostics = tuple(getattr(self.inner, "diagnostics", ()) or
                                       type(self.inner).diagnostics_for(config.inner.validated))
        self.diagnostics = self.inner_diagnostics + DIAGNOSTICS
        self.fallback_policy = None
        self.law = None
        if config.fallback.policy is not None:
            fb = config.fallback.policy
            self.fallback_policy = _registration(fb.type).cls(fb.validated, system)
        else:
            self.law = self._fallback_law(config, system)
        self.net, self.header = monitor_net.load(Path(config.classifier))
        self._armed = self.armed_function(config, system)
        self._shapes: tuple | None = None

    def score(self, observations: np.ndarray) -> np.ndarray:
        """The classifier's failure probability for each observation [B]."""
        import torch

        from . import monitor_net

        with torch.inference_mode():
            x = monitor_net.features(observations, tuple(self.header["input_shape"]))
            score = torch.sigmoid(self.net(x)).double().numpy()
        bad = ~np.isfinite(score)
        if bad.any():  # a NaN never reaches the threshold: the fallback would silently never act
            raise UserError(
                f"policy.config.classifier: {self.config.classifier} gives a non-finite failure score for "
                f"{int(bad.sum())} of {len(score)} observations (non-finite observations or features); "
                "the monitored loop cannot be evaluated there"
            )
        return score

    def encode(self, observations: np.ndarray) -> np.ndarray:
        """Inner features, fallback features and the score, packed flat per observation."""
        parts = [np.asarray(self.inner.encode(observations))]
        if self.fallback_policy is not None:
            parts.append(np.asarray(self.fallback_policy.encode(observations)))
        n = len(observations)
        self._shapes = tuple(p.shape[1:] for p in parts)
        flat = [p.reshape(n, int(np.prod(p.shape[1:], dtype=int))).astype(np.float64) for p in parts]
        return np.concatenate(flat + [self.score(observations)[:, None]], axis=1)

    def _unpack(self, features: np.ndarray) -> list[np.ndarray]:
        if self._shapes is None:
            raise RuntimeError("monitored: act() before encode()")
        out, at, n = [], 0, len(features)
        for shape in self._shapes:
            size = int(np.prod(shape, dtype=int))
            out.append(features[:, at:at + size].reshape((n,) + shape))
            at += size
        return out

    def act(self, features: np.ndarray, states: np.ndarray) -> Action:
        features = np.asarray(features, dtype=np.float64)
        parts = self._unpack(features)
        score = features[:, -1]
        fires = score >= self.config.threshold
        fires &= _armed_mask(self._armed, states)
        inner = self.inner.act(parts[0], states)
        m = len(self.system.controls)
        controls = np.asarray(inner.controls, dtype=np.float64).reshape(len(states), m).copy()
        if fires.any():
            if self.fallback_policy is not None:
                fb = self.fallback_policy.act(parts[1][fires], states[fires])
                controls[fires] = np.asarray(fb.controls, dtype=np.float64).reshape(int(fires.sum()), m)
            else:
                diags = np.stack([np.asarray(inner.diagnostics[d], dtype=np.float64)[fires]
                                  for d in self.inner_diagnostics], axis=1) if self.inner_diagnostics else \
                    np.zeros((int(fires.sum()), 0))
                controls[fires] = self.law(np.concatenate([diags, states[fires]], axis=1))
        diagnostics = dict(inner.diagnostics)
        diagnostics["monitor_score"] = score
        diagnostics["monitor_fires"] = fires.astype(np.float64)
        return Action(controls=controls, diagnostics=diagnostics)

    def close(self) -> None:
        self.inner.close()
        if self.fallback_policy is not None:
            self.fallback_policy.close()


@hookimpl
def register_policies(register):
    register(MonitoredPolicy)

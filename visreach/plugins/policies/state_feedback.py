"""A controller written in the spec: one expression per control over the observed states."""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ...core.contracts import Action, Policy, System
from ...core.errors import UserError
from ...core.expr import BatchFunction
from ...core.hookspecs import hookimpl


class StateFeedbackConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")
    law: dict[str, str | float] = Field(
        description="One expression per control, over the observed states and the parameters, "
        "e.g. {phi: '-0.74*px - 0.44*theta'}."
    )


class StateFeedback(Policy):
    """Reads the observation as the states named by the sensor's `depends_on`."""

    name = "state-feedback"
    Config = StateFeedbackConfig

    def __init__(self, config: StateFeedbackConfig, system: System):
        super().__init__(config, system)
        self._law = self.compile(config, system)

    @classmethod
    def compile(cls, config: StateFeedbackConfig, system: System) -> BatchFunction:
        missing = [c for c in system.controls if c not in config.law]
        extra = [c for c in config.law if c not in system.controls]
        if missing or extra:
            parts = []
            if missing:
                parts.append(f"no law for control(s) {', '.join(missing)}")
            if extra:
                parts.append(f"{', '.join(extra)} is not a control (controls: {', '.join(system.controls)})")
            raise UserError("policy.config.law: " + "; ".join(parts))
        observed = system.depends_on or system.states
        where = [f"policy.config.law.{c}" for c in system.controls]
        return BatchFunction([config.law[c] for c in system.controls], observed, system.parameters, where=where)

    @classmethod
    def check(cls, config, system: System) -> None:
        cls.compile(config, system)

    def act(self, features: np.ndarray, states: np.ndarray) -> Action:
        return Action(self._law(features))


@hookimpl
def register_policies(register):
    register(StateFeedback)

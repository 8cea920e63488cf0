"""The ideal sensor: the observation is the true state (its `depends_on` part)."""

from __future__ import annotations

import numpy as np

from ...core.contracts import Sensor
from ...core.hookspecs import hookimpl


class StateSensor(Sensor):
    name = "state"

    @classmethod
    def observation_shape(cls, config, system):
        return (len(system.depends_on or system.states),), "float64"

    def observe(self, states: np.ndarray) -> np.ndarray:
        return np.array(states, dtype=np.float64, copy=True)


@hookimpl
def register_sensors(register):
    register(StateSensor)

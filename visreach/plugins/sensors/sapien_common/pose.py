"""The pose columns of the SAPIEN sensors: which `depends_on` states carry (x, y, heading), and
the checked pose of a batch."""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, model_validator

from visreach.core.errors import UserError


def pose_of(sensor: str, states, columns: tuple[str, ...], index: list[int]) -> np.ndarray:
    """The pose columns [B, 3] of a batch of `depends_on` states, checked for shape and finiteness."""
    states = np.asarray(states, dtype=np.float64)
    if states.ndim == 1 and len(columns) == 1:
        states = states[:, None]
    if states.ndim != 2 or states.shape[1] != len(columns):
        raise ValueError(f"{sensor}: states must be [B, {len(columns)}] over {list(columns)}, got shape {states.shape}")
    pose = states[:, index]
    if not np.all(np.isfinite(pose)):
        raise ValueError(f"{sensor}: pose states must be finite")
    return pose


class PoseColumns(BaseModel):
    """Which `depends_on` state columns carry the pose; subclasses set the defaults."""

    model_config = ConfigDict(extra="forbid")
    x: str
    y: str
    heading: str

    @property
    def states(self) -> tuple[str, str, str]:
        return (self.x, self.y, self.heading)

    @model_validator(mode="after")
    def _distinct(self):
        names = [self.x, self.y, self.heading]
        if len(set(names)) != 3:
            raise ValueError(f"pose state names must be distinct, got {names}")
        return self


def pose_columns(sensor: str, pose: PoseColumns, system) -> tuple[str, ...]:
    """The sensor's input columns (`depends_on`), or a UserError at `sensor.depends_on` if they lack the pose."""
    columns = tuple(system.depends_on) or tuple(system.states)
    missing = [n for n in pose.states if n not in columns]
    if missing:
        raise UserError(
            f"sensor.depends_on: {sensor} needs the pose states {', '.join(missing)} in depends_on "
            f"(got {list(columns)}); list them in sensor.depends_on or rename them with sensor.config.pose"
        )
    return columns

"""What the SAPIEN sensors share: telling a missing Vulkan device from other failures, and the
pose-column names model."""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, model_validator

from visreach.core.errors import UserError

VULKAN_HELP = (
    "the {sensor} sensor needs a Vulkan device to render with SAPIEN, and none was found ({why}). "
    "On a machine without a GPU, install Mesa's lavapipe CPU driver, version 23 or newer: on Debian 12, "
    "`apt-get install -t bookworm-backports mesa-vulkan-drivers` (enable bookworm-backports first; "
    "Debian 12's own Mesa 22.3 is rejected); elsewhere install your GPU's Vulkan driver or a recent "
    "mesa-vulkan-drivers. Check that VK_ICD_FILENAMES, if set, names an existing ICD file."
)

_NO_DEVICE_SIGNS = (
    "rendering device",  # SAPIEN: "failed to find a rendering device"
    "initializationfailed",
    "incompatibledriver",
    "vkcreateinstance",
    "libvulkan",
    "vulkan library",
    "no vulkan",
)


def is_no_device(err: BaseException) -> bool:
    text = str(err).lower().replace(" ", "")
    return any(s.replace(" ", "") in text for s in _NO_DEVICE_SIGNS)


def no_device_error(sensor: str, err: BaseException) -> UserError:
    return UserError(VULKAN_HELP.format(sensor=sensor, why=str(err).strip() or type(err).__name__))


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

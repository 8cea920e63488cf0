"""The validated configuration of the `sapien-indoor` sensor.

Conventions: x, y in metres in the layout's frame (x east, y north); theta = heading, counter-
clockwise from +x, radians unless `heading_unit: deg`; so x' = v cos(theta), y' = v sin(theta).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from ..sapien_common import PoseColumns
from ..sapien_common.config import Strict as _Strict

from visreach.core.contracts import SpecPath


class PoseNames(PoseColumns):
    """Which `depends_on` state columns carry the robot's pose."""

    x: str = Field("x", description="state holding the x position (m)")
    y: str = Field("y", description="state holding the y position (m)")
    heading: str = Field("theta", description="state holding the heading (counter-clockwise from +x)")


class IndoorCameraConfig(_Strict):
    """The robot's camera: mounted `mount_height` above the floor, looking ahead, tilted down."""

    width: int = Field(64, ge=8, le=2048, description="image width in pixels")
    height: int = Field(64, ge=8, le=2048, description="image height in pixels")
    fov_deg: float = Field(90.0, gt=5.0, lt=170.0, description="horizontal field of view, degrees")
    mount_height: float = Field(0.8, gt=0.05, le=3.0, description="camera height above the floor (m)")
    tilt_deg: float = Field(45.0, ge=-30.0, le=89.0, description="downward tilt, degrees (0 = level)")
    forward_offset: float = Field(0.0, ge=-1.0, le=1.0, description="camera ahead of the robot's centre (m)")
    near: float = Field(0.03, gt=0.0, le=1.0, description="near clipping distance (m)")
    far: float = Field(40.0, gt=1.0, le=1000.0, description="far clipping distance (m)")


class IndoorSensorConfig(_Strict):
    """Configuration of the `sapien-indoor` sensor: an RGB image from the robot's camera in an office
    built from a layout file."""

    layout: SpecPath = Field(..., description="layout YAML file (relative to the spec's folder), e.g. layouts/office.yaml")
    heading_unit: Literal["rad", "deg"] = Field("rad", description="unit of the heading state")
    pose: PoseNames = Field(default_factory=PoseNames, description="state names of the pose columns")
    camera: IndoorCameraConfig = Field(default_factory=IndoorCameraConfig, description="camera mount and image")
    brightness: float = Field(1.0, gt=0.0, le=5.0, description="scales every light of the layout")
    materials: dict[str, tuple[float, float, float]] = Field(
        default_factory=dict,
        description="override the colour (linear RGB) of layout materials by name, e.g. {accent: [0.8, 0.8, 0.75]}",
    )
    show_glass: bool = Field(
        False, description="draw the clear glass panes as opaque boxes of the `glass` material (an ablation: "
        "a visible pane instead of the floor seen through it)",
    )
    widen: dict[str, Annotated[float, Field(gt=0.0, le=2.0)]] = Field(
        default_factory=dict,
        description="draw the named parts at least this wide (m), e.g. {high table leg: 0.15} or one part "
        "{'pole at (4.5, 3.5)': 0.3}: an ablation of how thin a thing looks; the obstacle set is unchanged",
    )

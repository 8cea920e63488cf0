"""The validated configuration of the `sapien-runway` sensor.

Conventions (see also `scene.py`):
- px: cross-track error in metres, positive = right of the centreline (seen looking down the runway);
- py: downtrack position in metres, along the runway centreline; the paved surface runs from
  `runway.start_py` to `runway.end_py` (default -100 to 1200 m, so py in [0, 400] has margin on both
  sides, including what the camera sees ahead);
- theta: heading error, positive = nose turned right (towards +px), so px' = v sin(theta),
  py' = v cos(theta) as in the TaxiNet dynamics. Degrees unless `heading_unit: rad`.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from ..sapien_common import PoseColumns
from ..sapien_common.config import Strict as _Strict
from .furniture import AIRPORT_MARKINGS


class PoseNames(PoseColumns):
    """Which `depends_on` state columns carry the aircraft pose."""

    x: str = Field("px", description="state holding the cross-track error (m, positive = right of the centreline)")
    y: str = Field("py", description="state holding the downtrack position (m, along the runway)")
    heading: str = Field("theta", description="state holding the heading error (positive = nose right)")


class CameraConfig(_Strict):
    """The wing camera: where it is mounted on the aircraft and its image."""

    width: int = Field(256, ge=16, le=4096, description="image width in pixels")
    height: int = Field(128, ge=16, le=4096, description="image height in pixels")
    fov_deg: float = Field(60.0, gt=5.0, lt=170.0, description="horizontal field of view, degrees")
    lateral_offset: float = Field(
        5.0, ge=-20.0, le=20.0,
        description="mount position to the right of the aircraft reference point (m); positive = right wing",
    )
    forward_offset: float = Field(0.0, ge=-20.0, le=20.0, description="mount position ahead of the reference point (m)")
    mount_height: float = Field(2.5, gt=0.1, le=50.0, description="camera height above the runway (m)")
    pitch_deg: float = Field(-8.0, ge=-89.0, le=45.0, description="camera pitch, degrees; negative looks down")
    yaw_deg: float = Field(
        0.0, ge=-90.0, le=90.0,
        description="camera yaw relative to the aircraft nose, degrees; positive looks right",
    )
    near: float = Field(0.5, gt=0.0, le=10.0, description="near clipping distance (m)")
    far: float = Field(3000.0, gt=10.0, le=20000.0, description="far clipping distance (m)")

    @model_validator(mode="after")
    def _near_far(self):
        if self.far <= self.near:
            raise ValueError(f"camera.far ({self.far}) must exceed camera.near ({self.near})")
        return self


MarkingKind = Literal["side-stripe", "threshold", "designation", "lead-in", "line", "pavement", "skid-mark", "cover"]

# Albedo (linear RGB) of each kind when `color` is not given: white runway paint, yellow taxiway
# paint, asphalt a shade lighter than the runway's for pavement, black-brown rubber for skid marks.
KIND_COLORS: dict[str, tuple[float, float, float]] = {
    "side-stripe": (0.8, 0.8, 0.78),
    "threshold": (0.8, 0.8, 0.78),
    "designation": (0.8, 0.8, 0.78),
    "line": (0.8, 0.8, 0.78),
    "lead-in": (0.85, 0.65, 0.12),
    "pavement": (0.16, 0.158, 0.152),
    "skid-mark": (0.045, 0.043, 0.04),
    "cover": (0.135, 0.134, 0.131),  # the runway asphalt's mean albedo (textures.asphalt)
}
# Drawing order, bottom to top: pavement (it may cover grass: a taxiway), rubber, paint, and over
# everything a cover (an ablation: a pavement-coloured patch painted over a marking).
PAINT_KINDS = ("side-stripe", "threshold", "designation", "lead-in", "line")


class MarkingConfig(_Strict):
    """One element drawn on the ground: a straight strip of paint, rubber or pavement from
    (px_start, py_start) to (px_end, py_end) in runway coordinates, `width` wide, repeated `count`
    times `spacing` metres apart across the runway (e.g. the stripes of a threshold marking)."""

    kind: MarkingKind = Field(
        "lead-in",
        description="what it is: side-stripe (touchdown-zone / aiming-point bars beside the centreline), threshold, "
        "designation (runway number), lead-in (yellow taxiway line), line (other paint), pavement (a paved patch "
        "or taxiway, under the paint), skid-mark (tyre rubber, between pavement and paint), cover (a pavement-coloured "
        "patch over everything: an ablation that hides a marking)",
    )
    note: str = Field("", description="what this element is on a real airport (documentation only)")
    py_start: float = Field(..., description="downtrack position where the strip starts (m)")
    py_end: float = Field(..., description="downtrack position where the strip ends (m); at least py_start")
    px_start: float = Field(..., description="cross-track position of the start (m, positive = right)")
    px_end: float = Field(..., description="cross-track position of the end (m, positive = right)")
    width: float = Field(0.45, gt=0.02, le=100.0, description="strip width (m)")
    count: int = Field(1, ge=1, le=64, description="number of copies, side by side across the runway")
    spacing: float = Field(0.0, ge=-100.0, le=100.0, description="cross-track step between copies (m, positive = right)")
    color: tuple[float, float, float] | None = Field(
        None, description="linear RGB albedo in [0, 1]; default by kind (white paint, yellow lead-in, asphalt, rubber)"
    )

    @model_validator(mode="after")
    def _check(self):
        if self.py_end < self.py_start:
            raise ValueError(f"py_end ({self.py_end}) must not be before py_start ({self.py_start})")
        if self.py_end == self.py_start and self.px_end == self.px_start:
            raise ValueError("the strip has no length: its start and end (px, py) are the same point")
        if self.color is not None and not all(0.0 <= c <= 1.0 for c in self.color):
            raise ValueError(f"color components must lie in [0, 1], got {self.color}")
        return self

    @property
    def albedo(self) -> tuple[float, float, float]:
        return tuple(self.color) if self.color is not None else KIND_COLORS[self.kind]


class RunwayConfig(_Strict):
    """The runway layout. The edge lines are centred at px = +-width/2."""

    width: float = Field(20.0, gt=2.0, le=200.0, description="distance between the edge-line centres (m)")
    start_py: float = Field(-100.0, description="downtrack position where the paved surface begins (m)")
    end_py: float = Field(1200.0, description="downtrack position where the paved surface ends (m)")
    shoulder: float = Field(1.5, ge=0.0, le=50.0, description="asphalt beyond each edge line before the grass (m)")
    line_width: float = Field(0.45, gt=0.02, le=5.0, description="width of the centreline and edge lines (m)")
    dash_length: float = Field(12.0, gt=0.1, description="length of each centreline dash (m)")
    dash_gap: float = Field(8.0, ge=0.0, description="gap between centreline dashes (m); 0 = solid")
    heading_deg: float = Field(
        0.0, ge=0.0, lt=360.0,
        description="compass direction of +py (degrees clockwise from north); sets where the sun is",
    )
    markings: list[MarkingConfig] = Field(
        default_factory=lambda: [MarkingConfig(**m) for m in AIRPORT_MARKINGS],
        description="what is painted or paved besides the centreline and edge lines; default: the airport "
        "furniture of `furniture.py` (threshold, designation, touchdown-zone side stripes, taxiway lead-ins and "
        "pavement, patches, skid marks); [] for a bare runway",
    )
    extra: list[MarkingConfig] = Field(
        default_factory=list,
        description="elements drawn in addition to `markings` (e.g. an ablation's cover over a marking, set with "
        "--set without restating the airport)",
    )
    edge_light_spacing: float = Field(30.0, gt=1.0, description="downtrack spacing of the edge lights (m)")
    edge_light_offset: float = Field(0.75, ge=0.0, description="edge lights sit this far outside the edge lines (m)")
    edge_light_size: float = Field(0.4, gt=0.01, le=5.0, description="edge light cube size (m)")
    texture_seed: int = Field(0, ge=0, description="seed of the procedural asphalt and grass textures")

    @model_validator(mode="after")
    def _check(self):
        if self.end_py <= self.start_py + 10.0:
            raise ValueError(f"end_py ({self.end_py}) must exceed start_py ({self.start_py}) by more than 10 m")
        if self.line_width >= self.width / 4:
            raise ValueError(f"line_width ({self.line_width}) must be under a quarter of width ({self.width})")
        return self


class RunwaySensorConfig(_Strict):
    """Configuration of the `sapien-runway` sensor: an RGB image from a right-wing camera."""

    time_of_day: float = Field(
        9.0, ge=0.0, le=24.0,
        description="local solar time in hours (0-24): sets sun direction, colour, intensity, ambient and sky; "
        "dark with runway edge lights lit at night (e.g. 21.0)",
    )
    heading_unit: Literal["deg", "rad"] = Field("deg", description="unit of the heading state")
    pose: PoseNames = Field(default_factory=PoseNames, description="state names of the pose columns")
    camera: CameraConfig = Field(default_factory=CameraConfig, description="wing camera mount and image")
    runway: RunwayConfig = Field(default_factory=RunwayConfig, description="runway layout")
    taxi_light: bool = Field(
        True, description="when it is dark, the aircraft's taxi light lights the runway ahead of the nose"
    )

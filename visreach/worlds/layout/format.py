"""The layout file format (version 1): pydantic models of every key, and the built-in materials."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

LAYOUT_VERSION = 1
Vec2 = tuple[float, float]
Color = tuple[float, float, float]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _rect_ok(r):
    if not (r[0] < r[2] and r[1] < r[3]):
        raise ValueError(f"a rect is [xmin, ymin, xmax, ymax] with xmin < xmax and ymin < ymax, got {list(r)}")
    return r


class MaterialSpec(_Strict):
    color: Color = Field(description="linear RGB albedo, each in [0, 1]")
    roughness: float = Field(0.8, ge=0.0, le=1.0, description="surface roughness")
    metallic: float = Field(0.0, ge=0.0, le=1.0, description="metalness")
    pattern: Literal["plain", "carpet", "wood", "tiles"] = Field("plain", description="procedural texture")
    scale: float = Field(1.0, gt=0.01, le=20.0, description="metres covered by one texture tile")
    seed: int = Field(0, ge=0, description="texture seed")

    @field_validator("color")
    @classmethod
    def _unit(cls, c):
        if not all(0.0 <= v <= 1.0 for v in c):
            raise ValueError(f"color components must lie in [0, 1], got {list(c)}")
        return c


class FloorSpec(_Strict):
    rect: tuple[float, float, float, float] = Field(description="[xmin, ymin, xmax, ymax]")
    material: str

    _r = field_validator("rect")(lambda cls, r: _rect_ok(r))


class RoomSpec(_Strict):
    name: str
    rect: tuple[float, float, float, float] = Field(description="[xmin, ymin, xmax, ymax]")
    split: Literal["train", "test", "none"] = Field("none", description="data split the room belongs to")

    _r = field_validator("rect")(lambda cls, r: _rect_ok(r))


class OpeningSpec(_Strict):
    at: float = Field(description="centre of the opening, metres along the segment from `from`")
    width: float = Field(gt=0.05, description="opening width (m)")
    height: float = Field(2.1, gt=0.0, description="opening height (m); above it a lintel is drawn")


class WallSpec(_Strict):
    from_: Vec2 = Field(alias="from")
    to: Vec2
    thickness: float = Field(0.15, gt=0.005, le=2.0)
    height: float | None = Field(None, gt=0.0, description="default: the layout's wall_height")
    material: str = "wall"
    openings: list[OpeningSpec] = Field(default_factory=list, description="doorways (gaps)")
    extend: bool = Field(True, description="extend both ends by half the thickness so corners close")


class GlassSpec(_Strict):
    from_: Vec2 = Field(alias="from")
    to: Vec2
    thickness: float = Field(0.06, gt=0.005, le=0.5)
    height: float = Field(2.1, gt=0.3, description="top of the glass (m); above it, a solid transom to wall height")
    sill: float = Field(0.25, ge=0.0, le=1.5, description="height of the wooden sill under the glass (m)")
    frame: float = Field(0.05, gt=0.005, le=0.3, description="width of posts and rails (m)")
    post_spacing: float = Field(1.2, gt=0.2, description="largest distance between posts (m)")
    frame_material: str = "frame"
    transom_material: str | None = Field("wall", description="material above the glass; null for none")
    doors: list[OpeningSpec] = Field(default_factory=list, description="closed glass doors (obstacles)")
    openings: list[OpeningSpec] = Field(default_factory=list, description="gaps with no glass")
    pane: Literal["clear", "frosted"] = Field(
        "clear", description="clear: the pane is an obstacle the camera does not see (the floor behind shows "
        "through); frosted: drawn as an opaque box of `pane_material`")
    pane_material: str = Field("glass", description="material of a frosted pane")


FurnitureType = Literal["table", "desk", "chair", "shelf", "cabinet", "sofa", "column", "box", "high_table",
                        "coat_stand", "pole"]
DEFAULT_SIZES = {
    "table": (1.6, 0.8, 0.75), "desk": (1.4, 0.7, 0.75), "chair": (0.5, 0.5, 0.9), "shelf": (1.0, 0.4, 1.8),
    "cabinet": (0.8, 0.5, 1.0), "sofa": (1.8, 0.8, 0.8), "column": (0.4, 0.4, None), "box": (0.5, 0.5, 0.5),
    "high_table": (0.8, 0.8, 1.1), "coat_stand": (0.5, 0.5, 1.8), "pole": (0.05, 0.05, None),
}
# the kinds whose obstacles are their parts by default: a bar-height table top and a coat stand's hooks
# are above the robot, so only the legs, the pole and the feet are in its way
THIN_TYPES = ("high_table", "coat_stand", "pole")


class FurnitureSpec(_Strict):
    type: FurnitureType
    center: Vec2
    size: tuple[float, float, float | None] | None = Field(
        None, description="[length along yaw, depth, height] (m); a null height is the wall height")
    yaw: float = Field(0.0, description="degrees, counter-clockwise; a chair faces +x of its frame")
    material: str | None = None
    legs: str = Field("metal", description="material of legs")
    leg: float | None = Field(None, gt=0.005, le=0.3, description="width of legs, a coat stand's or a pole's "
                              "shaft (m); default: the kind's own")
    obstacle: Literal["footprint", "parts"] | None = Field(
        None, description="footprint: the whole bounding rectangle is an obstacle; parts: each drawn part whose "
        "bottom is below robot_height is an obstacle of its own size (legs with free floor between them); "
        "default: parts for high_table, coat_stand and pole, footprint for the others")

    @property
    def by_parts(self) -> bool:
        return self.obstacle == "parts" or (self.obstacle is None and self.type in THIN_TYPES)

    @field_validator("size")
    @classmethod
    def _positive(cls, s):
        if s is not None and not all(v is None or v > 0 for v in s):
            raise ValueError(f"sizes must be positive, got {list(s)}")
        return s


class RecessSpec(_Strict):
    """A recess (alcove): walls on three sides of `rect`, open on the fourth. Set against a wall with an
    opening as wide as the open side, it is a niche in that wall; standing free, a bay in the room."""

    rect: tuple[float, float, float, float] = Field(description="[xmin, ymin, xmax, ymax] of the recess's floor")
    open: Literal["north", "south", "east", "west"] = Field(description="the side without a wall")
    thickness: float = Field(0.15, gt=0.005, le=2.0)
    height: float | None = Field(None, gt=0.0, description="default: the layout's wall_height")
    material: str = "wall"

    _r = field_validator("rect")(lambda cls, r: _rect_ok(r))


class LightSpec(_Strict):
    position: tuple[float, float, float]
    color: Color = (1.0, 0.95, 0.85)


class LayoutSpec(_Strict):
    layout: Literal[1] = Field(description="layout format version")
    name: str = "layout"
    bounds: tuple[float, float, float, float] = Field(description="[xmin, ymin, xmax, ymax]; outside is occupied")
    wall_height: float = Field(2.6, gt=0.3, le=20.0)
    robot_height: float = Field(1.0, gt=0.05, le=5.0, description="parts lower than this are obstacles")
    ambient: Color = Field((0.28, 0.28, 0.3), description="ambient light (linear RGB)")
    sun: Color = Field((0.6, 0.58, 0.55), description="overhead directional light (linear RGB)")
    background: Color = Field((0.9, 0.9, 0.92), description="colour where nothing is drawn (sRGB)")
    materials: dict[str, MaterialSpec] = Field(default_factory=dict)
    floors: list[FloorSpec] = Field(default_factory=list)
    rooms: list[RoomSpec] = Field(default_factory=list)
    walls: list[WallSpec] = Field(default_factory=list)
    glass: list[GlassSpec] = Field(default_factory=list)
    furniture: list[FurnitureSpec] = Field(default_factory=list)
    recesses: list[RecessSpec] = Field(default_factory=list)
    lights: list[LightSpec] = Field(default_factory=list)

    _r = field_validator("bounds")(lambda cls, r: _rect_ok(r))

    @model_validator(mode="after")
    def _materials_known(self):
        known = set(self.materials) | set(BUILTIN_MATERIALS)
        used = [("floors", i, f.material) for i, f in enumerate(self.floors)]
        used += [("walls", i, w.material) for i, w in enumerate(self.walls)]
        used += [("glass", i, g.frame_material) for i, g in enumerate(self.glass)]
        used += [("glass", i, g.transom_material) for i, g in enumerate(self.glass) if g.transom_material]
        used += [("glass", i, g.pane_material) for i, g in enumerate(self.glass) if g.pane == "frosted"]
        used += [("recesses", i, r.material) for i, r in enumerate(self.recesses)]
        used += [("furniture", i, f.material) for i, f in enumerate(self.furniture) if f.material]
        used += [("furniture", i, f.legs) for i, f in enumerate(self.furniture)]
        bad = [f"{k}[{i}] uses material {m!r}" for k, i, m in used if m not in known]
        if bad:
            raise ValueError("unknown materials (define them under materials): " + "; ".join(bad))
        names = [r.name for r in self.rooms]
        if len(set(names)) != len(names):
            raise ValueError(f"room names repeat: {names}")
        return self

    @model_validator(mode="after")
    def _inside(self):
        # A room beyond the bounds has no free floor: its starts and training images would come from
        # nowhere, silently. A light at or under the floor lights nothing.
        x0, y0, x1, y1 = self.bounds
        bad = [f"rooms[{i}] ({r.name}): its rect {list(r.rect)} is not inside the bounds {list(self.bounds)}"
               for i, r in enumerate(self.rooms)
               if not (x0 - 1e-9 <= r.rect[0] and y0 - 1e-9 <= r.rect[1] and r.rect[2] <= x1 + 1e-9
                       and r.rect[3] <= y1 + 1e-9)]
        bad += [f"lights[{i}]: its height {li.position[2]:g} m is not above the floor"
                for i, li in enumerate(self.lights) if not li.position[2] > 0]
        if bad:
            raise ValueError("; ".join(bad))
        return self


BUILTIN_MATERIALS = {
    "wall": MaterialSpec(color=(0.78, 0.76, 0.7), roughness=0.9),
    "frame": MaterialSpec(color=(0.35, 0.22, 0.12), roughness=0.6),
    "wood": MaterialSpec(color=(0.45, 0.3, 0.17), roughness=0.6, pattern="wood"),
    "metal": MaterialSpec(color=(0.15, 0.15, 0.16), roughness=0.4, metallic=0.6),
    "fabric": MaterialSpec(color=(0.12, 0.2, 0.4), roughness=1.0),
    "floor": MaterialSpec(color=(0.3, 0.3, 0.32), roughness=1.0, pattern="carpet"),
    "glass": MaterialSpec(color=(0.7, 0.85, 0.9), roughness=0.05),
}
DEFAULT_FURNITURE_MATERIAL = {
    "table": "wood", "desk": "wood", "chair": "fabric", "shelf": "wood", "cabinet": "wall", "sofa": "fabric",
    "column": "wall", "box": "wood", "high_table": "wood", "coat_stand": "metal", "pole": "metal",
}

# built-in book colours for shelves
BOOK_MATERIALS = {
    "book0": MaterialSpec(color=(0.5, 0.08, 0.06), roughness=0.8),
    "book1": MaterialSpec(color=(0.06, 0.18, 0.45), roughness=0.8),
    "book2": MaterialSpec(color=(0.75, 0.7, 0.55), roughness=0.8),
    "book3": MaterialSpec(color=(0.1, 0.35, 0.15), roughness=0.8),
}

"""Floor layouts: one YAML file -> the 3-D boxes a renderer draws and the 2-D obstacle footprints.

The same `Layout` feeds the SAPIEN scene (`parts`: boxes with materials) and the obstacle set
(`footprints`: oriented rectangles on the floor), so the obstacle set is what the camera sees.

World frame: x east, y north, z up, metres; yaw in degrees in the file, counter-clockwise from +x.

File format (version 1; see docs/indoor-navigation.md for a full example)::

    layout: 1
    name: office
    bounds: [0, 0, 16, 14]          # xmin ymin xmax ymax; everything outside counts as occupied
    wall_height: 2.6                # default height of walls (m)
    robot_height: 1.0               # parts whose bottom is lower than this are obstacles
    materials:                      # linear RGB albedo in [0, 1]
      paint: {color: [0.8, 0.78, 0.72], roughness: 0.9}
      carpet: {color: [0.25, 0.27, 0.3], pattern: carpet}     # pattern: plain|carpet|wood|tiles
    floors:  [{rect: [0, 0, 16, 14], material: carpet}]       # drawn in order, later ones on top
    rooms:   [{name: open-office, rect: [0, 0, 8, 5], split: train}]   # for train/test splits
    walls:                          # straight wall segments; openings are doorways (gaps)
      - {from: [0, 0], to: [16, 0], thickness: 0.15, material: paint,
         openings: [{at: 3.0, width: 0.9, height: 2.1}]}      # at = centre, metres from `from`
    glass:                          # glass partitions: wooden sill, posts, rails, a clear pane
      - {from: [0, 7], to: [6, 7], sill: 0.25, doors: [{at: 4.0, width: 0.9}], openings: []}
    furniture:                      # table desk chair shelf cabinet sofa column box
      - {type: table, center: [2, 2], size: [1.6, 0.8, 0.75], yaw: 0, material: wood}
    lights: [{position: [4, 2.5, 2.5], color: [1.0, 0.95, 0.85]}]     # ceiling point lights

Obstacles: every wall piece, glass pane, sill, post and door whose bottom is below `robot_height`,
and the whole footprint rectangle of each furniture piece (a chair counts as its bounding rectangle,
not its legs). Lintels above doorways are drawn but are no obstacle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from visreach.core.errors import UserError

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


FurnitureType = Literal["table", "desk", "chair", "shelf", "cabinet", "sofa", "column", "box"]
DEFAULT_SIZES = {
    "table": (1.6, 0.8, 0.75), "desk": (1.4, 0.7, 0.75), "chair": (0.5, 0.5, 0.9), "shelf": (1.0, 0.4, 1.8),
    "cabinet": (0.8, 0.5, 1.0), "sofa": (1.8, 0.8, 0.8), "column": (0.4, 0.4, None), "box": (0.5, 0.5, 0.5),
}


class FurnitureSpec(_Strict):
    type: FurnitureType
    center: Vec2
    size: tuple[float, float, float | None] | None = Field(
        None, description="[length along yaw, depth, height] (m); a null height is the wall height")
    yaw: float = Field(0.0, description="degrees, counter-clockwise; a chair faces +x of its frame")
    material: str | None = None
    legs: str = Field("metal", description="material of legs")

    @field_validator("size")
    @classmethod
    def _positive(cls, s):
        if s is not None and not all(v is None or v > 0 for v in s):
            raise ValueError(f"sizes must be positive, got {list(s)}")
        return s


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
    lights: list[LightSpec] = Field(default_factory=list)

    _r = field_validator("bounds")(lambda cls, r: _rect_ok(r))

    @model_validator(mode="after")
    def _materials_known(self):
        known = set(self.materials) | set(BUILTIN_MATERIALS)
        used = [("floors", i, f.material) for i, f in enumerate(self.floors)]
        used += [("walls", i, w.material) for i, w in enumerate(self.walls)]
        used += [("glass", i, g.frame_material) for i, g in enumerate(self.glass)]
        used += [("glass", i, g.transom_material) for i, g in enumerate(self.glass) if g.transom_material]
        used += [("furniture", i, f.material) for i, f in enumerate(self.furniture) if f.material]
        used += [("furniture", i, f.legs) for i, f in enumerate(self.furniture)]
        bad = [f"{k}[{i}] uses material {m!r}" for k, i, m in used if m not in known]
        if bad:
            raise ValueError("unknown materials (define them under materials): " + "; ".join(bad))
        names = [r.name for r in self.rooms]
        if len(set(names)) != len(names):
            raise ValueError(f"room names repeat: {names}")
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
    "column": "wall", "box": "wood",
}


# --------------------------------------------------------------------------------------------
# Geometry
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Box:
    """A box to draw: centre (x, y, z), half sizes (along its yawed x, y, and z), yaw (rad)."""

    center: tuple[float, float, float]
    half: tuple[float, float, float]
    yaw: float
    material: str
    visible: bool = True  # False: an obstacle the renderer does not draw (clear glass)
    kind: str = ""  # what it belongs to: wall, glass, furniture type, ...

    @property
    def z_range(self) -> tuple[float, float]:
        return self.center[2] - self.half[2], self.center[2] + self.half[2]


@dataclass(frozen=True)
class Rect:
    """An oriented rectangle on the floor: centre, half sizes, yaw (rad)."""

    cx: float
    cy: float
    hx: float
    hy: float
    yaw: float
    kind: str = ""

    def corners(self) -> np.ndarray:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * [self.hx, self.hy]
        return local @ np.array([[c, s], [-s, c]]) + [self.cx, self.cy]


def _segment_box(a, b, s0, s1, thickness, z0, z1, material, visible=True, kind="") -> Box:
    """The box covering the segment a->b between arclengths s0 and s1, thickness wide, z0..z1 high."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    u = (b - a) / np.linalg.norm(b - a)
    mid = a + u * (s0 + s1) / 2
    return Box((float(mid[0]), float(mid[1]), (z0 + z1) / 2), ((s1 - s0) / 2, thickness / 2, (z1 - z0) / 2),
               math.atan2(u[1], u[0]), material, visible, kind)


def _solid_spans(length: float, holes: list[tuple[float, float]], lo: float = 0.0) -> list[tuple[float, float]]:
    spans, s = [], lo
    for h0, h1 in sorted(holes):
        if h0 > s + 1e-9:
            spans.append((s, h0))
        s = max(s, h1)
    if length > s + 1e-9:
        spans.append((s, length))
    return spans


def _holes(openings, length, where) -> list[tuple[float, float, OpeningSpec]]:
    out = []
    for j, o in enumerate(openings):
        h0, h1 = o.at - o.width / 2, o.at + o.width / 2
        if h0 < -1e-9 or h1 > length + 1e-9:
            raise ValueError(f"{where}[{j}]: the opening [{h0:g}, {h1:g}] m lies outside the segment (length {length:g} m)")
        out.append((h0, h1, o))
    out.sort(key=lambda t: t[0])
    for (a0, a1, _), (b0, b1, _) in zip(out, out[1:]):
        if b0 < a1 - 1e-9:
            raise ValueError(f"{where}: openings overlap ([{a0:g}, {a1:g}] and [{b0:g}, {b1:g}] m)")
    return out


def _wall_boxes(w: WallSpec, wall_height: float, where: str) -> list[Box]:
    a, b = np.asarray(w.from_, float), np.asarray(w.to, float)
    length = float(np.linalg.norm(b - a))
    if length < 1e-6:
        raise ValueError(f"{where}: from and to are the same point")
    height = w.height or wall_height
    holes = _holes(w.openings, length, where + ".openings")
    ext = w.thickness / 2 if w.extend else 0.0
    boxes = []
    for s0, s1 in _solid_spans(length, [(h0, h1) for h0, h1, _ in holes]):
        s0 = s0 - ext if s0 <= 1e-9 else s0
        s1 = s1 + ext if s1 >= length - 1e-9 else s1
        boxes.append(_segment_box(a, b, s0, s1, w.thickness, 0.0, height, w.material, kind="wall"))
    for h0, h1, o in holes:
        if o.height < height:
            boxes.append(_segment_box(a, b, h0, h1, w.thickness, o.height, height, w.material, kind="lintel"))
    return boxes


def _glass_boxes(g: GlassSpec, wall_height: float, where: str) -> list[Box]:
    a, b = np.asarray(g.from_, float), np.asarray(g.to, float)
    length = float(np.linalg.norm(b - a))
    if length < 1e-6:
        raise ValueError(f"{where}: from and to are the same point")
    gaps = _holes(g.openings, length, where + ".openings")
    doors = _holes(g.doors, length, where + ".doors")
    for d0, d1, _ in doors:
        for o0, o1, _ in gaps:
            if d0 < o1 - 1e-9 and o0 < d1 - 1e-9:
                raise ValueError(f"{where}: a door [{d0:g}, {d1:g}] overlaps an opening [{o0:g}, {o1:g}]")
    t, fw, top = g.thickness, g.frame, g.height
    boxes: list[Box] = []
    for s0, s1 in _solid_spans(length, [(o0, o1) for o0, o1, _ in gaps]):
        # posts at both ends of each solid span, at door edges and at most post_spacing apart
        cuts = {s0, s1}
        for d0, d1, _ in doors:
            if s0 - 1e-9 <= d0 and d1 <= s1 + 1e-9:
                cuts |= {d0, d1}
        cuts = sorted(cuts)
        posts = set()
        for c0, c1 in zip(cuts, cuts[1:]):
            n = max(1, math.ceil((c1 - c0) / g.post_spacing))
            posts |= {c0 + (c1 - c0) * k / n for k in range(n + 1)}
        for p in sorted(posts):
            p0, p1 = max(s0, p - fw / 2), min(s1, p + fw / 2)
            boxes.append(_segment_box(a, b, p0, p1, t * 1.4, 0.0, top, g.frame_material, kind="glass-frame"))
        if g.sill > 0:
            boxes.append(_segment_box(a, b, s0, s1, t * 1.2, 0.0, g.sill, g.frame_material, kind="glass-sill"))
        boxes.append(_segment_box(a, b, s0, s1, t * 1.2, top - fw, top, g.frame_material, kind="glass-rail"))
        boxes.append(_segment_box(a, b, s0, s1, t, g.sill, top - fw, "glass", visible=False, kind="glass"))
        if g.transom_material and top < wall_height:
            boxes.append(_segment_box(a, b, s0, s1, t * 1.4, top, wall_height, g.transom_material, kind="transom"))
        for d0, d1, _ in doors:  # a handle on each side of every door
            if s0 - 1e-9 <= d0 and d1 <= s1 + 1e-9:
                hp = d1 - 0.1
                boxes.append(_segment_box(a, b, hp - 0.015, hp + 0.015, t + 0.12, 0.9, 1.1, "metal", kind="glass-handle"))
    for o0, o1, o in gaps:
        if o.height < wall_height and g.transom_material:
            boxes.append(_segment_box(a, b, o0, o1, t * 1.4, o.height, wall_height, g.transom_material, kind="lintel"))
    return boxes


def _furniture_boxes(f: FurnitureSpec, wall_height: float) -> list[Box]:
    size = f.size or DEFAULT_SIZES[f.type]
    L, D, H = size[0], size[1], size[2] if size[2] is not None else wall_height
    yaw = math.radians(f.yaw)
    c, s = math.cos(yaw), math.sin(yaw)
    mat = f.material or DEFAULT_FURNITURE_MATERIAL[f.type]

    def box(lx, ly, z0, z1, hx, hy, material=mat):
        x = f.center[0] + c * lx - s * ly
        y = f.center[1] + s * lx + c * ly
        return Box((x, y, (z0 + z1) / 2), (hx, hy, (z1 - z0) / 2), yaw, material, True, f.type)

    def legs(z1, inset=0.04, w=0.025):
        return [box(sx * (L / 2 - inset - w), sy * (D / 2 - inset - w), 0.0, z1, w, w, f.legs)
                for sx in (-1, 1) for sy in (-1, 1)]

    if f.type in ("table", "desk"):
        out = [box(0, 0, H - 0.04, H, L / 2, D / 2)] + legs(H - 0.04)
        if f.type == "desk":  # a modesty panel at the back
            out.append(box(0, D / 2 - 0.03, 0.3, H - 0.04, L / 2 - 0.06, 0.01))
        return out
    if f.type == "chair":
        seat = min(0.47, H * 0.5)
        return [box(0, 0, seat - 0.06, seat, L / 2, D / 2),
                box(-L / 2 + 0.03, 0, seat, H, 0.03, D / 2 - 0.02)] + legs(seat - 0.06, inset=0.02, w=0.02)
    if f.type == "shelf":
        t = 0.02
        out = [box(sx * (L / 2 - t), 0, 0.0, H, t, D / 2) for sx in (-1, 1)]
        out.append(box(0, -D / 2 + t / 2, 0.0, H, L / 2, t / 2))  # back panel
        n = max(2, int(H / 0.38))
        for k in range(n + 1):
            z = min(H - t, k * H / n)
            out.append(box(0, 0, z, z + t, L / 2 - 2 * t, D / 2))
        # books on the shelves: a few coloured blocks
        rng = np.random.default_rng([int(round(f.center[0] * 100)) % 100003, int(round(f.center[1] * 100)) % 100003])
        for k in range(n):
            z = k * H / n + t
            x0 = -L / 2 + 2 * t
            while x0 < L / 2 - 0.15:
                w = float(rng.uniform(0.04, 0.12))
                hgt = float(rng.uniform(0.18, 0.3))
                if rng.random() < 0.8:
                    out.append(Box(*_local(f, c, s, x0 + w / 2, 0.02, z, z + hgt, w / 2, D / 2 - 0.06, yaw,
                                           f"book{int(rng.integers(0, 4))}")))
                x0 += w + 0.005
        return out
    if f.type == "sofa":
        return [box(0, 0, 0.0, 0.42, L / 2, D / 2), box(0, -D / 2 + 0.1, 0.42, H, L / 2, 0.1),
                box(-L / 2 + 0.1, 0.1, 0.42, 0.6, 0.1, D / 2 - 0.2), box(L / 2 - 0.1, 0.1, 0.42, 0.6, 0.1, D / 2 - 0.2)]
    return [box(0, 0, 0.0, H, L / 2, D / 2)]  # cabinet, column, box: solid


def _local(f, c, s, lx, ly, z0, z1, hx, hy, yaw, material):
    x = f.center[0] + c * lx - s * ly
    y = f.center[1] + s * lx + c * ly
    return (x, y, (z0 + z1) / 2), (hx, hy, (z1 - z0) / 2), yaw, material, True, "book"


def _furniture_rect(f: FurnitureSpec) -> Rect:
    size = f.size or DEFAULT_SIZES[f.type]
    return Rect(f.center[0], f.center[1], size[0] / 2, size[1] / 2, math.radians(f.yaw), f.type)


def rect_signed_distance(xy: np.ndarray, rects: np.ndarray) -> np.ndarray:
    """Exact signed distance [B, R] from points [B, 2] to oriented rectangles [R, 5] (cx cy hx hy yaw)."""
    c, s = np.cos(rects[:, 4]), np.sin(rects[:, 4])
    dx = xy[:, 0:1] - rects[None, :, 0]
    dy = xy[:, 1:2] - rects[None, :, 1]
    qx = np.abs(c * dx + s * dy) - rects[None, :, 2]
    qy = np.abs(-s * dx + c * dy) - rects[None, :, 3]
    outside = np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0))
    inside = np.minimum(np.maximum(qx, qy), 0.0)
    return outside + inside


# built-in book colours for shelves
BOOK_MATERIALS = {
    "book0": MaterialSpec(color=(0.5, 0.08, 0.06), roughness=0.8),
    "book1": MaterialSpec(color=(0.06, 0.18, 0.45), roughness=0.8),
    "book2": MaterialSpec(color=(0.75, 0.7, 0.55), roughness=0.8),
    "book3": MaterialSpec(color=(0.1, 0.35, 0.15), roughness=0.8),
}


class Layout:
    """A parsed layout: boxes to draw, obstacle footprints, signed distance and occupancy."""

    def __init__(self, spec: LayoutSpec, path: Path | None = None):
        self.spec = spec
        self.path = path
        boxes: list[Box] = []
        for i, w in enumerate(spec.walls):
            boxes += _wall_boxes(w, spec.wall_height, f"walls[{i}]")
        for i, g in enumerate(spec.glass):
            boxes += _glass_boxes(g, spec.wall_height, f"glass[{i}]")
        rects = [Rect(b.center[0], b.center[1], b.half[0], b.half[1], b.yaw, b.kind)
                 for b in boxes if b.z_range[0] < spec.robot_height - 1e-9 and b.kind != "glass-handle"]
        for f in spec.furniture:
            boxes += _furniture_boxes(f, spec.wall_height)
            rects.append(_furniture_rect(f))
        self.parts: tuple[Box, ...] = tuple(boxes)
        self.footprints: tuple[Rect, ...] = tuple(rects)
        self._rects = np.array([[r.cx, r.cy, r.hx, r.hy, r.yaw] for r in rects], dtype=np.float64).reshape(-1, 5)
        self.materials = {**BUILTIN_MATERIALS, **BOOK_MATERIALS, **spec.materials}
        self._occupancy: dict = {}

    # -- facts -----------------------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return self.spec.bounds

    @property
    def robot_height(self) -> float:
        return self.spec.robot_height

    def rooms(self, split: str | None = None) -> list[RoomSpec]:
        return [r for r in self.spec.rooms if split is None or r.split == split]

    def room_of(self, xy: np.ndarray) -> np.ndarray:
        """Index into spec.rooms of the room holding each point [B, 2] (first match), -1 for none."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        out = np.full(len(xy), -1)
        for i, r in reversed(list(enumerate(self.spec.rooms))):
            inside = (xy[:, 0] >= r.rect[0]) & (xy[:, 0] <= r.rect[2]) & (xy[:, 1] >= r.rect[1]) & (xy[:, 1] <= r.rect[3])
            out[inside] = i
        return out

    @cached_property
    def fingerprint(self) -> str:
        import hashlib

        return hashlib.sha256(self.spec.model_dump_json(by_alias=True).encode()).hexdigest()[:16]

    # -- distances -----------------------------------------------------------------------------
    def signed_distance(self, xy: np.ndarray, chunk: int = 1 << 15) -> np.ndarray:
        """Signed Euclidean distance (m) [B] from points [B, 2] to the obstacles, negative inside.

        The obstacles are the union of the footprints and everything outside `bounds`. Exact
        outside the obstacles and on their boundary; inside, it is the depth in the footprint the
        point is deepest in (where footprints overlap the true depth can be larger; the sign is exact).
        """
        xy = np.asarray(xy, dtype=np.float64)
        if xy.ndim != 2 or xy.shape[1] != 2:
            raise ValueError(f"signed_distance: points must be [B, 2], got shape {xy.shape}")
        uniq, inverse = np.unique(xy, axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        x0, y0, x1, y1 = self.bounds
        bounds_rect = np.array([[(x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2, (y1 - y0) / 2, 0.0]])
        out = np.empty(len(uniq))
        for start in range(0, len(uniq), chunk):
            p = uniq[start:start + chunk]
            d = -rect_signed_distance(p, bounds_rect)[:, 0]
            if len(self._rects):
                d = np.minimum(d, rect_signed_distance(p, self._rects).min(axis=1))
            out[start:start + chunk] = d
        return out[inverse]

    def conditions(self, inflate: float = 0.0, x: str = "x", y: str = "y") -> list[str]:
        """The obstacle set as spec conditions, one per footprint plus one for outside `bounds`: their
        union's level function (the minimum) is `signed_distance - inflate` wherever that is positive
        (outside the obstacles). For specs whose obstacles cannot name a layout."""
        out = []
        for r in self.footprints:
            c, s = math.cos(r.yaw), math.sin(r.yaw)
            u = f"abs({c!r} * ({x} - {r.cx!r}) + {s!r} * ({y} - {r.cy!r})) - {r.hx!r}"
            w = f"abs({-s!r} * ({x} - {r.cx!r}) + {c!r} * ({y} - {r.cy!r})) - {r.hy!r}"
            out.append(f"hypot(max({u}, 0), max({w}, 0)) + min(max({u}, {w}), 0) <= {float(inflate)!r}")
        x0, y0, x1, y1 = self.bounds
        out.append(f"min(min({x} - {x0!r}, {x1!r} - {x}), min({y} - {y0!r}, {y1!r} - {y})) <= {float(inflate)!r}")
        return out

    def occupancy(self, resolution: float, inflate: float = 0.0) -> tuple[np.ndarray, tuple[float, float]]:
        """Boolean grid [ny, nx] over `bounds`, True where signed_distance(cell centre) <= inflate.

        Returns (grid, origin): cell [iy, ix] is centred at (origin[0] + ix * resolution,
        origin[1] + iy * resolution).
        """
        if not resolution > 0:
            raise ValueError(f"occupancy: resolution must be positive, got {resolution}")
        key = (float(resolution), float(inflate))
        if key not in self._occupancy:
            self._occupancy[key] = self._occupancy_grid(resolution, inflate)
        grid, origin = self._occupancy[key]
        return grid.copy(), origin

    def _occupancy_grid(self, resolution: float, inflate: float):
        x0, y0, x1, y1 = self.bounds
        nx = max(1, int(math.ceil((x1 - x0) / resolution)))
        ny = max(1, int(math.ceil((y1 - y0) / resolution)))
        origin = (x0 + resolution / 2, y0 + resolution / 2)
        xs = origin[0] + resolution * np.arange(nx)
        ys = origin[1] + resolution * np.arange(ny)
        X, Y = np.meshgrid(xs, ys)
        sd = self.signed_distance(np.stack([X.ravel(), Y.ravel()], axis=1)).reshape(ny, nx)
        return sd <= inflate, origin


def _format_validation(exc: ValidationError) -> str:
    lines = []
    for err in exc.errors(include_url=False):
        loc = ".".join(str(p) for p in err["loc"]) or "<file>"
        msg = err["msg"]
        if msg.startswith("Value error, "):
            msg = msg[len("Value error, "):]
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        lines.append(f"{loc}: {msg}")
    return "; ".join(lines)


def parse_layout(data, path: Path | None = None) -> Layout:
    where = str(path) if path else "layout"
    if not isinstance(data, dict):
        raise UserError(f"layout {where}: a layout must be a mapping with keys layout, bounds, walls, ...")
    if data.get("layout") != LAYOUT_VERSION:
        raise UserError(f"layout {where}: the first key must be 'layout: {LAYOUT_VERSION}' (format version), "
                        f"got {data.get('layout')!r}")
    try:
        spec = LayoutSpec.model_validate(data)
    except ValidationError as exc:
        raise UserError(f"layout {where}: {_format_validation(exc)}") from None
    try:
        return Layout(spec, path)
    except ValueError as exc:
        raise UserError(f"layout {where}: {exc}") from None


_CACHE: dict[tuple[str, float], Layout] = {}


def load_layout(path: str | Path) -> Layout:
    """Read a layout YAML file; a missing, unreadable or invalid file is a UserError naming it."""
    path = Path(path).expanduser()
    if not path.is_file():
        raise UserError(f"layout {path}: no such file" if not path.exists() else f"layout {path}: not a file")
    try:
        key = (str(path.resolve()), path.stat().st_mtime)
    except OSError as exc:
        raise UserError(f"layout {path}: cannot be read ({exc})") from None
    if key in _CACHE:
        return _CACHE[key]
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"layout {path}: cannot be read ({exc})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise UserError(f"layout {path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    layout = parse_layout(data, path)
    _CACHE[key] = layout
    return layout

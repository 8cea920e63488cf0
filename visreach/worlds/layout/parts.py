"""A layout's geometry: the 3-D boxes a renderer draws for walls, glass and furniture, the 2-D
footprints of the obstacles, and the exact signed distance to oriented rectangles."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .format import (DEFAULT_FURNITURE_MATERIAL, DEFAULT_SIZES, FurnitureSpec, GlassSpec, OpeningSpec, RecessSpec,
                     WallSpec)


@dataclass(frozen=True)
class Box:
    """A box to draw: centre (x, y, z), half sizes (along its yawed x, y, and z), yaw (rad)."""

    center: tuple[float, float, float]
    half: tuple[float, float, float]
    yaw: float
    material: str
    visible: bool = True  # False: an obstacle the renderer does not draw (clear glass)
    kind: str = ""  # what it belongs to: wall, glass, furniture type, ...
    part: str = ""  # which part of a piece of furniture: leg, top, seat, back, pole, foot, hook, ...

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
    name: str = ""  # the named part it is ("chair leg at (2.1, 3.4)"); "" for "<kind> at (cx, cy)"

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


def wall_boxes(w: WallSpec, wall_height: float, where: str) -> list[Box]:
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


def glass_boxes(g: GlassSpec, wall_height: float, where: str) -> list[Box]:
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
        frosted = g.pane == "frosted"
        boxes.append(_segment_box(a, b, s0, s1, t, g.sill, top - fw, g.pane_material if frosted else "glass",
                                  visible=frosted, kind="glass"))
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


def furniture_boxes(f: FurnitureSpec, wall_height: float, where: str = "furniture") -> list[Box]:
    size = f.size or DEFAULT_SIZES[f.type]
    L, D, H = size[0], size[1], size[2] if size[2] is not None else wall_height
    yaw = math.radians(f.yaw)
    c, s = math.cos(yaw), math.sin(yaw)
    mat = f.material or DEFAULT_FURNITURE_MATERIAL[f.type]

    def box(lx, ly, z0, z1, hx, hy, material=mat, part=""):
        x = f.center[0] + c * lx - s * ly
        y = f.center[1] + s * lx + c * ly
        return Box((x, y, (z0 + z1) / 2), (hx, hy, (z1 - z0) / 2), yaw, material, True, f.type, part)

    def legs(z1, inset=0.04, w=0.025):
        w = f.leg / 2 if f.leg is not None else w
        if 2 * (inset + w) >= min(L, D):
            raise ValueError(f"{where}: legs {2 * w:g} m wide do not fit under a {f.type} {L:g} x {D:g} m "
                             f"(narrower than {min(L, D) - 2 * inset:g} m)")
        return [box(sx * (L / 2 - inset - w), sy * (D / 2 - inset - w), 0.0, z1, w, w, f.legs, "leg")
                for sx in (-1, 1) for sy in (-1, 1)]

    if f.type in ("table", "desk", "high_table"):
        out = [box(0, 0, H - 0.04, H, L / 2, D / 2, part="top")] + legs(H - 0.04)
        if f.type == "desk":  # a modesty panel at the back
            out.append(box(0, D / 2 - 0.03, 0.3, H - 0.04, L / 2 - 0.06, 0.01, part="panel"))
        return out
    if f.type == "chair":
        seat = min(0.47, H * 0.5)
        return [box(0, 0, seat - 0.06, seat, L / 2, D / 2, part="seat"),
                box(-L / 2 + 0.03, 0, seat, H, 0.03, D / 2 - 0.02, part="back")] + legs(seat - 0.06, inset=0.02, w=0.02)
    if f.type == "coat_stand":
        # a shaft on two crossed feet, four hooks near the top (above a 1 m robot: drawn, not in its way)
        w = (f.leg or 0.04) / 2
        if 2 * w >= min(L, D):
            raise ValueError(f"{where}: a shaft {2 * w:g} m wide does not fit a coat stand {L:g} x {D:g} m")
        out = [box(0, 0, 0.0, H, w, w, part="pole"),
               box(0, 0, 0.0, 0.03, L / 2, 0.015, part="foot"), box(0, 0, 0.0, 0.03, 0.015, D / 2, part="foot")]
        z = H - 0.2
        out += [box(sx * L / 4, 0, z, z + 0.03, L / 4, 0.01, part="hook") for sx in (-1, 1)]
        out += [box(0, sy * D / 4, z, z + 0.03, 0.01, D / 4, part="hook") for sy in (-1, 1)]
        return out
    if f.type == "pole":
        if f.leg is not None:
            L = D = f.leg
        return [box(0, 0, 0.0, H, L / 2, D / 2, part="pole")]
    if f.type == "shelf":
        t = 0.02
        out = [box(sx * (L / 2 - t), 0, 0.0, H, t, D / 2, part="side") for sx in (-1, 1)]
        out.append(box(0, -D / 2 + t / 2, 0.0, H, L / 2, t / 2, part="back"))  # back panel
        n = max(2, int(H / 0.38))
        for k in range(n + 1):
            z = min(H - t, k * H / n)
            out.append(box(0, 0, z, z + t, L / 2 - 2 * t, D / 2, part="board"))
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
        return [box(0, 0, 0.0, 0.42, L / 2, D / 2, part="seat"), box(0, -D / 2 + 0.1, 0.42, H, L / 2, 0.1, part="back"),
                box(-L / 2 + 0.1, 0.1, 0.42, 0.6, 0.1, D / 2 - 0.2, part="arm"),
                box(L / 2 - 0.1, 0.1, 0.42, 0.6, 0.1, D / 2 - 0.2, part="arm")]
    return [box(0, 0, 0.0, H, L / 2, D / 2)]  # cabinet, column, box: solid


def furniture_label(f: FurnitureSpec) -> str:
    """The kind as words: high_table -> high table."""
    return f.type.replace("_", " ")


def part_name(label: str, x: float, y: float) -> str:
    """A named part, as the obstacle set and the scene parts both name it: "chair leg at (12.4, 9.9)"."""
    return f"{label} at ({x:.1f}, {y:.1f})"


def part_label(name: str) -> str:
    """The kind of part a name (part_name) gives, without where it stands: "chair leg"."""
    return name.split(" at (")[0]


def furniture_obstacles(f: FurnitureSpec, boxes: list[Box], robot_height: float) -> tuple[list[str], list[Rect]]:
    """The named part of each of the piece's boxes, and its obstacles: by parts, every box whose bottom is
    below the robot, named by its part ("table leg at (x, y)", at the box's own centre); otherwise the
    bounding rectangle, named by the piece ("chair at (x, y)", at its centre)."""
    if not f.by_parts:
        name = part_name(f.type, *f.center)
        return [name] * len(boxes), [furniture_rect(f)]
    label = furniture_label(f)
    names, rects = [], []
    for b in boxes:
        sub = b.kind if b.kind == "book" else label if b.part in ("", f.type) else f"{label} {b.part}"
        name = part_name(sub, b.center[0], b.center[1])
        names.append(name)
        if b.z_range[0] < robot_height - 1e-9 and b.kind != "book":  # books stand inside the shelf
            rects.append(Rect(b.center[0], b.center[1], b.half[0], b.half[1], b.yaw, sub, name))
    return names, rects


def recess_boxes(r: RecessSpec, wall_height: float) -> list[Box]:
    """The three walls of a recess, on the inside of `rect`'s closed sides (its floor stays `rect` less
    the walls), each running the full length of its side so the corners close."""
    x0, y0, x1, y1 = r.rect
    t, h = r.thickness, r.height or wall_height
    sides = {"south": ((x0 + x1) / 2, y0 + t / 2, (x1 - x0) / 2, t / 2),
             "north": ((x0 + x1) / 2, y1 - t / 2, (x1 - x0) / 2, t / 2),
             "west": (x0 + t / 2, (y0 + y1) / 2, t / 2, (y1 - y0) / 2),
             "east": (x1 - t / 2, (y0 + y1) / 2, t / 2, (y1 - y0) / 2)}
    return [Box((cx, cy, h / 2), (hx, hy, h / 2), 0.0, r.material, True, "recess", side)
            for side, (cx, cy, hx, hy) in sides.items() if side != r.open]


def _local(f, c, s, lx, ly, z0, z1, hx, hy, yaw, material):
    x = f.center[0] + c * lx - s * ly
    y = f.center[1] + s * lx + c * ly
    return (x, y, (z0 + z1) / 2), (hx, hy, (z1 - z0) / 2), yaw, material, True, "book", "book"


def furniture_rect(f: FurnitureSpec) -> Rect:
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

"""Layout file -> geometry: parsing errors, exact signed distance, occupancy, what counts as obstacle."""

from __future__ import annotations

import math

import numpy as np
import pytest

from visreach.core.errors import UserError
from visreach.worlds.layout import load_layout, parse_layout, rect_signed_distance

BASE = {"layout": 1, "bounds": [0, 0, 10, 8]}


def test_office_layout_has_the_case_study_pieces(layout):
    kinds = {b.kind for b in layout.parts}
    assert {"wall", "lintel", "glass", "glass-sill", "glass-frame", "table", "chair", "shelf", "desk"} <= kinds
    assert {r.split for r in layout.spec.rooms} == {"train", "test"}
    # the glass pane is an obstacle the renderer does not draw
    glass = [b for b in layout.parts if b.kind == "glass"]
    assert glass and not any(b.visible for b in glass)
    assert any(r.kind == "glass" for r in layout.footprints)
    # lintels over doorways are drawn, but they are above the robot: no footprint
    assert not any(r.kind == "lintel" for r in layout.footprints)


def test_signed_distance_is_exact_for_a_rotated_box():
    lay = parse_layout({**BASE, "furniture": [{"type": "box", "center": [5, 4], "size": [2, 1, 0.5], "yaw": 30}]})
    yaw = math.radians(30)
    c, s = math.cos(yaw), math.sin(yaw)
    ax, ay = np.array([c, s]), np.array([-s, c])
    centre = np.array([5.0, 4.0])
    pts = np.array([
        centre + 1.5 * ax,                 # 0.5 beyond the end face
        centre + 1.0 * ax + 0.5 * ay + 0.3 * (ax + ay) / math.sqrt(2),  # 0.3 off a corner, diagonally
        centre,                            # centre: 0.5 deep (half the depth)
        centre + 0.9 * ax,                 # 0.1 inside the end face
    ])
    np.testing.assert_allclose(lay.signed_distance(pts), [0.5, 0.3, -0.5, -0.1], atol=1e-12)


def test_signed_distance_matches_brute_force_and_counts_outside_as_occupied(layout):
    rng = np.random.default_rng(1)
    pts = rng.uniform([-1, -1], [17, 15], size=(3000, 2))
    sd = layout.signed_distance(pts)
    # independent check: distance to the nearest edge of any footprint polygon (point-segment
    # distances), valid outside the footprints
    a = np.concatenate([r.corners() for r in layout.footprints])
    b = np.concatenate([np.roll(r.corners(), -1, axis=0) for r in layout.footprints])
    free = sd > 1e-6
    q = pts[free]
    ab = b - a
    t = np.clip(((q[:, None, :] - a[None]) * ab[None]).sum(-1) / (ab ** 2).sum(-1)[None], 0, 1)
    near = np.linalg.norm(q[:, None, :] - (a[None] + t[..., None] * ab[None]), axis=-1).min(1)
    inside_bounds = (pts[:, 0] > 0) & (pts[:, 0] < 16) & (pts[:, 1] > 0) & (pts[:, 1] < 14)
    assert (sd[~inside_bounds] < 0).all()
    wall = np.minimum.reduce([q[:, 0], 16 - q[:, 0], q[:, 1], 14 - q[:, 1]])
    np.testing.assert_allclose(sd[free], np.minimum(near, wall), atol=1e-9)


def test_occupancy_agrees_with_signed_distance(layout):
    grid, origin = layout.occupancy(0.1, inflate=0.18)
    assert grid.shape == (140, 160)
    iy, ix = 71, 113
    p = np.array([[origin[0] + ix * 0.1, origin[1] + iy * 0.1]])
    assert grid[iy, ix] == (layout.signed_distance(p)[0] <= 0.18)
    raw, _ = layout.occupancy(0.1)
    assert raw.sum() < grid.sum()  # inflating only adds
    assert 0.1 < raw.mean() < 0.4


def test_rect_signed_distance_shapes():
    d = rect_signed_distance(np.zeros((4, 2)), np.array([[0, 0, 1, 1, 0.0], [3, 0, 1, 1, 0.0]]))
    assert d.shape == (4, 2)
    np.testing.assert_allclose(d[0], [-1, 2])


@pytest.mark.parametrize("data, words", [
    ({"bounds": [0, 0, 1, 1]}, "layout: 1"),
    ({**BASE, "walls": [{"from": [0, 0], "to": [5, 0], "material": "nope"}]}, "unknown materials"),
    ({**BASE, "walls": [{"from": [0, 0], "to": [5, 0], "openings": [{"at": 4.8, "width": 1.0}]}]}, "outside the segment"),
    ({**BASE, "walls": [{"from": [1, 1], "to": [1, 1]}]}, "same point"),
    ({**BASE, "bounds": [0, 0, -1, 5]}, "xmin < xmax"),
    ({**BASE, "furniture": [{"type": "piano", "center": [1, 1]}]}, "furniture[0].type"),
    ({**BASE, "chairs": []}, "unknown key"),
    ({**BASE, "rooms": [{"name": "far", "rect": [20, 20, 24, 24]}]}, "rooms[0] (far): its rect"),
    ({**BASE, "lights": [{"position": [1, 1, 0]}]}, "lights[0]: its height 0 m is not above the floor"),
    ([1, 2], "must be a mapping"),
])
def test_bad_layouts_are_user_errors_naming_the_file_and_problem(tmp_path, data, words):
    import yaml

    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(UserError) as err:
        load_layout(path)
    assert str(path) in str(err.value) and words in str(err.value)


@pytest.mark.parametrize("text, words", [
    # issue 29: NaN and infinity named by key (the rect check used to say only that xmin < xmax failed)
    ("layout: 1\nbounds: [0, 0, 10, 8]\nwalls: [{from: [0, .nan], to: [5, 0]}]\n", "walls[0].from[1]: must be a finite number, got nan"),
    ("layout: 1\nbounds: [0, 0, .inf, 8]\n", "bounds[2]: must be a finite number, got inf"),
    # issue 29, item 22: read with the spec's bounds (a RecursionError and an alias bomb before)
    ("layout: 1\nbounds: [0, 0, 10, 8]\nnotes: " + "[" * 5000 + "]" * 5000 + "\n", "the layout is nested too deeply"),
    ("layout: 1\nbounds: [0, 0, 10, 8]\n" + "".join(
        f"l{i}: &l{i} [{', '.join([f'*l{i - 1}'] * 9) if i else ', '.join(['x'] * 9)}]\n" for i in range(10)),
     "too many YAML aliases"),
])
def test_bad_layout_files_name_the_file_and_key(tmp_path, text, words):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(UserError) as err:
        load_layout(path)
    assert str(path) in str(err.value) and words in str(err.value), str(err.value)


def test_missing_and_unparsable_files(tmp_path):
    with pytest.raises(UserError, match="no such file"):
        load_layout(tmp_path / "none.yaml")
    bad = tmp_path / "broken.yaml"
    bad.write_text("layout: 1\nbounds: [0, 0\n")
    with pytest.raises(UserError, match="not valid YAML"):
        load_layout(bad)


def test_conditions_give_the_signed_distance_outside(layout):
    from visreach.core.expr import BatchFunction

    fn = BatchFunction(layout.conditions(0.18), ("x", "y"), {}, condition=True)
    pts = np.random.default_rng(2).uniform([-1, -1], [17, 15], size=(2000, 2))
    level = fn(pts).min(axis=1)
    sd = layout.signed_distance(pts) - 0.18
    np.testing.assert_allclose(level[sd > 0], sd[sd > 0], atol=1e-9)
    assert ((level <= 0) == (sd <= 0)).all()


def test_nearest_part_names_the_footprint_a_point_is_beside():
    lay = parse_layout({**BASE, "furniture": [{"type": "box", "center": [3, 4], "size": [1, 1, 0.5]},
                                              {"type": "table", "center": [7, 4], "size": [2, 1, 0.7]}]})
    names = lay.nearest_part(np.array([[3.0, 4.8], [7.0, 3.2], [5.0, 4.0], [4.4, 4.0], [0.1, 4.0], [7.0, 4.0]]))
    # between the two: the table's edge (x = 6) is 1.0 m away, the box's (x = 3.5) 1.5 m, then 0.9 m
    assert names == ["box at (3.0, 4.0)", "table at (7.0, 4.0)", "table at (7.0, 4.0)", "box at (3.0, 4.0)",
                     "outside the layout", "table at (7.0, 4.0)"]
    assert parse_layout(BASE).nearest_part(np.array([[5.0, 4.0]])) == ["outside the layout"]

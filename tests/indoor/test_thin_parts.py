"""Thin parts, glass and recesses in a layout (issue 26): a leg is an obstacle of its own size in the
set source and is drawn where it stands (the real renderer's segmentation shows the leg's part at the
pixels it projects to), clear and frosted panes render as the layout says, a coarse grid sees a thin
pole through the set source's margin, and bad furniture is refused in the layout's own words."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from visreach.core.errors import UserError
from visreach.worlds.layout import load_layout, parse_layout

from indoor_helpers import make_system

# A small room: a bar-height table (its top is above the robot, so only its legs are in the way), a coat
# stand, a chair by parts, and a glass partition at x = 4: a clear pane to the south, a frosted one north.
PROBE = {
    "layout": 1, "name": "probe", "bounds": [0, 0, 8, 6],
    "materials": {"frost": {"color": [0.2, 0.75, 0.3], "roughness": 0.3}},
    "floors": [{"rect": [0, 0, 8, 6], "material": "floor"}],
    "walls": [{"from": [0, 0], "to": [8, 0]}, {"from": [8, 0], "to": [8, 6]}, {"from": [8, 6], "to": [0, 6]},
              {"from": [0, 6], "to": [0, 0]}],
    "glass": [{"from": [4, 0], "to": [4, 2.9]},
              {"from": [4, 3.1], "to": [4, 6], "pane": "frosted", "pane_material": "frost"}],
    "recesses": [{"rect": [6.5, 0.1, 7.9, 1.0], "open": "north"}],
    "furniture": [{"type": "high_table", "center": [2.2, 3.0], "size": [0.8, 0.8, 1.1], "legs": "metal"},
                  {"type": "coat_stand", "center": [6.0, 5.0]},
                  {"type": "chair", "center": [6.0, 3.0], "obstacle": "parts"}],
    "lights": [{"position": [2.0, 3.0, 2.5]}, {"position": [6.0, 3.0, 2.5]}],
}
LEG = (2.2 - 0.335, 3.0 + 0.335)  # the table's north-west leg: 0.4 - 0.04 inset - 0.025 half-width from the centre


@pytest.fixture(scope="module")
def probe(tmp_path_factory):
    path = tmp_path_factory.mktemp("probe") / "probe.yaml"
    path.write_text(yaml.safe_dump(PROBE))
    return path


@pytest.fixture(scope="module")
def probe_sensor(probe):
    from visreach.plugins.sensors.sapien_indoor import IndoorSensor, IndoorSensorConfig

    config = IndoorSensorConfig.model_validate({"layout": str(probe), "camera": {"width": 64, "height": 64}},
                                               context={"spec_dir": probe.parent})
    s = IndoorSensor(config, make_system())
    yield s
    s.close()


def pixel_of(point, pose, width=64, fov_deg=90.0, mount=0.8, tilt_deg=45.0):
    """(row, column) of a world point [3] in the image of the robot at pose (x, y, theta): the camera is
    `mount` up, tilted down by `tilt_deg`, square pixels, principal point at the centre."""
    x, y, th = pose
    d = np.array([point[0] - x, point[1] - y, point[2] - mount])
    ahead = np.array([math.cos(th), math.sin(th), 0.0])
    left = np.array([-math.sin(th), math.cos(th), 0.0])
    t = math.radians(tilt_deg)
    forward = math.cos(t) * ahead - math.sin(t) * np.array([0, 0, 1.0])
    up = math.sin(t) * ahead + math.cos(t) * np.array([0, 0, 1.0])
    f = (width / 2) / math.tan(math.radians(fov_deg) / 2)
    depth = d @ forward
    return int(math.floor(width / 2 - f * (d @ up) / depth)), int(math.floor(width / 2 - f * (d @ left) / depth))


def test_a_leg_is_an_obstacle_of_its_own_size_in_the_set_source(probe):
    from visreach.plugins.sets.layout import LayoutObstacles, LayoutObstaclesConfig

    config = LayoutObstaclesConfig.model_validate({"layout": str(probe), "inflate": 0.18},
                                                  context={"spec_dir": probe.parent})
    source = LayoutObstacles(config, make_system())
    states = np.array([[LEG[0], LEG[1], 0, 0, 0],          # the leg's centre
                       [LEG[0] + 0.025 + 0.18 + 0.01, LEG[1], 0, 0, 0],  # 1 cm beyond the inflated leg
                       [LEG[0] + 0.025 + 0.18 - 0.01, LEG[1], 0, 0, 0],  # 1 cm inside it
                       [2.2, 3.0, 0, 0, 0]])                 # under the table top, between the legs
    level = source.level(states)
    np.testing.assert_allclose(level[:3], [-0.025 - 0.18, 0.01, -0.01], atol=1e-9)
    assert level[3] > 0.2  # the floor between the legs is free: the top (1.06 m up) is above the robot
    assert source.parts(states[:1]) == ["high table leg at (1.9, 3.3)"]
    # the same table as one footprint rectangle: the floor under it is occupied
    solid = parse_layout({**PROBE, "furniture": [{**PROBE["furniture"][0], "obstacle": "footprint"}]})
    assert solid.signed_distance(np.array([[2.2, 3.0]]))[0] < 0
    layout = load_layout(probe)
    kinds = {r.kind for r in layout.footprints}
    assert {"high table leg", "coat stand pole", "coat stand foot", "chair leg", "chair seat", "recess", "glass"} <= kinds
    assert "high table top" not in kinds and "coat stand hook" not in kinds  # drawn above the robot: no obstacle


def test_a_coarse_grid_sees_a_thin_pole_through_the_margin(tmp_path):
    """A pole inflated by the robot's radius is 0.41 m wide; on a 0.5 m grid it can stand between four
    nodes, all free. A margin of half the cell's diagonal marks them, so the obstacle is not lost."""
    from visreach.plugins.sets.layout import LayoutObstacles, LayoutObstaclesConfig

    path = tmp_path / "pole.yaml"
    path.write_text(yaml.safe_dump({"layout": 1, "bounds": [-1, -1, 4, 4],
                                    "furniture": [{"type": "pole", "center": [1.5, 1.5]}]}))
    system = make_system(states=("x", "y"))
    xs = np.linspace(0.25, 2.75, 6)  # nodes 0.5 m apart, the pole's centre in the middle of a cell
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    nodes = np.stack([X.ravel(), Y.ravel()], 1)
    corners = (np.abs(nodes[:, 0] - 1.5) < 0.3) & (np.abs(nodes[:, 1] - 1.5) < 0.3)
    assert corners.sum() == 4
    for margin, occupied in ((0.0, False), (0.5 * math.sqrt(2) / 2, True)):
        config = LayoutObstaclesConfig.model_validate({"layout": str(path), "inflate": 0.18, "margin": margin},
                                                      context={"spec_dir": tmp_path})
        level = LayoutObstacles(config, system).level(nodes)
        assert ((level[corners] <= 0) == occupied).all(), (margin, level[corners])
        assert (level[~corners] > 0).all()  # and only the cell's own corners


def test_the_leg_is_drawn_where_it_stands(probe_sensor):
    """Segmentation shows the leg's part at the pixel the leg projects to; the pixels labelled with it see
    world points on the leg; taking the part out changes those pixels and no others."""
    pose = (1.0, 3.0, 0.0)
    parts = probe_sensor.scene_parts()
    name = "high table leg at (1.9, 3.3)"
    assert name in parts.removable and "high table top at (2.2, 3.0)" in parts.names
    assert {"coat stand pole at (6.0, 5.0)", "glass pane at (4.0, 4.5)", "recess at (7.2, 0.6)"} <= set(parts.names)
    labels = parts.segment(np.array([pose]))[0]
    k = parts.names.index(name)
    row, col = pixel_of((LEG[0], LEG[1], 0.3), pose)
    assert labels[row, col] == k, (row, col, parts.names[labels[row, col]])
    world, hit = probe_sensor._parts_scene.points(*pose)
    on_leg = world[labels == k]
    assert len(on_leg) >= 5
    assert (np.abs(on_leg[:, 0] - LEG[0]) < 0.03).all() and (np.abs(on_leg[:, 1] - LEG[1]) < 0.03).all()
    image = probe_sensor.observe(np.array([pose]))
    assert np.array_equal(parts.observe_without(np.array([pose]), ()), image)  # both scenes draw the same
    changed = np.any(parts.observe_without(np.array([pose]), [name]) != image, axis=-1)[0]
    assert changed[labels == k].mean() > 0.8 and not (changed & (labels != k)).any()


def test_widen_draws_a_leg_wider_and_leaves_the_obstacle_as_it_is(probe):
    """`widen` (an ablation of how thin a part looks): the widened leg covers more pixels, on both sides of
    where it stood, and the set source's obstacle is the same thin leg; an unknown kind is refused."""
    from visreach.plugins.sensors.sapien_indoor import IndoorSensor, IndoorSensorConfig

    pose = np.array([(1.0, 3.0, 0.0)])
    name = "high table leg at (1.9, 3.3)"
    counts = {}
    for widen in ({}, {"high table leg": 0.15}):
        config = IndoorSensorConfig.model_validate({"layout": str(probe), "camera": {"width": 64, "height": 64},
                                                    "widen": widen}, context={"spec_dir": probe.parent})
        IndoorSensor.check(config, make_system())
        s = IndoorSensor(config, make_system())
        try:
            parts = s.scene_parts()
            labels = parts.segment(pose)[0]
            counts[bool(widen)] = int((labels == parts.names.index(name)).sum())
            assert np.array_equal(parts.observe_without(pose, ()), s.observe(pose))  # both scenes widen alike
        finally:
            s.close()
    assert counts[True] >= 2 * counts[False] > 0, counts
    layout = load_layout(probe)
    assert [f for f in layout.footprints if f"{f.kind} at ({f.cx:.1f}, {f.cy:.1f})" == name][0].hx < 0.03
    bad = IndoorSensorConfig.model_validate({"layout": str(probe), "widen": {"table legs": 0.15}},
                                            context={"spec_dir": probe.parent})
    with pytest.raises(UserError, match="no part or kind of part 'table legs' \\(did you mean 'high table leg'"):
        IndoorSensor.check(bad, make_system())


def test_glass_panes_render_as_the_layout_says(probe_sensor):
    """The clear pane is not drawn (the floor behind it shows through); the frosted one is, in its material."""
    parts = probe_sensor.scene_parts()
    clear, frosted = (1.0, 1.5, 0.0), (3.0, 4.5, 0.0)
    labels = parts.segment(np.array([clear, frosted]))
    for pose, lab in zip((clear, frosted), labels):
        row, col = pixel_of((4.0, pose[1], 0.6), pose)
        world, hit = probe_sensor._parts_scene.points(*pose)
        name = parts.names[lab[row, col]]
        if pose is clear:
            assert not name.startswith("glass pane"), name
            assert hit[row, col] and world[row, col, 0] > 4.05  # seen through: beyond the pane
        else:
            assert name == "glass pane at (4.0, 4.5)", name
            assert abs(world[row, col, 0] - 3.97) < 0.02  # the pane's face (0.06 m thick)
            rgb = probe_sensor.observe(np.array([pose]))[0, row, col].astype(int)
            assert rgb[1] > rgb[0] + 20 and rgb[1] > rgb[2] + 20, rgb  # the frost material is green
    assert not any(parts.names[k].startswith("glass pane at (4.0, 1.4)") for k in np.unique(labels))


FURNITURE_ERRORS = [
    ({"type": "high_table", "center": [3, 3], "size": [0.3, 0.3, 1.1], "leg": 0.25},
     "furniture[0]: legs 0.25 m wide do not fit under a high_table 0.3 x 0.3 m (narrower than 0.22 m)"),
    ({"type": "coat_stand", "center": [3, 3], "size": [0.2, 0.2, 1.8], "leg": 0.25},
     "furniture[0]: a shaft 0.25 m wide does not fit a coat stand 0.2 x 0.2 m"),
    ({"type": "chair", "center": [3, 3], "obstacle": "legs"}, "furniture[0].obstacle: input should be 'footprint' or 'parts'"),
    ({"type": "chair", "center": [20, 1]}, "furniture[0]: the chair at [20.0, 1.0] lies outside the layout's bounds"),
    ({"type": "pole", "center": [2, 2], "leg": 0.0}, "furniture[0].leg: input should be greater than 0.005"),
    ({"type": "stool", "center": [2, 2]}, "furniture[0].type"),
]


@pytest.mark.parametrize("piece, words", FURNITURE_ERRORS)
def test_bad_furniture_is_refused_with_its_path(tmp_path, piece, words):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump({"layout": 1, "bounds": [0, 0, 6, 6], "furniture": [piece]}))
    with pytest.raises(UserError) as err:
        load_layout(path)
    assert str(path) in str(err.value) and words in str(err.value), str(err.value)


@pytest.mark.parametrize("extra, words", [
    ({"recesses": [{"rect": [1, 1, 2, 2], "open": "up"}]}, "recesses[0].open: input should be 'north'"),
    ({"recesses": [{"rect": [1, 1, 1.2, 2], "open": "north"}]}, "recesses[0]: walls 0.15 m thick leave no floor"),
    ({"glass": [{"from": [0, 3], "to": [6, 3], "pane": "frosted", "pane_material": "nope"}]},
     "glass[0] uses material 'nope'"),
    ({"glass": [{"from": [0, 3], "to": [6, 3], "pane": "tinted"}]}, "glass[0].pane: input should be 'clear' or 'frosted'"),
])
def test_bad_recesses_and_panes_are_refused_with_their_path(extra, words):
    with pytest.raises(UserError) as err:
        parse_layout({"layout": 1, "bounds": [0, 0, 6, 6], **extra})
    assert words in str(err.value), str(err.value)


def test_what_the_camera_sees_below_the_robot_is_in_the_obstacle_set(probe_sensor):
    """Every surface seen between the floor and the robot's height lies on an obstacle footprint (legs,
    feet, seat, sill, recess walls), and the floor seen between the bar table's legs is free."""
    layout = probe_sensor.layout
    seen_between = 0
    for pose in [(1.0, 3.0, 0.0), (3.4, 3.0, math.pi), (5.0, 3.0, 0.0), (6.0, 3.5, -math.pi / 2), (5.0, 4.2, 0.6)]:
        world, hit = probe_sensor.scene.points(*pose)
        pts = world[hit]
        raised = (pts[:, 2] > 0.04) & (pts[:, 2] < layout.robot_height - 0.05)
        sd = layout.signed_distance(pts[raised, :2])
        assert raised.sum() > 20 and sd.max() < 0.01, (pose, raised.sum(), sd.max())
        floor = pts[pts[:, 2] < 0.005, :2]
        under = (np.abs(floor[:, 0] - 2.2) < 0.2) & (np.abs(floor[:, 1] - 3.0) < 0.2)
        seen_between += under.sum()
        assert (layout.signed_distance(floor[under]) > 0.1).all()
    assert seen_between > 0

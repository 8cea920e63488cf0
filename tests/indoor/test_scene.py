"""The SAPIEN scene agrees with the layout's obstacle set (real renderer)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from visreach.core.errors import UserError

from indoor_helpers import SPECS, make_system

POSES = [(11.0, 9.5, 0.0), (11.0, 9.5, math.pi / 2), (11.0, 9.5, -math.pi / 2), (7.5, 7.0, 0.0),
         (10.0, 7.0, math.pi / 2), (3.0, 4.5, -math.pi / 2), (12.0, 8.2, math.pi / 2), (14.5, 11.0, 0.0)]
SOLID = {"wall", "glass-sill", "glass-frame", "cabinet", "column", "box", "sofa"}  # nothing seen under these


def test_what_the_camera_sees_is_in_the_obstacle_set(sensor, layout):
    """Every surface the camera sees between the floor and the robot's height lies on an obstacle
    footprint; no visible floor lies inside a wall or other solid footprint."""
    from visreach.worlds.layout import rect_signed_distance

    solid = np.array([[r.cx, r.cy, r.hx, r.hy, r.yaw] for r in layout.footprints if r.kind in SOLID])
    n_obstacle = 0
    for pose in POSES:
        world, hit = sensor.scene.points(*pose)
        pts = world[hit]
        z = pts[:, 2]
        raised = (z > 0.03) & (z < layout.robot_height - 0.05)
        sd = layout.signed_distance(pts[raised, :2])
        assert sd.max() < 0.01, f"at {pose}: a visible surface {sd.max():.3f} m outside every footprint"
        n_obstacle += raised.sum()
        floor = pts[z < 0.005, :2]
        depth = rect_signed_distance(floor, solid).min(axis=1)
        assert depth.min() > -0.02, f"at {pose}: floor seen {-depth.min():.3f} m inside a solid footprint"
    assert n_obstacle > 1000  # the poses do look at obstacles


def test_facing_a_wall_the_depth_matches_the_layout(sensor, layout):
    """The centre pixel of the top row looks level: it hits the east wall of the office at x=15.9."""
    world, hit = sensor.scene.points(13.0, 12.0, 0.0)
    w = world.shape[1]
    p = world[0, w // 2 - 1: w // 2 + 1].mean(0)
    assert hit[0, w // 2]
    assert abs(p[0] - 15.9) < 0.02 and abs(p[1] - 12.0) < 0.05 and abs(p[2] - 0.8) < 0.05


def test_images_shape_dtype_and_determinism(sensor):
    states = np.array([[11.0, 9.5, 0.3], [8.0, 8.5, -2.0], [11.0, 9.5, 0.3]])
    a = sensor.observe(states)
    b = sensor.observe(states[::-1])
    assert a.shape == (3, 64, 64, 3) and a.dtype == np.uint8
    np.testing.assert_array_equal(a[0], a[2])
    np.testing.assert_array_equal(a, b[::-1])
    assert not np.array_equal(a[0], a[1])
    assert a.std() > 10  # not a blank picture


def test_heading_turns_the_view(sensor):
    """theta is counter-clockwise: the view at theta + 90 deg looks where the left edge pointed."""
    left, ahead = sensor.observe(np.array([[11.0, 9.5, math.pi / 2], [11.0, 9.5, 0.0]]))
    assert not np.array_equal(left, ahead)


def test_the_sensor_needs_the_pose_states():
    from visreach.plugins.sensors.sapien_indoor import IndoorSensor, IndoorSensorConfig

    config = IndoorSensorConfig.model_validate({"layout": "layouts/office.yaml"}, context={"spec_dir": SPECS})
    with pytest.raises(UserError, match="theta"):
        IndoorSensor.check(config, make_system(depends_on=("x", "y")))
    bad = IndoorSensorConfig.model_validate({"layout": "layouts/office.yaml", "materials": {"nope": [1, 1, 1]}},
                                            context={"spec_dir": SPECS})
    with pytest.raises(UserError, match="nope"):
        IndoorSensor.check(bad, make_system())
    with pytest.raises(ValidationError):
        IndoorSensorConfig.model_validate({"layout": "x.yaml", "camera": {"fov": 90}})
    missing = IndoorSensorConfig.model_validate({"layout": "layouts/none.yaml"}, context={"spec_dir": SPECS})
    with pytest.raises(UserError, match="no such file"):
        IndoorSensor.check(missing, make_system())


def test_every_face_of_a_box_is_seen_from_outside(tmp_path, sensor):
    """The renderer culls faces by their winding: from each side the camera must see the near face
    of a (yawed) box, never the far one."""
    from visreach.plugins.sensors.sapien_indoor import IndoorSensor, IndoorSensorConfig

    (tmp_path / "box.yaml").write_text(
        "layout: 1\nbounds: [0, 0, 10, 10]\n"
        "furniture: [{type: cabinet, center: [5, 5], size: [1.0, 0.6, 1.5], yaw: 30}]\n"
    )
    config = IndoorSensorConfig.model_validate({"layout": "box.yaml", "camera": {"width": 32, "height": 32}},
                                               context={"spec_dir": tmp_path})
    box = IndoorSensor(config, make_system())
    try:
        for k in range(8):  # look at the box from 8 directions, 2 m away
            heading = k * math.pi / 4
            x, y = 5 - 2 * math.cos(heading), 5 - 2 * math.sin(heading)
            world, hit = box.scene.points(x, y, heading)
            p = world[0, 16]  # top row, centre: a nearly level ray at the box
            assert hit[0, 16]
            assert abs(box.layout.signed_distance(p[None, :2])[0]) < 0.01, (k, p)
    finally:
        box.close()


def test_show_glass_draws_the_clear_panes(sensor):
    """The glass ablation: by default the camera looks through the closed glass door at x = 9 into the
    office; with show_glass the pane stops the view at the partition (y = 7.6)."""
    from visreach.plugins.sensors.sapien_indoor import IndoorSensor, IndoorSensorConfig

    config = IndoorSensorConfig.model_validate(
        {"layout": "layouts/office.yaml", "camera": {"width": 64, "height": 64}, "show_glass": True},
        context={"spec_dir": SPECS})
    shown = IndoorSensor(config, make_system())
    try:
        pose = (9.0, 6.85, math.pi / 2)
        clear, _ = sensor.scene.points(*pose)
        pane, hit = shown.scene.points(*pose)
        row = 8  # near the top of the image: a ray that leaves the floor beyond the partition
        assert clear[row, 32, 1] > 8.0  # through the glass, the office
        assert hit[row, 32] and abs(pane[row, 32, 1] - 7.6) < 0.1  # the pane
        assert not np.array_equal(sensor.observe(np.array([pose])), shown.observe(np.array([pose])))
    finally:
        shown.close()

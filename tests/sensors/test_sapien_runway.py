"""The sapien-runway sensor, with the real renderer (SAPIEN 3 on lavapipe or a GPU).

The first picture in a process costs several seconds (shader compilation), so the sensors are
module-scoped and all stay alive together: SAPIEN keeps its compiled pipelines while any scene lives.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from visreach.core.contracts import Sensor, System
from visreach.core.errors import UserError
from visreach.plugins.sensors import sapien_runway
from visreach.plugins.sensors.sapien_runway import RunwaySensor, geometry
from visreach.plugins.sensors.sapien_runway.config import RunwaySensorConfig

ROOT = Path(__file__).resolve().parents[2]
POSE = ("px", "py", "theta")


def make_system(depends_on=POSE) -> System:
    return System(
        states=("px", "py", "theta"),
        controls=("phi",),
        parameters={"v": 5.0, "L": 5.0},
        dynamics={},
        spec_dir=ROOT,
        depends_on=tuple(depends_on),
    )


def make(depends_on=POSE, **config) -> RunwaySensor:
    return RunwaySensor(RunwaySensorConfig.model_validate(config), make_system(depends_on))


@pytest.fixture(scope="module")
def sensors():
    """Every sensor the tests use, built once and kept alive together."""
    made = {
        "morning": make(),
        "night": make(time_of_day=21.0),
        # geometry: a solid centreline and nothing else painted, so lines are easy to find
        "plain": make(runway={"dash_gap": 0.0, "markings": []}),
        # the marking test: one yellow line at a known place, and the same scene without it
        "marked": make(runway={"markings": [dict(py_start=300, py_end=340, px_start=4.0, px_end=4.0, width=0.6)]}),
        "unmarked": make(runway={"markings": []}),
    }
    yield made
    for s in made.values():
        s.close()


def luminance(img: np.ndarray) -> np.ndarray:
    return img[..., :3].astype(np.float64) @ np.array([0.299, 0.587, 0.114])


def obs(sensor, *states) -> np.ndarray:
    return sensor.observe(np.array(states, dtype=np.float64))


# --- registration and configuration -----------------------------------------------------------


def test_registers_through_the_hook():
    got = []
    sapien_runway.register_sensors(register=got.append)
    assert got == [RunwaySensor]
    assert RunwaySensor.name == "sapien-runway" and issubclass(RunwaySensor, Sensor)
    assert RunwaySensor.Config is RunwaySensorConfig


def test_is_a_builtin_of_the_registry():
    from visreach.core.registry import build_registry

    reg = build_registry(entry_points=False).get("sensors", "sapien-runway")
    assert reg.cls is RunwaySensor
    assert "scene" in reg.version and "sapien" in reg.version  # scene changes invalidate stored fields


def test_defaults():
    c = RunwaySensorConfig()
    assert c.time_of_day == 9.0 and c.heading_unit == "deg"
    assert (c.camera.width, c.camera.height) == (256, 128)
    assert c.runway.width == 20.0 and c.runway.start_py < -10 and c.runway.end_py > 700
    assert c.pose.x == "px" and c.pose.y == "py" and c.pose.heading == "theta"
    assert c.camera.lateral_offset > 0  # right wing
    assert {m.kind for m in c.runway.markings} >= {"side-stripe", "threshold", "lead-in", "skid-mark"}


def _all_fields(model):
    for name, field in model.model_fields.items():
        yield model, name, field
        ann = field.annotation
        if isinstance(ann, type) and hasattr(ann, "model_fields"):
            yield from _all_fields(ann)


def test_every_field_has_a_description():
    from visreach.plugins.sensors.sapien_runway.config import MarkingConfig

    missing = [f"{m.__name__}.{n}" for m, n, f in _all_fields(RunwaySensorConfig) if not f.description]
    missing += [f"MarkingConfig.{n}" for n, f in MarkingConfig.model_fields.items() if not f.description]
    assert missing == []
    schema = RunwaySensorConfig.model_json_schema()
    assert schema["additionalProperties"] is False


@pytest.mark.parametrize(
    "config, where",
    [
        ({"time_of_day": 25.0}, "time_of_day"),
        ({"time_of_day": -1}, "time_of_day"),
        ({"heading_unit": "grad"}, "heading_unit"),
        ({"colour": "red"}, "colour"),
        ({"camera": {"width": 4}}, "width"),
        ({"camera": {"fov": 60}}, "fov"),
        ({"camera": {"near": 5.0, "far": 4.0}}, "far"),
        ({"runway": {"width": -3}}, "width"),
        ({"runway": {"start_py": 100, "end_py": 50}}, "end_py"),
        ({"runway": {"markings": [{"py_start": 50, "py_end": 40, "px_start": 0, "px_end": 1}]}}, "py_end"),
        ({"runway": {"markings": [{"py_start": 50, "py_end": 50, "px_start": 1, "px_end": 1}]}}, "no length"),
        ({"runway": {"markings": [{"kind": "zebra", "py_start": 50, "py_end": 60, "px_start": 0, "px_end": 1}]}}, "kind"),
        ({"runway": {"markings": [{"py_start": 50, "py_end": 60, "px_start": 0}]}}, "px_end"),
        ({"pose": {"x": "py"}}, "distinct"),
    ],
)
def test_config_validation_errors(config, where):
    with pytest.raises(ValidationError) as info:
        RunwaySensorConfig.model_validate(config)
    assert where in str(info.value)


def test_missing_pose_state_is_a_user_error():
    with pytest.raises(UserError, match="theta"):
        RunwaySensor(RunwaySensorConfig(), make_system(("px", "py")))


# --- rendering ---------------------------------------------------------------------------------


def test_batch_shape_and_dtype(sensors):
    imgs = obs(sensors["morning"], (0, 110, 0), (3, 150, -10), (-6, 200, 20))
    assert imgs.shape == (3, 128, 256, 3) and imgs.dtype == np.uint8
    assert sensors["morning"].observe(np.zeros((0, 3))).shape == (0, 128, 256, 3)
    with pytest.raises(ValueError, match="states must be"):
        sensors["morning"].observe(np.zeros((2, 2)))


def test_deterministic(sensors):
    s = sensors["morning"]
    states = np.array([(0, 110, 0), (4, 160, -12), (-7, 230, 25)], dtype=np.float64)
    a = s.observe(states)
    b = s.observe(states[::-1])[::-1]  # other order, other batch: same pictures
    c = s.observe(states[1:2])
    assert np.array_equal(a, b)
    assert np.array_equal(a[1:2], c)
    assert not np.array_equal(a[0], a[1])


def test_sky_on_top_ground_below(sensors):
    img = obs(sensors["morning"], (0, 110, 0))[0].astype(int)
    top, bottom = img[:8].reshape(-1, 3), img[-8:].reshape(-1, 3)
    assert (top[:, 2] > top[:, 0] + 30).all()  # blue sky
    assert abs(bottom.mean(0)[2] - bottom.mean(0)[0]) < 20  # grey asphalt under the camera


def test_night_is_dark_and_morning_bright(sensors):
    states = [(0, 110, 0), (-5, 190, 10)]
    day, night = obs(sensors["morning"], *states), obs(sensors["night"], *states)
    assert luminance(day).mean() > 100
    assert luminance(night).mean() < 35
    assert luminance(day).mean() > 4 * luminance(night).mean()


def test_night_edge_lights_visible(sensors):
    cfg = sensors["night"].config
    rw = cfg.runway
    img = obs(sensors["night"], (0, 110, 0))[0]
    lum = luminance(img)
    # edge lights 30-120 m ahead on both sides: the 3x3 window around each projected light is bright
    y = rw.width / 2 + rw.line_width / 2 + rw.edge_light_offset
    xs = [x for x in np.arange(rw.start_py, rw.end_py, rw.edge_light_spacing) if 140 <= x <= 230]
    pts = [(side * y, x, 0.25 + rw.edge_light_size / 2) for x in xs for side in (-1, 1)]
    u, v, depth = geometry.project(cfg.camera, 0.0, 110.0, 0.0, np.array(pts))
    seen = 0
    for uu, vv in zip(u[0], v[0]):
        if 1 <= uu < img.shape[1] - 1 and 1 <= vv < img.shape[0] - 1:
            window = lum[int(vv) - 1 : int(vv) + 2, int(uu) - 1 : int(uu) + 2]
            assert window.max() > 150, (uu, vv, window.max())
            seen += 1
    assert seen >= 4
    # and they are the brightest things in the dark: few pixels that bright overall
    assert (lum > 150).mean() < 0.02


def test_lighting_changes_with_time_of_day():
    from visreach.plugins.sensors.sapien_runway.lighting import lighting_for

    noon, morning, dusk, night = (lighting_for(t) for t in (12.0, 9.0, 18.4, 21.0))
    assert noon.sun_elevation_deg > morning.sun_elevation_deg > 20 > dusk.sun_elevation_deg > -5
    assert night.sun_elevation_deg < -15 and max(night.sun_color) == 0 and night.darkness == 1
    assert sum(morning.ambient) > 10 * sum(night.ambient)
    assert dusk.sun_color[0] / dusk.sun_color[2] > morning.sun_color[0] / morning.sun_color[2]  # warmer
    assert morning.sun_direction[2] < 0  # light travels down
    assert morning.edge_light_emission == (0.0, 0.0, 0.0) and max(night.edge_light_emission) > 1


def _marking_mask(cfg, state, marking):
    """Pixels covered by the projected marking (its centre line, sampled densely)."""
    t = np.linspace(0, 1, 200)
    pts = np.stack(
        [
            marking.px_start + t * (marking.px_end - marking.px_start),
            marking.py_start + t * (marking.py_end - marking.py_start),
            np.full_like(t, 0.03),
        ],
        axis=1,
    )
    u, v, depth = geometry.project(cfg.camera, *state, pts)
    mask = np.zeros((cfg.camera.height, cfg.camera.width), bool)
    ok = (depth[0] > 0) & (u[0] >= 0) & (u[0] < cfg.camera.width) & (v[0] >= 0) & (v[0] < cfg.camera.height)
    mask[v[0][ok].astype(int), u[0][ok].astype(int)] = True
    return mask


def test_marking_visible_where_placed(sensors):
    marked, unmarked = sensors["marked"], sensors["unmarked"]
    m = marked.config.runway.markings[0]
    near = (0.0, 285.0, 0.0)  # 15-55 m before the line's end: it lies ahead, right of the centreline
    far = (0.0, 600.0, 0.0)  # nothing but the usual lines around
    mask = _marking_mask(marked.config, (near[0], near[1], 0.0), m)
    assert mask.sum() > 20
    # it is placed to the right of the centreline, so it shows right of the centreline's pixels
    a_near, a_far = obs(marked, near, far)
    b_near = obs(unmarked, near)[0]
    diff = np.abs(a_near.astype(int) - b_near.astype(int)).sum(-1)
    assert diff[mask].mean() > 60  # the line is there...
    assert diff[~mask].mean() < 3  # ...and nowhere else
    assert (diff > 30).sum() < 6 * mask.sum()
    # yellow where it was painted
    px = a_near[mask].astype(int)
    assert (px[:, 0] - px[:, 2]).mean() > 40
    # far from it, the same pixels are just asphalt
    assert np.abs(a_near.astype(int) - a_far.astype(int)).sum(-1)[mask].mean() > 60
    # and the scene without markings is the same at the far state
    assert np.array_equal(a_far, obs(unmarked, far)[0])


def _centreline_columns(img, cfg, state, distances=(25.0, 40.0, 60.0)):
    """For the image rows showing the centreline at these distances ahead: (column where the documented
    geometry puts the centreline, centroid of the bright line pixels seen near it in that row)."""
    px, py, th = state
    out = []
    lum = luminance(img)
    for d in distances:
        u, v, _ = geometry.project(cfg.camera, px, py, th, np.array([(0.0, py + d, 0.0), (0.0, py + d + 0.5, 0.0)]))
        (u0, u1), (v0, v1) = u[0], v[0]
        row = int(v0)
        u_row = u0 + (u1 - u0) / (v1 - v0) * (row + 0.5 - v0)  # predicted column at the row's centre
        assert 0 <= row < img.shape[0] and 10 <= u_row < img.shape[1] - 10
        lo = int(u_row) - 8
        seg = lum[row, lo : lo + 17]
        w = np.clip(seg - np.median(seg) - 20, 0, None)
        assert w.sum() > 0, "no bright line near the predicted column"
        out.append((u_row, lo + 0.5 + float((w * np.arange(len(seg))).sum() / w.sum())))
    return out


@pytest.mark.parametrize("theta", [0.0, 8.0])
def test_moving_right_shifts_the_centreline_left(sensors, theta):
    s = sensors["plain"]
    left, right = obs(s, (-2.0, 150.0, theta), (2.0, 150.0, theta))
    th = math.radians(theta)
    cols_left = _centreline_columns(left, s.config, (-2.0, 150.0, th))
    cols_right = _centreline_columns(right, s.config, (2.0, 150.0, th))
    for (u_pred, u_seen) in cols_left + cols_right:
        assert abs(u_seen - u_pred) <= 1.5  # the renderer agrees with the documented geometry
    for (_, a), (_, b) in zip(cols_left, cols_right):
        assert b < a - 5  # aircraft further right (+px): the centreline moves left in the image


def test_heading_turns_the_view(sensors):
    s = sensors["plain"]
    straight, right, left = obs(s, (0, 150, 0), (0, 150, 10), (0, 150, -10))
    assert np.abs(straight.astype(int) - right.astype(int)).mean() > 5
    # nose right (+theta): the far end of the runway (the vanishing point) moves left in the image
    far = np.array([(0.0, 150.0 + 1000.0, 0.0)])
    u = [geometry.project(s.config.camera, 0, 150, math.radians(t), far)[0][0, 0] for t in (0, 10, -10)]
    assert u[1] < u[0] - 20 < u[2] - 40
    for img, t in ((straight, 0.0), (right, 10.0), (left, -10.0)):
        for u_pred, u_seen in _centreline_columns(img, s.config, (0.0, 150.0, math.radians(t))):
            assert abs(u_seen - u_pred) <= 1.5


def test_columns_by_name_and_heading_unit(sensors):
    ref = obs(sensors["morning"], (3.0, 140.0, -12.0))[0]
    permuted = make(depends_on=("theta", "py", "px"))
    renamed = make(depends_on=("e", "d", "h"), pose={"x": "e", "y": "d", "heading": "h"})
    radians = make(heading_unit="rad")
    try:
        assert np.array_equal(obs(permuted, (-12.0, 140.0, 3.0))[0], ref)
        assert np.array_equal(obs(renamed, (3.0, 140.0, -12.0))[0], ref)
        assert np.array_equal(obs(radians, (3.0, 140.0, math.radians(-12.0)))[0], ref)
    finally:
        for s in (permuted, renamed, radians):
            s.close()


def test_observe_after_close():
    s = make(camera={"width": 32, "height": 16})
    assert obs(s, (0, 100, 0)).shape == (1, 16, 32, 3)
    s.close()
    s.close()
    with pytest.raises(RuntimeError, match="close"):
        obs(s, (0, 100, 0))


# --- no Vulkan device ----------------------------------------------------------------------------


def test_no_vulkan_device_is_a_user_error():
    script = textwrap.dedent(
        """
        from pathlib import Path
        from visreach.core.contracts import System
        from visreach.core.errors import UserError
        from visreach.plugins.sensors.sapien_runway import RunwaySensor
        system = System(states=("px", "py", "theta"), controls=("phi",), parameters={}, dynamics={},
                        spec_dir=Path("."), depends_on=("px", "py", "theta"))
        try:
            RunwaySensor(RunwaySensor.Config(), system)
        except UserError as e:
            print("USERERROR:", e)
        else:
            print("NO ERROR")
        """
    )
    env = dict(os.environ, VK_ICD_FILENAMES="/nonexistent/icd.json", VK_DRIVER_FILES="/nonexistent/icd.json")
    r = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert "USERERROR:" in r.stdout, (r.stdout, r.stderr)
    assert "apt-get install -t bookworm-backports mesa-vulkan-drivers" in r.stdout
    assert "Vulkan" in r.stdout
    assert "Traceback" not in r.stderr and "Traceback" not in r.stdout


def test_no_device_errors_are_recognised():
    from visreach.plugins.sensors.sapien_common import is_no_device as _is_no_device

    assert _is_no_device(RuntimeError("failed to find a rendering device"))
    assert _is_no_device(RuntimeError("vk::Instance::vkCreateInstance: ErrorIncompatibleDriver"))
    assert not _is_no_device(RuntimeError("Shader directory must contain gbuffer.vert"))


def test_refuses_a_renderer_inherited_through_fork(sensors, monkeypatch):
    from visreach.plugins.sensors.sapien_runway import scene

    assert scene._RENDERER is not None  # the fixture's sensors started it in this process
    monkeypatch.setattr(scene, "_RENDERER_PID", -1)  # as if this process were a forked child
    with pytest.raises(RuntimeError, match="spawn"):
        make()

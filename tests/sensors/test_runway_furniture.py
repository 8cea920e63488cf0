"""The runway's furniture with the real renderer: every face of a box faces outwards, and each kind of
ground element of the default airport shows in the image where the config places it."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from matplotlib.path import Path as Polygon

from visreach.core.contracts import System
from visreach.plugins.sensors.sapien_runway import RunwaySensor, geometry
from visreach.plugins.sensors.sapien_runway.config import KIND_COLORS, MarkingConfig, RunwaySensorConfig
from visreach.plugins.sensors.sapien_runway.furniture import AIRPORT_MARKINGS

ROOT = Path(__file__).resolve().parents[2]


def _sensor(**config) -> RunwaySensor:
    system = System(states=("px", "py", "theta"), controls=("phi",), parameters={"v": 5.0, "L": 5.0},
                    dynamics={}, spec_dir=ROOT, depends_on=("px", "py", "theta"))
    return RunwaySensor(RunwaySensorConfig.model_validate(config), system)


# --- box faces -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def box_scene():
    import sapien

    from visreach.plugins.sensors.sapien_runway import scene as S

    S._keep_renderer_alive()
    sc = sapien.Scene()
    sc.set_ambient_light([1, 1, 1])
    cam = sapien.render.RenderCameraComponent(32, 32, S.SHADER)
    cam.set_perspective_parameters(0.05, 100, 16, 16, 16, 16, 0)
    holder = sapien.Entity()
    holder.add_component(cam)
    sc.add_entity(holder)
    yield sc, cam, holder, S
    holder.remove_component(cam)


def _look(sc, cam, holder, eye, target) -> float:
    import sapien

    d = np.asarray(target, float) - np.asarray(eye, float)
    holder.set_pose(sapien.Pose(list(map(float, eye)), list(sapien.math.shortest_rotation([1, 0, 0], d.tolist()))))
    sc.update_render()
    cam.take_picture()
    return float(cam.get_picture("Color")[14:18, 14:18, 3].mean())  # coverage at the image centre


@pytest.mark.parametrize("yaw", [0.0, 0.7])
def test_every_box_face_faces_outwards(box_scene, yaw):
    """Each face alone is seen from outside the box and culled from inside it: its winding and its
    normal both point out (a face wound inwards would vanish from outside)."""
    import sapien

    sc, cam, holder, S = box_scene
    c, s = math.cos(yaw), math.sin(yaw)
    for k, (name, (normal, _)) in enumerate(S._FACES.items()):
        center = np.array([20.0 * k, 50.0 + 10 * yaw, 0.0])
        half = np.array([1.0, 1.5, 0.7])
        body = sapien.render.RenderBodyComponent()
        body.attach(S._boxes([(tuple(center), tuple(half), yaw)], S._material((1, 1, 1), emission=(1, 1, 1)),
                             faces=(name,)))
        entity = sapien.Entity()
        entity.add_component(body)
        sc.add_entity(entity)
        n = np.array(normal, float)
        n = np.array([c * n[0] - s * n[1], s * n[0] + c * n[1], n[2]])  # the box's yaw turns its normals
        face_center = center + n * half[np.argmax(np.abs(normal))]
        outside = _look(sc, cam, holder, face_center + 4.0 * n, face_center)
        inside = _look(sc, cam, holder, face_center - 0.3 * n, face_center)
        sc.remove_entity(entity)
        assert outside == 1.0, f"face {name} is not seen from outside (yaw {yaw})"
        assert inside == 0.0, f"face {name} is seen from inside the box: it is wound inwards (yaw {yaw})"


# --- each kind of ground element, where it is placed ------------------------------------------------

# per kind: the default element to look at (index into AIRPORT_MARKINGS) and a state it is seen from
KIND_VIEWS = {}
for _i, _m in enumerate(AIRPORT_MARKINGS):
    if _m["py_end"] - _m["py_start"] > 5:  # long enough to cover many pixels from a few tens of metres
        KIND_VIEWS.setdefault(_m["kind"], _i)
VIEW_FROM = {  # 12-40 m before the element's start, looking along the runway from near the element's side
    "threshold": (-2.0, -62.0, 0.0),
    "designation": (-6.0, 2.0, 0.0),
    "side-stripe": (-3.0, 92.0, 0.0),
    "lead-in": (-4.0, 112.0, 0.0),
    "pavement": (4.0, 160.0, 15.0),
    "skid-mark": (-4.0, 102.0, 0.0),
}


def test_default_runway_holds_every_kind():
    kinds = {m.kind for m in RunwaySensorConfig().runway.markings}
    assert kinds == set(KIND_COLORS) - {"line", "cover"}
    assert all(m["note"] for m in AIRPORT_MARKINGS)  # every element says what it is
    side = [m for m in RunwaySensorConfig().runway.markings if m.kind == "side-stripe" and m.py_start <= 110 <= m.py_end + 5]
    assert side, "the touchdown-zone side stripes of finding 2 sit near py = 110 m"


def _footprint(cam, state, m: MarkingConfig, grow: float = 0.0) -> np.ndarray:
    """Pixels inside the projected rectangles of the element (each copy), grown by `grow` metres."""
    H, W = cam.height, cam.width
    uu, vv = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    pix = np.stack([uu.ravel(), vv.ravel()], 1)
    mask = np.zeros(H * W, bool)
    d = np.array([m.px_end - m.px_start, m.py_end - m.py_start])
    d /= np.linalg.norm(d)
    n = np.array([d[1], -d[0]])
    hw = m.width / 2 + grow
    for k in range(m.count):
        a = np.array([m.px_start + k * m.spacing, m.py_start]) - grow * d
        b = np.array([m.px_end + k * m.spacing, m.py_end]) + grow * d
        corners = np.array([a + hw * n, b + hw * n, b - hw * n, a - hw * n])
        pts = np.concatenate([corners, np.full((4, 1), 0.03)], 1)
        u, v, depth = geometry.project(cam, state[0], state[1], math.radians(state[2]), pts)
        assert (depth > 0).all(), "the test's view must have the element in front of the camera"
        mask |= Polygon(np.stack([u[0], v[0]], 1)).contains_points(pix)
    return mask.reshape(H, W)


def _dilate(mask: np.ndarray, pixels: int) -> np.ndarray:
    out = mask.copy()
    for _ in range(pixels):
        grown = out.copy()
        grown[1:] |= out[:-1]
        grown[:-1] |= out[1:]
        grown[:, 1:] |= out[:, :-1]
        grown[:, :-1] |= out[:, 1:]
        out = grown
    return out


@pytest.fixture(scope="module")
def bare():
    s = _sensor(runway={"markings": []})
    yield s
    s.close()


@pytest.mark.parametrize("kind", sorted(VIEW_FROM))
def test_each_kind_is_visible_where_placed(bare, kind):
    element = MarkingConfig(**AIRPORT_MARKINGS[KIND_VIEWS[kind]])
    only = _sensor(runway={"markings": [element.model_dump()]})
    state = np.array([VIEW_FROM[kind]], float)
    try:
        with_it, without = only.observe(state)[0].astype(int), bare.observe(state)[0].astype(int)
    finally:
        only.close()
    diff = np.abs(with_it - without).sum(-1)
    inside = _footprint(bare.config.camera, VIEW_FROM[kind], element)
    near = _dilate(_footprint(bare.config.camera, VIEW_FROM[kind], element, grow=0.3), 2)
    assert inside.sum() > 40, f"{kind}: the element covers too little of the test's view"
    changed = diff > 6
    assert changed[inside].mean() > 0.8, f"{kind}: not visible where it is placed"
    assert not changed[~near].any(), f"{kind}: the image changed away from where the element is"
    # the colour is the kind's: paint brighter than asphalt, rubber darker, yellow lead-in lines yellow
    if kind in ("threshold", "designation", "side-stripe"):
        assert (with_it[inside].mean(0) - without[inside].mean(0)).min() > 60
    elif kind == "skid-mark":
        assert (with_it[inside].mean(0) - without[inside].mean(0)).max() < -15
    elif kind == "lead-in":
        rgb = with_it[inside].mean(0)
        assert rgb[0] - rgb[2] > 40


def test_a_cover_hides_a_side_stripe(bare):
    """The ablation of finding 2: a pavement-coloured cover over the touchdown-zone bars leaves the
    asphalt's look where they were."""
    stripe = MarkingConfig(**AIRPORT_MARKINGS[KIND_VIEWS["side-stripe"]])
    cover = stripe.model_copy(update={"kind": "cover", "width": stripe.width + 0.6, "py_start": stripe.py_start - 0.3,
                                      "py_end": stripe.py_end + 0.3})
    state = np.array([VIEW_FROM["side-stripe"]], float)
    painted = _sensor(runway={"markings": [stripe.model_dump()]})
    covered = _sensor(runway={"markings": [stripe.model_dump()], "extra": [cover.model_dump()]})
    try:
        a, b, c = (s.observe(state)[0].astype(int) for s in (painted, covered, bare))
    finally:
        painted.close()
        covered.close()
    inside = _footprint(bare.config.camera, VIEW_FROM["side-stripe"], stripe)
    assert np.abs(a - c).sum(-1)[inside].mean() > 150  # the bars are bright paint...
    assert np.abs(b - c).sum(-1)[inside].mean() < 25  # ...and under the cover, asphalt again
    assert abs(b[inside].mean() - c[inside].mean()) < 6

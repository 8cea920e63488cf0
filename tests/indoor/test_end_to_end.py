"""A small reach-avoid (BRAT) run with the real renderer and the shipped network."""

from __future__ import annotations

import numpy as np
import yaml

from visreach.core.engine import verify
from visreach.core.loader import load_spec
from visreach.core.registry import build_registry
from visreach.plugins.policies.waypoint_nav import WaypointNavPolicy
from visreach.plugins.sensors.sapien_indoor import IndoorSensor

from indoor_helpers import SPECS, WEIGHTS


def registry():
    reg = build_registry(entry_points=False)
    names = {kind: reg.names(kind) for kind in ("sensors", "policies")}
    if "sapien-indoor" not in names["sensors"]:
        reg.add("sensors", IndoorSensor, "test", "0")
    if "waypoint-nav" not in names["policies"]:
        reg.add("policies", WaypointNavPolicy, "test", "0")
    return reg


def small_spec(tmp_path, layout, obstacles=None):
    """The shipped spec on an 11 x 11 x 5 x 3 x 3 grid over 3 m x 3 m around the goal."""
    spec = yaml.safe_load((SPECS / "waypoint-nav.yaml").read_text())
    spec["name"] = "waypoint-nav-small"
    spec.pop("variants", None)  # the camera system alone; the ideal reference has its own test
    st = spec["system"]["states"]
    st["x"].update(range=[9.5, 12.5], points=11)
    st["y"].update(range=[8.0, 11.0], points=11)
    st["theta"]["points"] = 5
    st["v"]["points"] = 3
    st["omega"]["points"] = 3
    spec["analysis"]["horizon"] = 6.0
    spec["sensor"]["config"]["layout"] = str(SPECS / "layouts" / "office.yaml")
    spec["policy"]["config"]["weights"] = str(WEIGHTS)
    spec["obstacles"] = obstacles if obstacles is not None else {
        "layout": str(SPECS / "layouts" / "office.yaml"), "states": ["x", "y"], "inflate": 0.18}
    spec["report"]["slices"] = [{"axes": ["x", "y"], "at": {"theta": 0.0, "v": 0.3, "omega": 0.0}}]
    spec["report"].pop("explain", None)  # verify's explanations have tests of their own (tests/explain)
    spec["report"].pop("hypotheses", None)  # so do the hypotheses; the shipped boxes lie outside this grid
    path = tmp_path / "small.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


def test_small_brat_with_the_real_sensor_and_network(tmp_path, layout, sensor):
    # `sensor` keeps a scene alive, so the engine's own sensor reuses the compiled shaders
    loaded = load_spec(small_spec(tmp_path, layout), registry=registry())
    (result,) = verify(loaded, tmp_path / "run", workers=1, log=lambda m: None)
    grid = result.variant.grid
    assert grid.shape == (11, 11, 5, 3, 3)
    X = np.meshgrid(*[a.nodes for a in grid.axes], indexing="ij")
    x, y = X[0], X[1]
    sd = layout.signed_distance(np.stack([x.ravel(), y.ravel()], 1)).reshape(grid.shape)
    failing = result.failing
    in_goal = (x - 11.0) ** 2 + (y - 9.5) ** 2 <= 0.3 ** 2
    assert in_goal.any() and not failing[in_goal].any()  # the goal is reached at once
    assert (sd <= 0.18).any() and failing[sd <= 0.18].all()  # in an (inflated) obstacle is failure
    free = sd > 0.18
    assert 0.02 < failing[free].mean() < 0.98  # some starts reach the goal, some do not
    controls = result.sampled["controls"]
    assert np.isfinite(controls).all()
    assert np.abs(controls[..., 0]).max() <= 1.0 + 1e-9 and np.abs(controls[..., 1]).max() <= 2.0 + 1e-9
    # the obstacle level function is the layout's signed distance less the robot's radius
    np.testing.assert_allclose(result.obstacle, sd - 0.18, atol=1e-12)
    # the field sees the network's waypoint, which depends only on the pose, v and omega
    assert "diagnostics/wp_x" in result.sampled
    assert np.isfinite(result.sampled["diagnostics/wp_x"]).all()


def test_the_shipped_spec_validates(layout):
    loaded = load_spec(SPECS / "waypoint-nav.yaml", registry=registry())
    assert loaded.base.grid.shape == (51, 51, 11, 11, 11)  # the paper's grid
    assert loaded.base.system.depends_on == ("x", "y", "theta")


def test_the_ideal_reference_runs_end_to_end(tmp_path, layout):
    spec = yaml.safe_load(small_spec(tmp_path, layout).read_text())
    shipped = yaml.safe_load((SPECS / "waypoint-nav.yaml").read_text())["variants"]
    shipped["ideal"]["policy"]["config"]["layout"] = str(SPECS / "layouts" / "office.yaml")
    spec["variants"] = shipped
    path = tmp_path / "with-ideal.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    (result,) = verify(load_spec(path), tmp_path / "run", workers=1, variants=["ideal"], log=lambda m: None)
    X = np.meshgrid(*[a.nodes for a in result.variant.grid.axes], indexing="ij")
    in_goal = (X[0] - 11.0) ** 2 + (X[1] - 9.5) ** 2 <= 0.3 ** 2
    sd = layout.signed_distance(np.stack([X[0].ravel(), X[1].ravel()], 1)).reshape(in_goal.shape)
    assert not result.failing[in_goal].any() and result.failing[sd <= 0.18].all()
    assert 0.02 < result.failing[sd > 0.18].mean() < 0.98
    assert "diagnostics/wp_x" in result.sampled

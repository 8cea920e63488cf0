"""What the report needs of a plugin is declared in its contract, never guessed from names:
`Sensor.pose_states(config)` and `Policy.state_estimates(config)`, on the shipped specs' plugins
and on a plugin of one's own."""

from __future__ import annotations

from pathlib import Path

import pytest

from visreach.analysis.trajectories import topdown_axes
from visreach.core.contracts import Policy, Sensor
from visreach.core.errors import SpecError
from visreach.core.loader import load_spec, load_spec_text
from visreach.core.registry import build_registry

SPECS = Path(__file__).resolve().parents[2] / "specs"


@pytest.mark.parametrize("spec, variant, pose, estimates", [
    ("taxinet.yaml", "nominal", ("px", "py", "theta"), {"cte": "px", "he": "theta"}),
    ("waypoint-nav.yaml", "nominal", ("x", "y", "theta"), {}),
    ("waypoint-nav.yaml", "ideal", (), {}),
])
def test_the_shipped_plugins_declare_their_pose_and_estimates(spec, variant, pose, estimates):
    v = load_spec(SPECS / spec).variants[variant]
    sensor, policy = v.sensor, v.policy
    assert sensor.registration.cls.pose_states(sensor.config) == pose
    assert set(pose) <= set(v.system.depends_on)
    declared = policy.registration.cls.state_estimates(policy.config)
    assert declared == estimates
    assert set(declared) <= set(policy.registration.cls.diagnostics_for(policy.config))
    assert set(declared.values()) <= set(v.system.states)
    if pose:
        assert topdown_axes(v, v.grid) == pose[:2]


def test_the_defaults_declare_nothing():
    assert Sensor.pose_states(None) == () and Policy.state_estimates(None) == {}


class Overhead(Sensor):
    """A sensor whose pose is (b, a): the report must use it, not the first two states of a unit."""

    name = "test-overhead"

    @classmethod
    def pose_states(cls, config):
        return ("b", "a", "c")

    def observe(self, states):
        return states


SPEC = """\
visreach: 1
name: conv
system:
  states:
    c: {range: [-1, 1], points: 5, unit: m}
    a: {range: [-1, 1], points: 5, unit: m}
    b: {range: [-1, 1], points: 5, unit: m}
  controls: {u: {}}
  dynamics: {c: u, a: 0, b: 0}
sensor: {type: SENSOR}
policy: {type: state-feedback, config: {law: {u: "-c"}}}
failure: abs(c) >= 0.9
analysis: {type: brt, horizon: 1.0}
"""


def test_the_trajectory_plane_is_the_sensor_s_declared_pose(tmp_path):
    registry = build_registry(entry_points=False)
    registry.add("sensors", Overhead, "test", "0")
    own = load_spec_text(SPEC.replace("SENSOR", "test-overhead"), tmp_path, registry=registry).base
    assert topdown_axes(own, own.grid) == ("b", "a")
    plain = load_spec_text(SPEC.replace("SENSOR", "state"), tmp_path, registry=registry).base
    assert topdown_axes(plain, plain.grid) == ("c", "a")  # no pose: the first two states of one unit


@pytest.mark.parametrize("override, place, word", [
    ("sensor.depends_on=[px, py]", "sensor.depends_on", "theta"),
    ("sensor.config.pose.heading=psi", "sensor.depends_on", "psi"),
])
def test_validate_catches_bad_pose_columns_of_sapien_runway(override, place, word):
    with pytest.raises(SpecError) as info:
        load_spec(SPECS / "taxinet.yaml", [override])
    issues = {i.path: i.message for i in info.value.issues}
    assert place in issues and word in issues[place] and "sapien-runway" in issues[place]


def test_torch_estimator_states_its_estimates_and_checks_them(tmp_path):
    from visreach.plugins.policies.estimator import TorchEstimatorPolicy

    cfg = TorchEstimatorPolicy.Config.model_validate(
        {"model": "m.pt", "estimates": ["cte", "he"], "law": {"phi": "cte"}, "state_estimates": {"cte": "px"}})
    assert TorchEstimatorPolicy.state_estimates(cfg) == {"cte": "px"}
    for bad, place in (({"nope": "px"}, "policy.config.state_estimates"), ({"cte": "q"}, "policy.config.state_estimates.cte")):
        override = [f"policy={{type: torch-estimator, config: {{model: models/none.pt, estimates: [cte, he], "
                    f"law: {{phi: cte}}, state_estimates: {bad}}}}}".replace("'", "")]
        with pytest.raises(SpecError) as info:
            load_spec(SPECS / "taxinet.yaml", override)
        assert place in {i.path for i in info.value.issues}, info.value.issues

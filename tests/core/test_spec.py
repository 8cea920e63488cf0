"""Spec validation: good specs load, bad ones report every problem with its path and line."""

from pathlib import Path

import pytest

from visreach.core.errors import SpecError, UserError
from visreach.core.loader import load_spec, merge

SPECS = Path(__file__).resolve().parents[2] / "specs"

GOOD = """\
visreach: 1
name: toy
system:
  states:
    x: {range: [-1, 1], points: 21}
    a: {range: [-3.14159, 3.14159], points: 16, periodic: true, unit: rad}
  controls: {u: {}}
  parameters: {k: 2.0}
  dynamics:
    x: u
    a: 1
policy: {type: state-feedback, config: {law: {u: "-k * x"}}}
failure: abs(x) >= 0.9
analysis: {type: brt, horizon: 1.0}
variants:
  weak: {policy: {config: {law: {u: "-0.1 * x"}}}}
  nudged: {system: {parameters: {k: 3.0}}}
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "spec.yaml"
    path.write_text(text)
    return path


def errors(tmp_path, text, overrides=()):
    with pytest.raises(SpecError) as info:
        load_spec(write(tmp_path, text), overrides)
    return info.value.issues


def test_good_spec_and_its_variants(tmp_path):
    loaded = load_spec(write(tmp_path, GOOD))
    assert list(loaded.variants) == ["nominal", "weak", "nudged"]
    base = loaded.base
    assert base.grid.shape == (21, 16)
    assert base.grid.axis("a").periodic
    assert base.system.depends_on == ("x", "a")
    assert loaded.variants["weak"].policy.config.law == {"u": "-0.1 * x"}
    assert loaded.variants["nudged"].system.parameters == {"k": 3.0}
    assert base.solver.name == "levelset"
    assert loaded.spec_dir == tmp_path.resolve() == base.system.spec_dir


def test_shipped_specs_are_valid():
    for path in sorted(SPECS.glob("*.yaml")):
        load_spec(path)


def test_every_problem_is_reported_at_once_with_lines(tmp_path):
    text = """\
visreach: 1
name: bad name
system:
  states:
    x: {range: [1, -1], points: 1}
    y: {range: [0, 1], points: 10, colour: red}
  controls: {u: {}}
  dynamics:
    x: u
    z: 1
sensor: {type: camera-that-does-not-exist}
policy: {type: state-feedback, config: {law: {u: "-x"}, gain: 3}}
failure: x >= 1
analysis: {type: brt, horizon: .inf}
"""
    issues = errors(tmp_path, text)
    by_path = {i.path: i for i in issues}
    assert by_path["name"].line == 2
    assert by_path["system.states.x.range"].line == 5
    assert by_path["system.states.x.points"].line == 5
    assert by_path["system.states.y.colour"].line == 6 and "unknown key" in by_path["system.states.y.colour"].message
    assert by_path["analysis.horizon"].line == 14 and "finite" in by_path["analysis.horizon"].message
    assert "no dynamics for state 'y'" in by_path["system.dynamics"].message
    assert by_path["system.dynamics.z"].line == 10
    assert "camera-that-does-not-exist" in by_path["sensor.type"].message and "state" in by_path["sensor.type"].message
    assert by_path["policy.config.gain"].line == 12
    assert all(i.file == tmp_path / "spec.yaml" for i in issues)
    rendered = str(SpecError(issues))
    assert f"{tmp_path / 'spec.yaml'}:5: system.states.x.range" in rendered


def test_version_key_is_checked_first(tmp_path):
    issues = errors(tmp_path, "name: x\nsystem: 3\n")
    assert len(issues) == 1 and "visreach: 1" in issues[0].message
    issues = errors(tmp_path, "visreach: 2\nname: x\nsystem: 3\n")
    assert len(issues) == 1 and issues[0].path == "visreach" and issues[0].value == 2


def test_yaml_syntax_error_names_the_line(tmp_path):
    issues = errors(tmp_path, "visreach: 1\nname: x\nsystem: [\n  a: 1\n")
    assert issues[0].line is not None and "YAML" in issues[0].message


def test_duplicate_keys_are_refused(tmp_path):
    issues = errors(tmp_path, GOOD.replace("failure: abs(x) >= 0.9\n", "failure: abs(x) >= 0.9\nfailure: x > 0\n"))
    assert any("twice" in i.message and i.path == "failure" for i in issues)


def test_expression_errors_point_at_their_key(tmp_path):
    text = GOOD.replace("x: u\n", "x: __import__('os').system('true')\n").replace(
        'u: "-k * x"', 'u: "-k * x.real"').replace("abs(x) >= 0.9", "x + 1")
    issues = {i.path: i for i in errors(tmp_path, text)}
    assert "__import__" in issues["system.dynamics.x"].message and issues["system.dynamics.x"].line == 10
    assert "attribute access" in issues["policy.config.law.u"].message
    assert "must be a condition" in issues["failure"].message


def test_law_must_cover_the_controls(tmp_path):
    issues = errors(tmp_path, GOOD.replace('law: {u: "-k * x"}', 'law: {w: "-k * x"}'))
    (issue,) = [i for i in issues if i.path.startswith("policy")]
    assert "no law for control(s) u" in issue.message and "w is not a control" in issue.message


def test_variant_errors_point_into_the_variant(tmp_path):
    text = GOOD.replace('weak: {policy: {config: {law: {u: "-0.1 * x"}}}}', 'weak: {analysis: {horizon: -1}}')
    (issue,) = errors(tmp_path, text)
    assert issue.path == "variants.weak.analysis.horizon" and issue.line == 16


def test_overrides_from_the_command_line(tmp_path):
    path = write(tmp_path, GOOD)
    loaded = load_spec(path, ["system.states.x.points=5", "analysis.horizon=2.5", "variants.weak.policy.config.law.u=-x"])
    assert loaded.base.grid.shape == (5, 16)
    assert loaded.base.spec.analysis.horizon == 2.5
    assert loaded.variants["weak"].policy.config.law == {"u": "-x"}
    with pytest.raises(SpecError) as info:
        load_spec(path, ["system.states.x.points=-3"])
    assert "--set" in str(info.value) and "system.states.x.points" in str(info.value)
    with pytest.raises(UserError, match="KEY=VALUE"):
        load_spec(path, ["system.states.x.points"])


def test_sets_must_match_the_analysis(tmp_path):
    issues = errors(tmp_path, GOOD.replace("failure: abs(x) >= 0.9\n", ""))
    assert any(i.path == "failure" and "needs a failure set" in i.message for i in issues)
    issues = errors(tmp_path, GOOD.replace("type: brt", "type: brat"))
    assert any(i.path == "goal" for i in issues)


def test_names_must_not_clash(tmp_path):
    text = GOOD.replace("parameters: {k: 2.0}", "parameters: {k: 2.0, x: 1.0, sin: 2.0}")
    paths = {i.path: i.message for i in errors(tmp_path, text)}
    assert "already declared" in paths["system.parameters.x"]
    assert "built-in function" in paths["system.parameters.sin"]


def test_slices_are_checked(tmp_path):
    text = GOOD + "report:\n  slices:\n    - {axes: [x, q], at: {a: 9}}\n"
    paths = {i.path: i.message for i in errors(tmp_path, text)}
    assert "'q' is not a state" in paths["report.slices[0].axes[1]"]
    assert "outside the grid's range" in paths["report.slices[0].at.a"]


def test_grid_too_large_for_memory(tmp_path):
    text = GOOD.replace("points: 21", "points: 90000").replace("points: 16", "points: 90000")
    (issue,) = errors(tmp_path, text)
    assert issue.path == "system.states" and "GiB" in issue.message


def test_merge_replaces_the_config_of_a_changed_plugin():
    base = {"sensor": {"type": "a", "config": {"x": 1}}, "k": {"p": 1, "q": 2}}
    assert merge(base, {"sensor": {"type": "b"}})["sensor"] == {"type": "b"}
    assert merge(base, {"sensor": {"config": {"y": 2}}})["sensor"] == {"type": "a", "config": {"x": 1, "y": 2}}
    assert merge(base, {"k": {"q": 3}})["k"] == {"p": 1, "q": 3}


def test_the_reference_variant(tmp_path):
    loaded = load_spec(write(tmp_path, GOOD))
    assert loaded.reference is None and "report.reference" in loaded.reference_note
    named = load_spec(write(tmp_path, GOOD + "report: {reference: weak}\n"))
    assert named.reference == "weak" and named.reference_note is None
    ideal = load_spec(write(tmp_path, GOOD.replace("  weak:", "  ideal:")))
    assert ideal.reference == "ideal"
    (issue,) = errors(tmp_path, GOOD + "report: {reference: idael}\n")
    assert issue.path == "report.reference" and "no variant named 'idael'" in issue.message and issue.line == 18


def test_a_variant_can_change_the_analysis_type(tmp_path):
    """A brat variant of a brt spec takes its own goal; the main spec's failure set is not carried over."""
    text = GOOD + '  reach: {analysis: {type: brat}, goal: "abs(x) <= 0.2"}\n'
    loaded = load_spec(write(tmp_path, text))
    reach = loaded.variants["reach"]
    assert reach.spec.analysis.type == "brat" and reach.spec.failure is None and reach.spec.goal == "abs(x) <= 0.2"
    assert loaded.base.spec.analysis.type == "brt" and loaded.base.spec.failure == "abs(x) >= 0.9"


def test_a_variant_that_cannot_merge_is_named(tmp_path):
    issues = errors(tmp_path, GOOD + "  reach: {analysis: {type: brat}}\n")
    (issue,) = [i for i in issues if i.path == "goal"]
    assert "needs a goal set" in issue.message and "in variant 'reach'" in issue.message


def test_depends_on_is_kept_when_a_variant_changes_the_sensor_type():
    merged = merge({"sensor": {"type": "camera", "depends_on": ["x"], "config": {"fov": 60}}},
                   {"sensor": {"type": "state"}})
    assert merged == {"sensor": {"type": "state", "depends_on": ["x"]}}
    own = merge({"sensor": {"type": "camera", "depends_on": ["x"]}}, {"sensor": {"type": "state", "depends_on": ["a"]}})
    assert own["sensor"]["depends_on"] == ["a"]

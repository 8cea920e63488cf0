"""Obstacle sets from set-source plugins: the built-in floor layout, the shorthand form, a
third-party map format registered through `register_set_sources`, and bad input with its place."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pydantic import BaseModel, ConfigDict, Field

from visreach.core.contracts import SetSource, SpecPath
from visreach.core.engine import level_functions
from visreach.core.errors import SpecError, UserError
from visreach.core.loader import load_spec
from visreach.worlds.layout import load_layout

from plugin_modules import registry_with

SPECS = Path(__file__).resolve().parents[2] / "specs"
OFFICE = SPECS / "layouts" / "office.yaml"

SPEC = """\
visreach: 1
name: floor
system:
  states:
    x: {{range: [6.0, 16.0], points: 21}}
    y: {{range: [4.5, 14.5], points: 17}}
  controls: {{ux: {{}}, uy: {{}}}}
  dynamics: {{x: ux, y: uy}}
policy: {{type: state-feedback, config: {{law: {{ux: "11 - x", uy: "9.5 - y"}}}}}}
goal: (x - 11)**2 + (y - 9.5)**2 <= 0.3**2
obstacles: {obstacles}
analysis: {{type: brat, horizon: 1.0}}
"""


def load(tmp_path, obstacles: str, registry=None):
    path = tmp_path / "spec.yaml"
    path.write_text(SPEC.format(obstacles=obstacles))
    return load_spec(path, registry=registry)


def issues(tmp_path, obstacles: str) -> dict[str, str]:
    with pytest.raises(SpecError) as info:
        load(tmp_path, obstacles)
    return {i.path: i.render() for i in info.value.issues}


def floor_distance(variant) -> np.ndarray:
    grid = variant.grid
    x, y = np.meshgrid(*[a.nodes for a in grid.axes], indexing="ij")
    return load_layout(OFFICE).signed_distance(np.stack([x.ravel(), y.ravel()], 1)).reshape(grid.shape)


@pytest.mark.parametrize("form", [
    "{{layout: {f}, states: [x, y], inflate: 0.18}}",  # the form from before set sources
    "{{type: layout, config: {{layout: {f}, states: [x, y], inflate: 0.18}}}}",
])
def test_a_layout_gives_its_signed_distance_less_the_inflation(tmp_path, form):
    variant = load(tmp_path, form.format(f=OFFICE)).base
    assert [c.name for c in variant.set_sources] == ["layout"]
    _, obstacle = level_functions(variant, variant.grid)
    sd = floor_distance(variant)
    np.testing.assert_allclose(obstacle, sd - 0.18, atol=1e-12)
    assert (obstacle <= 0).any() and (obstacle > 0).any()


def test_a_layout_and_a_condition_make_their_union(tmp_path):
    variant = load(tmp_path, f"[{{layout: {OFFICE}}}, 'x <= 7']").base
    _, obstacle = level_functions(variant, variant.grid)
    x = np.meshgrid(*[a.nodes for a in variant.grid.axes], indexing="ij")[0]
    np.testing.assert_allclose(obstacle, np.minimum(floor_distance(variant), x - 7), atol=1e-12)


def test_a_relative_layout_resolves_against_the_spec_folder(tmp_path):
    (tmp_path / "maps").mkdir()
    (tmp_path / "maps" / "office.yaml").write_text(OFFICE.read_text())
    variant = load(tmp_path, "{layout: maps/office.yaml}").base
    assert variant.set_sources[0].config.layout == tmp_path.resolve() / "maps" / "office.yaml"


def test_bad_layouts_are_user_errors_at_their_place(tmp_path):
    found = issues(tmp_path, "{layout: nowhere.yaml}")
    assert "spec.yaml:11: obstacles.layout: layout " in found["obstacles.layout"]
    assert "no such file" in found["obstacles.layout"]
    found = issues(tmp_path, f"{{layout: {OFFICE}, states: [x, z]}}")
    assert "'z' is not a state" in found["obstacles.states[1]"]
    (tmp_path / "bad.yaml").write_text("layout: 1\nbounds: [0, 0, 5]\n")
    found = issues(tmp_path, "[x <= 7, {type: layout, config: {layout: bad.yaml}}]")
    assert list(found) == ["obstacles[1].config.layout"]
    assert "bad.yaml" in found["obstacles[1].config.layout"] and "bounds" in found["obstacles[1].config.layout"]
    found = issues(tmp_path, "{type: layout, config: {layout: bad.yaml, inflate: -1}}")
    assert "obstacles.config.inflate" in found
    found = issues(tmp_path, "{type: no-such-source, config: {}}")
    assert "no set source plugin named 'no-such-source'" in found["obstacles.type"]


class Discs(SetSource):
    """A third party's map format: one disc a line, 'x y r', in a text file."""

    name = "discs"

    class Config(BaseModel):
        model_config = ConfigDict(extra="forbid")
        file: SpecPath = Field(description="the discs file")

    @classmethod
    def check(cls, config, system) -> None:
        if not config.file.is_file():
            raise UserError(f"file: no discs file at {config.file}")

    def __init__(self, config, system):
        super().__init__(config, system)
        self.discs = np.loadtxt(config.file, ndmin=2)

    closed = 0  # how many instances were closed (the engine must release what it created)

    def close(self):
        type(self).closed += 1

    def level(self, states):
        d = np.linalg.norm(states[:, None, :2] - self.discs[None, :, :2], axis=2) - self.discs[None, :, 2]
        return d.min(axis=1)


@pytest.fixture
def with_discs(monkeypatch):
    return registry_with(monkeypatch, "visreach_test_discs", set_sources=Discs)


def test_a_third_party_map_format_supplies_obstacles_the_same_way(tmp_path, with_discs):
    (tmp_path / "map.txt").write_text("8 6 1.0\n14 12 0.5\n")
    variant = load(tmp_path, "{type: discs, config: {file: map.txt}}", registry=with_discs).base
    before = Discs.closed
    _, obstacle = level_functions(variant, variant.grid)
    assert Discs.closed == before + 1
    x, y = np.meshgrid(*[a.nodes for a in variant.grid.axes], indexing="ij")
    expected = np.minimum(np.hypot(x - 8, y - 6) - 1.0, np.hypot(x - 14, y - 12) - 0.5)
    np.testing.assert_allclose(obstacle, expected, atol=1e-12)
    with pytest.raises(SpecError) as info:
        load(tmp_path, "{type: discs, config: {file: missing.txt}}", registry=with_discs)
    (issue,) = info.value.issues
    assert issue.path == "obstacles.config.file" and "no discs file" in issue.message and issue.line == 11


def test_a_crash_names_the_part_of_the_layout_it_hit(tmp_path, with_discs):
    from visreach.analysis.trajectories import simulate

    # the law heads straight for the goal (11, 9.5): from the kitchen at (11, 5.2) through the corridor's
    # south wall (y = 6, no door at x = 11); from (10, 9.5) in the office it reaches the goal
    variant = load(tmp_path, f"{{layout: {OFFICE}, inflate: 0.18}}").base
    crash, reach = simulate(variant, np.array([[11.0, 5.2], [10.0, 9.5]]), horizon=2.0)
    assert crash.failed and crash.hit == "wall at (9.7, 6.0)"
    assert crash.hit in crash.outcome() and crash.to_json()["hit"] == crash.hit
    assert not reach.failed and reach.hit is None
    # a set source without named parts names nothing
    (tmp_path / "map.txt").write_text("11 6 0.3\n")
    discs = load(tmp_path, "{type: discs, config: {file: map.txt}}", registry=with_discs).base
    (hit,) = simulate(discs, np.array([[11.0, 5.2]]), horizon=2.0)
    assert hit.failed and hit.failure_time is not None and hit.hit is None


@pytest.mark.parametrize("line, words", [
    ("nan", r"set source 'discs' level\(\) gave NaN at \d+ of \d+ states"),
    ("short", r"set source 'discs' level\(\) gave values of shape \(\d+,\) for \d+ states"),
])
def test_a_set_source_that_breaks_its_contract_is_named(tmp_path, with_discs, monkeypatch, line, words):
    # NaN <= 0 is false: a NaN level would have read as free floor
    real = Discs.level
    broken = {"nan": lambda self, s: np.where(s[:, 0] > 10, np.nan, real(self, s)),
              "short": lambda self, s: real(self, s)[:-1]}[line]
    monkeypatch.setattr(Discs, "level", broken)
    (tmp_path / "map.txt").write_text("8 6 1.0\n")
    variant = load(tmp_path, "{type: discs, config: {file: map.txt}}", registry=with_discs).base
    with pytest.raises(UserError, match=words):
        level_functions(variant, variant.grid)

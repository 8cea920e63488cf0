"""A reach-avoid mode is split by where its failing loop crashes (analysis/mechanisms.py): a robot
driving north past two pieces of furniture side by side, with a gap to their west. The reference
steers for the gap; the failing loop does not steer, so from one connected region of starts it hits
the box or the cabinet depending on where it starts. Real layout, solver and rollouts; state sensors,
so nothing is rendered."""

import json

import numpy as np
import pytest
import yaml

from visreach.analysis.trajectories import simulate
from visreach.api import verify
from visreach.core.loader import load_spec

LAYOUT = {"layout": 1, "name": "two-boxes", "bounds": [0, 0, 6, 7], "furniture": [
    {"type": "box", "center": [2.75, 4.25], "size": [1.5, 0.5, 0.5], "yaw": 0},
    {"type": "cabinet", "center": [4.75, 4.25], "size": [2.5, 0.5, 1.0], "yaw": 0}]}
SPEC = """visreach: 1
name: two-crash-sites
system:
  states:
    x: {range: [0.2, 5.8], points: 29}
    y: {range: [0.2, 6.6], points: 33}
  controls: {u: {}}
  dynamics: {x: u, y: 1.0}
sensor: {type: state}
policy: {type: state-feedback, config: {law: {u: "0 * x"}}}
goal: y >= 6.0
obstacles: {type: layout, config: {layout: lay.yaml, states: [x, y]}}
analysis: {type: brat, horizon: 7.0, solver: {type: semi-lagrangian}}
report: {explain: {budget: {renders: 20000}}}
variants:
  ideal:
    policy: {type: state-feedback, config: {law: {u: "clip(-2 * (x - 1), -2, 2)"}}}
"""
BOX, CABINET = "box at (2.8, 4.2)", "cabinet at (4.8, 4.2)"


def _run(tmp_path, furniture):
    (tmp_path / "lay.yaml").write_text(yaml.safe_dump({**LAYOUT, "furniture": furniture}))
    (tmp_path / "spec.yaml").write_text(SPEC)
    spec = load_spec(tmp_path / "spec.yaml")
    results = verify(spec, tmp_path / "run", workers=1, log=lambda m: None)
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    (vision,) = [s for s in report["failure_sets"] if s["kind"] == "vision"]
    return spec, {r.variant.name: r.variant for r in results}, vision


def test_a_reach_avoid_mode_is_split_by_the_obstacle_its_failing_loop_hits(tmp_path):
    spec, variants, vision = _run(tmp_path, LAYOUT["furniture"])
    (mode,) = vision["modes"]
    split = mode["mechanisms"]
    assert split["split"] and split["k"] == 2, split["reason"]
    assert split["reason"].startswith("2 crash sites")
    subs = {s["trait"].split(" hits the ")[1].rsplit(" (", 1)[0]: s for s in split["submodes"]}
    assert set(subs) == {BOX, CABINET}
    assert sum(s["cells"] for s in subs.values()) == mode["cells"]  # every cell of the mode in one sub-mode
    # the box spans x 2-3.5, the cabinet 3.5-6: each sub-mode's cells lie behind its own obstacle (a cell
    # goes to its nearest of the 48 samples, so the seam is a few 0.2 m cells wide)
    assert subs[BOX]["bbox"]["x"][1] <= 4.2 and subs[CABINET]["bbox"]["x"][0] >= 2.8
    assert subs[BOX]["bbox"]["x"][0] <= 2.2 and subs[CABINET]["bbox"]["x"][1] >= 5.6
    for part, s in subs.items():  # each confirmed from a start whose failing rollout hits that obstacle
        assert s["confirmed"]
        x0 = np.array([[s["start"]["x"], s["start"]["y"]]])
        (fail,) = simulate(variants["nominal"], x0, frames=1)
        (ok,) = simulate(variants["ideal"], x0, frames=1)
        assert fail.failed and fail.hit == part
        assert not ok.failed
    # each sub-mode explained on its own (a state sensor: nothing to attribute, said so)
    assert {e["submode"] for e in json.loads((tmp_path / "run" / "report.json").read_text())["explanations"]} == {"a", "b"}


def test_a_mode_whose_failures_all_end_on_one_obstacle_is_not_split(tmp_path):
    one = [{"type": "cabinet", "center": [4.0, 4.25], "size": [4.0, 0.5, 1.0], "yaw": 0}]
    _, _, vision = _run(tmp_path, one)
    (mode,) = vision["modes"]
    split = mode["mechanisms"]
    assert not split["split"]
    assert "one crash site" in split["reason"] and "cabinet at (4.0, 4.2)" in split["reason"], split["reason"]

"""The held-out building's spec (specs/waypoint-nav-studio.yaml) on a coarse grid, with the real renderer, the
shipped buildings network and the expert reference: its thin-obstacle hypothesis, a set of states round the
bar table whose legs are the obstacle, is answered in the report from the run's tubes and real rollouts."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from visreach.analysis.data import from_h5
from visreach.api import verify
from visreach.core.loader import load_spec
from visreach.worlds.layout import load_layout

from indoor_helpers import SPECS

COARSE = ["system.states.x.points=26", "system.states.y.points=23", "system.states.v.points=6",
          "system.states.omega.points=6", "analysis.solver.config.cells=80", "report.agreement.states=0",
          "report.explain={}", "report.slices=[]"]


@pytest.mark.slow
def test_the_studio_thin_obstacle_hypothesis_is_answered_from_a_real_run(tmp_path):
    path = SPECS / "waypoint-nav-studio.yaml"
    entry = [h for h in load_spec(path).base.spec.report.hypotheses if h.name == "thin-obstacles"]
    assert entry, "the studio spec has no thin-obstacles hypothesis"
    box = entry[0].box
    # only this entry, at fewer samples, without the counterfactual that loads the spec again (a renderer of
    # its own): the others are the same machinery
    h = entry[0].model_dump(exclude_none=True)
    h["counterfactuals"] = [c for c in h["counterfactuals"] if not c["set"]]
    keep = json.dumps([dict(h, samples=6)])
    loaded = load_spec(path, COARSE + [f"report.hypotheses={keep}"])
    out = tmp_path / "run"
    verify(loaded, out, workers=1, log=lambda m: None)
    answer = json.loads((out / "hypotheses" / "thin-obstacles.json").read_text())
    datas = from_h5(out, loaded)
    grid = datas["nominal"].grid
    inside = np.ones(grid.shape, bool)
    for d, a in enumerate(grid.axes):
        lo, hi = box.get(a.name, (a.nodes.min(), a.nodes.max()))
        shape = [1] * grid.ndim
        shape[d] = a.points
        inside &= ((a.nodes >= lo) & (a.nodes <= hi)).reshape(shape)
    vision = datas["nominal"].tube & ~datas["ideal"].tube
    assert answer["grid"]["nodes"] == int(inside.sum())
    assert answer["grid"]["vision_induced"] == int((vision & inside).sum()) > 0
    for s in answer["states"]:
        assert vision[grid.nearest_index(s["start"])], s["start"]
    induced = answer["rollouts"]["vision_induced"]
    assert induced == sum(s["vision_induced"] for s in answer["states"]) > 0
    # what the camera loop hit is a named part of the studio's obstacle set; the legs among them
    names = {f"{r.kind} at ({r.cx:.1f}, {r.cy:.1f})" for r in load_layout(SPECS / "layouts" / "studio.yaml").footprints}
    sites = {c["hit"] for c in answer["crash_sites"]}
    assert sites and sites <= names | {"outside the layout", "the failure set"}, sites
    assert any(h.startswith("high table leg") for h in sites), sites
    cfs = {c["name"]: c for c in answer["counterfactuals"]}
    hidden = cfs.pop("the legs taken out of view")
    assert hidden["control"] and all(c["error"] is None for c in (hidden, *cfs.values()))
    assert {c["rolled"] for c in (hidden, *cfs.values())} == {induced}
    found = max(c["share"] for c in cfs.values()) >= 0.7 and hidden["share"] < 0.7
    assert answer["verdict"] == ("found" if found else "partly"), answer["says"]
    report = json.loads((out / "report.json").read_text())
    shown = {h["name"]: h for h in report["hypotheses"]}
    assert shown["thin-obstacles"]["verdict"] == answer["verdict"]


@pytest.mark.slow
def test_the_buildings_network_declares_its_training_images_rendered_in_their_own_buildings(tmp_path):
    from visreach.plugins.policies.waypoint_nav.train import render

    record = json.loads((SPECS / "models" / "waypoint_nav_augmented.json").read_text())
    variant = load_spec(SPECS / "waypoint-nav-studio.yaml").variants["nominal"]
    policy = variant.policy.create(variant.system)
    try:
        data = policy.training_data()
        assert data is not None and dict(data.states) == {}  # poses in other buildings mean nothing in the studio
        sample = record["coverage_sample"]
        assert f"{len(sample['poses'])} of the training poses recorded in waypoint_nav_augmented.json" in data.source
        images = data.observations()
        assert images.shape == (len(sample["poses"]), 64, 64, 3) and images.dtype == np.uint8
        poses = np.asarray(sample["poses"])
        assert set(poses[:, 0].astype(int)) == {0, 1, 2, 3}  # lab, library, clinic, office; none in the studio
        first = int(np.flatnonzero(poses[:, 0] == 2)[0])  # a clinic pose: drawn in the clinic, not the studio
        pose = poses[first:first + 1, 1:]
        assert np.array_equal(images[first], render(SPECS / "layouts" / "clinic.yaml", pose, 64, 64)[0])
        assert not np.array_equal(images[first], render(SPECS / "layouts" / "studio.yaml", pose, 64, 64)[0])
        assert policy.feature_map(images[:3]).shape == (3, 64)
    finally:
        policy.close()
    # a training building changed since: its images would not be those trained on, so none are declared
    spec = _copied_studio(tmp_path)
    lab = tmp_path / "layouts" / "lab.yaml"
    text = lab.read_text()
    assert "bounds: [0, 0, 12, 10]" in text
    lab.write_text(text.replace("bounds: [0, 0, 12, 10]", "bounds: [0, 0, 12.5, 10]"))
    assert _training_data(spec) is None


@pytest.mark.parametrize("sample", [{"buildings": ["lab"], "poses": [1.0, 2.0, 3.0]},
                                    {"buildings": ["lab"], "poses": [[7, 1.0, 2.0, 0.0]]},
                                    {"buildings": ["lab"], "poses": [[0, 1.0, 2.0]]}])
def test_a_malformed_coverage_sample_declares_no_training_data(tmp_path, sample):
    spec = _copied_studio(tmp_path)
    path = tmp_path / "models" / "waypoint_nav_augmented.json"
    record = json.loads(path.read_text())
    record["layout"], record["coverage_sample"] = ["lab.yaml"], sample
    path.write_text(json.dumps(record))
    assert _training_data(spec) is None


def _copied_studio(tmp_path):
    """The studio spec with its layouts and models copied under tmp_path, to be changed there."""
    for sub in ("layouts", "models"):
        shutil.copytree(SPECS / sub, tmp_path / sub)
    shutil.copy(SPECS / "waypoint-nav-studio.yaml", tmp_path)
    return tmp_path / "waypoint-nav-studio.yaml"


def _training_data(spec):
    variant = load_spec(spec).variants["nominal"]
    policy = variant.policy.create(variant.system)
    try:
        return policy.training_data()
    finally:
        policy.close()

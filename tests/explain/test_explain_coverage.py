"""Training coverage on the synthetic `stripe-scene` camera (explain_synth.py), whose centreline stripe
leaves the view beyond 6 m of cross-track error, where the policy, seeing no stripe, steers off the
runway: with a policy that declares its training poses only where the stripe is in view (|px| <= 6 m),
`explain` names the failure as outside the training data; with the same policy declaring the whole
box, it does not. Then the real TinyTaxiNet: its training poses reproduced from the recipe in its
JSON, and its penultimate features."""

import json
from pathlib import Path

import numpy as np
import pytest

import explain_synth as S
from test_explain import _run, explain, plugins, stored  # noqa: F401  (plugins: a fixture)

SPECS = Path(__file__).resolve().parents[2] / "specs"
CAMERA = "{brightness: 40, view_m: 6.0}"  # no distractor; the stripe in view while |px| <= 6 m


def _spec(trained: str) -> str:
    return S.spec_text(f"{{trained: {trained}}}", CAMERA, sensor="stripe-scene", policy="covered-centroid-policy")


@pytest.fixture(scope="module")
def outside_run(plugins, tmp_path_factory):  # noqa: F811
    return _run(tmp_path_factory, "outside", _spec("{px: [-6, 6]}"))


@pytest.fixture(scope="module")
def inside_run(plugins, tmp_path_factory):  # noqa: F811
    return _run(tmp_path_factory, "inside", _spec("{}"))


@pytest.fixture(scope="module")
def elsewhere_run(plugins, tmp_path_factory):  # noqa: F811
    return _run(tmp_path_factory, "elsewhere", _spec("{px: [-6, 6]}, elsewhere: true"))


def _explained(run) -> list[dict]:
    return [j for j in stored(run) if j["status"] == "explained"]


def test_a_failure_where_the_policy_was_not_trained_is_named_outside_the_training_data(outside_run, capsys):
    spec, run = outside_run
    out = explain(capsys, spec, run, "--variant", "nominal")
    done = _explained(run)
    assert done, out
    for j in done:
        cov = j["coverage"]
        assert cov["states"] == ["px", "py", "theta"] and cov["scale"] == {"px": 22.0, "py": 150.0, "theta": 60.0}
        fail, safe = cov["failing"], cov["safe"]
        assert safe, cov["notes"]  # succeeding neighbours found and rolled out
        # the failing loop, before its point of no return, is beyond px = 6 m, where no training pose is
        assert fail["state"]["px"] > 6.0 and fail["nearest"]["px"] == pytest.approx(6.0)
        assert fail["per_state"]["px"] == pytest.approx(fail["state"]["px"] - 6.0)
        assert fail["distance"] >= 2 * max(s["distance"] for s in safe) and fail["distance"] > 0.05
        assert cov["outside"] and cov["verdict"].startswith("outside the training data: nearest training pose px ")
        assert " m / py " in cov["verdict"] and " deg away (safe neighbours px " in cov["verdict"]
        # in feature space too: the failing frames show no stripe, every training image one
        assert cov["features"]["outside"] and cov["features"]["failing"] > 2 * cov["features"]["safe"]
        kinds = {k["kind"]: k for k in j["kinds"]}
        assert kinds["training coverage"]["names_cause"] and kinds["training coverage"]["verdict"] == cov["verdict"]
        assert j["chosen"] in {k["verdict"] for k in j["kinds"] if k["names_cause"]}
        assert j["renders"] <= 3000
    assert "training coverage: outside the training data" in out
    report = json.loads((run / "report.json").read_text())
    rows = [r for r in report["explanations"] if r.get("status") == "explained"]
    assert rows and all(any(k["kind"] == "training coverage" and k["names_cause"] for k in r["kinds"]) for r in rows)
    assert "Kinds of explanation tried" in (run / "report.html").read_text()


def test_a_failure_inside_the_declared_training_data_is_not_named_outside(inside_run, capsys):
    spec, run = inside_run
    out = explain(capsys, spec, run, "--variant", "nominal", "--no-report")
    done = _explained(run)
    assert done, out
    for j in done:
        cov = j["coverage"]
        assert cov["safe"] and not cov["outside"], cov
        assert cov["verdict"].startswith("inside the training data: nearest training pose px ")
        assert cov["failing"]["distance"] < 0.05  # a training pose within the grid's spacing everywhere
        assert not cov["features"]["outside"]
        assert not {k["kind"]: k for k in j["kinds"]}["training coverage"]["names_cause"]


def test_a_network_trained_in_another_scene_is_compared_in_its_features_alone(elsewhere_run, capsys):
    # the policy declares no training poses, only images drawn elsewhere (the stripe always in view): the
    # failing loop's frames, beyond 6 m where the stripe leaves the view, are far from every one of them
    spec, run = elsewhere_run
    out = explain(capsys, spec, run, "--variant", "nominal")
    done = _explained(run)
    assert done, out
    for j in done:
        cov = j["coverage"]
        assert cov["states"] == [] and cov["training_poses"] == 0 and "failing" not in cov
        assert cov["compared_with"] == "training images rendered where they were taken"
        ft = cov["features"]
        assert ft["training_images"] > 0 and ft["safe"] is not None, cov["notes"]
        assert ft["outside"] and ft["failing"] >= 2 * ft["safe"]
        assert cov["outside"] and cov["verdict"].startswith("outside the training data in the network's features")
        assert {k["kind"]: k for k in j["kinds"]}["training coverage"]["names_cause"]
    assert "training images rendered where they were taken), the failing loop" in (run / "report.html").read_text()


def test_tiny_taxinet_declares_its_training_poses_from_the_recorded_recipe():
    from visreach.core.loader import load_spec

    record = json.loads((SPECS / "models" / "tiny_taxinet.json").read_text())
    variant = load_spec(SPECS / "taxinet.yaml").variants["nominal"]
    policy = variant.policy.create(variant.system)  # the real network, without starting the renderer
    try:
        data = policy.training_data()
        assert len(data) == record["samples"]["train"] == 16000
        assert "reproduced from the recipe and seed 0 in tiny_taxinet.json" in data.source
        px, py, theta = data.states["px"], data.states["py"], data.states["theta"]
        lo, hi = record["recipe"]["py_range"]
        assert lo <= py.min() and py.max() <= hi
        # the runs weave within their heading limits (25 deg at most) about centres -8 ... 8 m
        assert np.abs(theta).max() <= 25.0 + 1e-6 and 8.0 < np.abs(px).max() < 11.0
        times = [c["time_of_day"] for c in data.conditions]
        assert times == record["recipe"]["times_of_day"]
        assert np.bincount(data.condition).tolist() == [4000] * 4  # every run under each time of day
        images = np.random.default_rng(0).integers(0, 256, (2, 128, 256, 3), dtype=np.uint8)
        feats = policy.feature_map(images)
        assert feats.shape == (2, 8) and np.all(feats >= 0)  # the last hidden layer, after its ReLU
        assert not np.allclose(feats[0], feats[1])
        # and it is the layer the estimates are read from: the last layer applied to it gives encode's output
        import torch

        last = policy.network.net[-1]
        with torch.no_grad():
            est = last(torch.as_tensor(feats, dtype=torch.float32)).numpy()
        assert np.allclose(est, policy.encode(images), atol=1e-4)
    finally:
        policy.close()


@pytest.mark.slow  # the expert's fast marching for the 20 training goals: about half a minute
def test_the_waypoint_network_declares_its_training_poses_from_its_record():
    from visreach.core.loader import load_spec
    from visreach.worlds.layout import load_layout

    record = json.loads((SPECS / "models" / "waypoint_nav.json").read_text())
    variant = load_spec(SPECS / "waypoint-nav.yaml").variants["nominal"]
    policy = variant.policy.create(variant.system)
    try:
        data = policy.training_data()  # the goals reproduced from the seed equal the recorded ones, or None
        assert data is not None and len(data) == record["args"]["images"] == 7200
        assert "reproduced from the arguments and seed 0 in waypoint_nav.json" in data.source
        poses = np.stack([data.states[n] for n in ("x", "y", "theta")], axis=1)
        layout = load_layout(SPECS / "layouts" / record["layout"])
        train = [i for i, r in enumerate(layout.spec.rooms) if r.split == "train"]
        assert np.isin(layout.room_of(poses[:, :2]), train).all()  # every pose in a training room, none in the office
        assert np.abs(poses[:, 2]).max() <= np.pi and data.periods == {"theta": 2 * np.pi}
        feats = policy.feature_map(np.zeros((2, 64, 64, 3), np.uint8))
        assert feats.shape == (2, 64)
    finally:
        policy.close()

"""The waypoint-nav policy: weights loading errors, encode/act contract, the shipped weights."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from visreach.core.errors import UserError
from visreach.plugins.policies.waypoint_nav import WaypointNavConfig, WaypointNavPolicy, WaypointNet
from visreach.plugins.policies.waypoint_nav.spline import Limits

from indoor_helpers import SPECS, WEIGHTS, make_system


def _config(weights, **kw):
    return WaypointNavConfig.model_validate({"weights": str(weights), "goal": [11.0, 9.5], **kw},
                                            context={"spec_dir": SPECS})


def _write(tmp_path, name, obj):
    path = tmp_path / name
    torch.save(obj, path)
    return path


@pytest.mark.parametrize("make, words", [
    (lambda p: p / "missing.pt", "does not exist"),
    (lambda p: (p / "junk.pt").write_bytes(b"not a torch file") and p / "junk.pt", "cannot be read"),
    (lambda p: _write(p, "other.pt", torch.nn.Linear(3, 2).state_dict()), "does not match"),
    (lambda p: _write(p, "list.pt", [1, 2, 3]), "not a state_dict"),
    (lambda p: _write(p, "nan.pt", {k: torch.full_like(v, float("nan")) if v.is_floating_point() else v
                                    for k, v in WaypointNet().state_dict().items()}), "non-finite"),
])
def test_bad_weights_are_user_errors_naming_the_file(tmp_path, make, words):
    path = make(tmp_path)
    with pytest.raises(UserError) as err:
        WaypointNavPolicy.check(_config(path), make_system())
    assert str(path) in str(err.value) and words in str(err.value)


def test_the_system_must_fit(tmp_path):
    path = _write(tmp_path, "ok.pt", WaypointNet().state_dict())
    with pytest.raises(UserError, match="two controls"):
        WaypointNavPolicy.check(_config(path), make_system(controls=("a",)))
    with pytest.raises(UserError, match="omega"):
        WaypointNavPolicy.check(_config(path), make_system(states=("x", "y", "theta", "v", "w")))


def test_images_of_another_size_are_refused(tmp_path):
    path = _write(tmp_path, "ok.pt", WaypointNet((64, 64)).state_dict())
    policy = WaypointNavPolicy(_config(path), make_system())
    with pytest.raises(UserError, match="64x64"):
        policy.encode(np.zeros((2, 48, 48, 3), dtype=np.uint8))


def test_encode_once_act_per_state(tmp_path):
    torch.manual_seed(0)
    path = _write(tmp_path, "ok.pt", WaypointNet((64, 64)).state_dict())
    policy = WaypointNavPolicy(_config(path), make_system())
    images = np.random.default_rng(0).integers(0, 255, size=(2, 64, 64, 3), dtype=np.uint8)
    feats = policy.encode(images)
    assert feats.shape == (2, 64)
    states = np.array([[10.0, 9.0, 0.0, 0.0, 0.0], [10.0, 9.0, 0.0, 0.6, 1.1], [12.0, 9.0, 3.0, 0.3, -0.5]])
    action = policy.act(np.repeat(feats, [2, 1], axis=0), states)
    assert action.controls.shape == (3, 2) and np.isfinite(action.controls).all()
    lim = Limits()
    assert (np.abs(action.controls[:, 0]) <= lim.a_max).all() and (np.abs(action.controls[:, 1]) <= lim.alpha_max).all()
    assert set(action.diagnostics) == set(WaypointNavPolicy.diagnostics)
    # the same image and state give the same control; another v changes the network's input
    again = policy.act(np.repeat(feats, [2, 1], axis=0), states)
    np.testing.assert_array_equal(action.controls, again.controls)
    assert action.diagnostics["wp_x"][0] != action.diagnostics["wp_x"][1]


def test_shipped_weights_and_metadata():
    assert WEIGHTS.is_file(), "run the training command to make specs/models/waypoint_nav.pt"
    meta = json.loads(WEIGHTS.with_suffix(".json").read_text())
    assert meta["image_hw"] == [64, 64] and meta["test_rooms"] == ["office"]
    # the network learned something: well under the error of always predicting the robot's position
    for split in ("train_errors", "test_errors"):
        e = meta[split]
        assert e["waypoint_rmse_m"] < 0.8 * e["baseline_zero_waypoint_rmse_m"], (split, e)
    policy = WaypointNavPolicy(_config(WEIGHTS), make_system())
    assert policy.image_hw == (64, 64)


def test_validate_checks_weights_against_the_network_s_own_shapes():
    """`architecture.state_shapes` (what validate checks a file against, without torch) is the
    state_dict of the network verify builds."""
    from visreach.plugins.policies.waypoint_nav.architecture import state_shapes

    assert {k: tuple(v.shape) for k, v in WaypointNet().state_dict().items()} == state_shapes()

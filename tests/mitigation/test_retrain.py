"""Failure-driven retraining: fine-tunes on the failing train records only; never reads held-out ones."""

import h5py
import numpy as np
import pytest
import torch

from visreach.core.errors import UserError
from visreach.core.loader import load_spec
from visreach.mitigation.retrain import retrain

from mitigation_helpers import IDEAL_GRID, SPECS, quiet


def test_retraining_lowers_the_error_on_failing_states(camera_run, tmp_path):
    loaded, _, _, data = camera_run
    record = retrain(loaded.base, data, tmp_path / "w.pt", epochs=15, log=quiet)
    before, after = record["rmse_on_failing_before"], record["rmse_on_failing_after"]
    assert record["failing_records"] > 0
    assert after["cte"] < before["cte"] and after["he"] < before["he"]
    # measured on records it never trained on too, failing and safe apart
    h = record["held_out"]
    assert h["failing_records"] > 0 and set(h["rmse_on_failing_after"]) == {"cte", "he"}
    assert set(h) >= {"rmse_on_failing_before", "rmse_on_failing_after", "rmse_on_safe_before", "rmse_on_safe_after"}
    # the file is a plain state_dict that the tiny-taxinet policy loads
    state = torch.load(tmp_path / "w.pt", weights_only=True)
    assert set(state) == set(loaded.base.policy.create(loaded.base.system).network.state_dict())


def test_held_out_records_are_never_read(camera_run, tmp_path):
    loaded, _, _, data = camera_run
    poisoned = tmp_path / "poisoned.h5"
    poisoned.write_bytes(data.read_bytes())
    with h5py.File(poisoned, "a") as fh:
        held = fh["split"][...] == 1
        assert held.any()
        obs = fh["observations"][...]
        obs[held] = 255 - obs[held]
        fh["observations"][...] = obs
        states = fh["states"][...]
        states[held] = 1e6
        fh["states"][...] = states
    a = retrain(loaded.base, data, tmp_path / "a.pt", epochs=3, log=quiet)
    b = retrain(loaded.base, poisoned, tmp_path / "b.pt", epochs=3, log=quiet)
    wa, wb = torch.load(tmp_path / "a.pt", weights_only=True), torch.load(tmp_path / "b.pt", weights_only=True)
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    assert a["rmse_on_failing_after"] == b["rmse_on_failing_after"]
    # the held-out split is read only to measure: there the poisoned records show
    assert a["held_out"]["rmse_on_failing_after"] != b["held_out"]["rmse_on_failing_after"]


def test_a_dataset_from_another_spec_is_refused(camera_run, tmp_path):
    _, _, _, data = camera_run
    other = load_spec(SPECS / "taxinet.yaml", IDEAL_GRID + ["sensor.config.time_of_day=21"])
    with pytest.raises(UserError, match="other states, sensor or failure set"):
        retrain(other.base, data, tmp_path / "w.pt", epochs=1, log=quiet)


def test_a_policy_without_a_network_is_refused(ideal_run, tmp_path):
    from visreach.mitigation.dataset import Options, export

    loaded, _, out = ideal_run
    data = tmp_path / "d.h5"
    export(loaded, out, data, Options(variants=("nominal",), samples=60), log=quiet)
    with pytest.raises(UserError, match="no torch network"):
        retrain(loaded.base, data, tmp_path / "w.pt", epochs=1, log=quiet)


def test_original_training_data_is_mixed_in_and_checked(camera_run, tmp_path):
    from visreach.mitigation.dataset import read
    from visreach.mitigation.retrain import train_inputs

    loaded, _, _, data = camera_run
    policy = loaded.base.policy.create(loaded.base.system)
    rec = read(data, split=0)
    features = train_inputs(policy, rec).numpy()
    np.savez(tmp_path / "cache.npz", train_states=rec.states, train_features=features)
    record = retrain(loaded.base, data, tmp_path / "w.pt", original=tmp_path / "cache.npz", epochs=1, log=quiet)
    assert record["original_records"] == len(rec.states)
    np.savez(tmp_path / "bad.npz", states=rec.states, features=features[:, :10])
    with pytest.raises(UserError, match=r"--original .*do not match this policy's inputs \[128\]"):
        retrain(loaded.base, data, tmp_path / "w.pt", original=tmp_path / "bad.npz", epochs=1, log=quiet)


def test_an_original_cache_over_the_cameras_pose_serves_a_spec_with_more_states(tmp_path):
    """The network's training cache holds the poses the camera sees (px, py, theta); a spec with the speed
    as a state (taxinet-recover) reads its labels by name, and a cache of neither shape is refused."""
    from visreach.mitigation.retrain import _original

    rng = np.random.default_rng(0)
    states, features = rng.normal(size=(20, 3)), rng.normal(size=(20, 128)).astype(np.float32)
    np.savez(tmp_path / "cache.npz", train_states=states, train_features=features)
    names, pose = ("px", "py", "theta", "v"), ("px", "py", "theta")
    x, y = _original(tmp_path / "cache.npz", names, pose, ["px", "theta"], (128,))
    assert torch.equal(x, torch.as_tensor(features)) and np.allclose(y.numpy(), states[:, [0, 2]])
    np.savez(tmp_path / "five.npz", states=rng.normal(size=(20, 5)), features=features)
    with pytest.raises(UserError, match=r"the spec's 4 states \(px, py, theta, v\) or the sensor's 3"):
        _original(tmp_path / "five.npz", names, pose, ["px", "theta"], (128,))


def test_safe_records_labelled_with_the_original_estimates_keep_them_closer(camera_run, tmp_path):
    """--safe-labels original: on the train split's safe records the retrained network stays nearer the
    original network's estimates than when those records are labelled with their true states."""
    from visreach.mitigation import dataset
    from visreach.mitigation.retrain import _subset, train_inputs

    loaded, _, _, data = camera_run
    kept = retrain(loaded.base, data, tmp_path / "kept.pt", epochs=8, log=quiet, safe_labels="original")
    truth = retrain(loaded.base, data, tmp_path / "truth.pt", epochs=8, log=quiet)
    assert kept["safe_labels"] == "original" and truth["safe_labels"] == "truth"
    policy = loaded.base.policy.create(loaded.base.system)
    try:
        records = dataset.read(data, split=0)
        safe = ~records.label
        assert safe.any()
        x = train_inputs(policy, _subset(records, safe))
        with torch.no_grad():
            original = policy.network(x)
            moved = {}
            for name in ("kept", "truth"):
                policy.network.load_state_dict(torch.load(tmp_path / f"{name}.pt", weights_only=True))
                moved[name] = float(((policy.network(x) - original) ** 2).mean())
    finally:
        policy.close()
    assert moved["kept"] < moved["truth"], moved
    # the failures are still learnt: the error on the failing records falls either way
    assert kept["rmse_on_failing_after"]["cte"] < kept["rmse_on_failing_before"]["cte"]
    with pytest.raises(UserError, match="--safe-labels"):
        retrain(loaded.base, data, tmp_path / "x.pt", epochs=1, log=quiet, safe_labels="estimates")

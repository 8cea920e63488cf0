"""The `monitored` policy: the fallback acts exactly where the classifier fires; bad configs are refused."""

import numpy as np
import pytest
import yaml

from visreach.cli.main import main
from visreach.core.errors import SpecError, UserError
from visreach.core.loader import load_spec
from visreach.mitigation.monitor_training import train

from mitigation_helpers import CAMERA_GRID, SPECS, quiet


@pytest.fixture(scope="session")
def monitor_file(camera_run, tmp_path_factory):
    _, _, _, data = camera_run
    path = tmp_path_factory.mktemp("monitor") / "monitor.pt"
    record = train(data, path, epochs=25, log=quiet)
    return path, record


def monitored_spec(tmp_path, monitor, **config):
    spec = yaml.safe_load((SPECS / "taxinet-monitored.yaml").read_text())
    spec["policy"]["config"]["classifier"] = str(monitor)
    spec["policy"]["config"]["inner"]["config"]["weights"] = str(SPECS / "models/tiny_taxinet.pt")
    for v in spec["variants"].values():
        if v.get("policy", {}).get("type") == "tiny-taxinet":
            v["policy"]["config"]["weights"] = str(SPECS / "models/tiny_taxinet.pt")
    spec["policy"]["config"].update(config)
    path = tmp_path / "monitored.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


def test_training_measures_on_the_held_out_split(monitor_file):
    _, record = monitor_file
    h = record["held_out"]
    assert record["held_out_records"] > 0 and sum(h["counts"].values()) == record["held_out_records"]
    assert 0 <= h["precision"] <= 1 and 0 <= h["recall"] <= 1
    assert record["train"]["accuracy"] > 0.7  # it learnt something from the images


def test_fallback_acts_exactly_where_the_classifier_fires(monitor_file, tmp_path):
    path, _ = monitor_file
    rng = np.random.default_rng(3)
    states = np.stack([rng.uniform(-10, 10, 48), rng.uniform(100, 250, 48), rng.uniform(-25, 25, 48)], axis=1)
    loaded = load_spec(monitored_spec(tmp_path, path), CAMERA_GRID)
    v = loaded.base
    sensor, policy = v.sensor.create(v.system), v.policy.create(v.system)
    try:
        obs = sensor.observe(states)
        scores = policy.score(obs)
        policy.config = policy.config.model_copy(update={"threshold": float(np.median(scores))})
        action = policy.act(policy.encode(obs), states)
    finally:
        sensor.close()
    fires = scores >= policy.config.threshold
    assert 0 < fires.sum() < len(fires)
    assert np.array_equal(action.diagnostics["monitor_fires"].astype(bool), fires)
    inner = policy.inner.act(policy.inner.encode(obs), states)
    cte, he = inner.diagnostics["cte"], inner.diagnostics["he"]
    phi = -0.74 * cte - 0.44 * he
    assert np.allclose(action.controls[:, 0], phi)  # both laws steer alike
    assert np.allclose(action.controls[fires, 1], 1.0) and np.allclose(action.controls[~fires, 1], 5.0)
    policy.close()


def test_a_classifier_of_another_shape_names_both(monitor_file, ideal_run, tmp_path):
    from visreach.mitigation.dataset import Options, export

    loaded, _, out = ideal_run
    data = tmp_path / "states.h5"
    export(loaded, out, data, Options(variants=("nominal",), samples=80), log=quiet)
    small = tmp_path / "state-monitor.pt"
    train(data, small, epochs=2, log=quiet)
    v = load_spec(monitored_spec(tmp_path, small), CAMERA_GRID).base
    sensor, policy = v.sensor.create(v.system), v.policy.create(v.system)
    try:
        with pytest.raises(UserError, match=r"observations of shape \[3\].*gives \[128, 256, 3\]"):
            policy.encode(sensor.observe(np.array([[0.0, 150.0, 0.0]])))
    finally:
        sensor.close()
        policy.close()


@pytest.mark.parametrize("config, message", [
    ({"threshold": 1.5}, "policy.config.threshold: input should be less than or equal to 1"),
    ({"fallback": {"law": {"phi": "0", "speed": "1"}}}, "'speed' is not a control"),
    ({"fallback": {"law": {"phi": "0", "v": "1"},
                   "policy": {"type": "state-feedback", "config": {"law": {"phi": "0", "v": "1"}}}}},
     "either a law or a policy"),
    ({"fallback": {"policy": {"type": "state-feedback"}}}, "the state-feedback policy's config.law: this key is required"),
    ({"classifier": "missing.pt"}, "no such file"),
    ({"inner": {"type": "nope"}}, "no policy plugin named 'nope'"),
    ({"armed": "v > 0"}, "policy.config.armed: unknown name 'v'"),  # v is a control here, not a state
])
def test_bad_configs_are_refused_by_validate(monitor_file, tmp_path, capsys, config, message):
    path, _ = monitor_file
    spec = monitored_spec(tmp_path, path, **config)
    with pytest.raises(SystemExit) as exc:
        main(["validate", str(spec)])
    assert exc.value.code == 1
    assert message in capsys.readouterr().err


def test_a_file_that_is_not_a_monitor_is_refused(tmp_path):
    import torch

    fake = tmp_path / "fake.pt"
    torch.save({"weights": torch.zeros(3)}, fake)
    from visreach.plugins.policies.monitor_net import load

    with pytest.raises(UserError, match="not a monitor file"):
        load(fake)

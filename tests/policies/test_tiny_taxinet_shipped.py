"""The shipped TinyTaxiNet weights (specs/models/tiny_taxinet.pt) and their training record."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from visreach.core.contracts import System
from visreach.core.errors import UserError
from visreach.plugins.policies.estimator import load_state_dict
from visreach.plugins.policies.tiny_taxinet import TinyTaxiNet, TinyTaxiNetPolicy

ROOT = Path(__file__).resolve().parents[2]
SPECS = ROOT / "specs"
WEIGHTS = SPECS / "models" / "tiny_taxinet.pt"
META = SPECS / "models" / "tiny_taxinet.json"


def system():
    return System(
        states=("px", "py", "theta"),
        controls=("phi",),
        parameters={"v": 5.0, "L": 5.0},
        dynamics={},
        spec_dir=SPECS,
        depends_on=("px", "py", "theta"),
    )


def shipped_policy(**config):
    return TinyTaxiNetPolicy(TinyTaxiNetPolicy.Config(weights="models/tiny_taxinet.pt", **config), system())


def test_shipped_weights_load_and_record():
    net = load_state_dict(WEIGHTS, TinyTaxiNet())
    assert all(torch.isfinite(p).all() for p in net.parameters())
    meta = json.loads(META.read_text())
    assert meta["weights"] == WEIGHTS.name
    assert meta["sensor"]["type"] == "sapien-runway" and {9.0, 21.0} <= set(meta["sensor"]["times_of_day"])
    assert meta["recipe"]["kind"] == "sinusoidal taxiing runs" and len(meta["recipe"]["runs"]) == 20
    from visreach.plugins.sensors.sapien_runway.sensor import SCENE_VERSION

    assert meta["sensor"]["scene_version"] == SCENE_VERSION, "the scene changed since training: retrain"
    val = meta["rmse"]["validation"]
    # a tiny MLP: useful, but not perfect
    assert 0.05 < val["cte"] < 3.0 and 0.2 < val["he"] < 8.0
    assert meta["samples"]["train"] + meta["samples"]["validation"] == meta["samples"]["total"]


def test_shipped_weights_round_trip(tmp_path):
    net = load_state_dict(WEIGHTS, TinyTaxiNet())
    torch.save(net.state_dict(), tmp_path / "copy.pt")
    again = load_state_dict(tmp_path / "copy.pt", TinyTaxiNet())
    x = torch.rand(7, 128)
    with torch.no_grad():
        torch.testing.assert_close(net(x), again(x))


def test_shipped_policy_runs_with_paper_gains():
    p = shipped_policy()
    obs = np.random.default_rng(0).integers(0, 256, size=(4, 128, 256, 3), dtype=np.uint8)
    act = p.run(obs, np.zeros((4, 3)))
    assert act.controls.shape == (4, 1) and np.isfinite(act.controls).all()
    np.testing.assert_allclose(act.controls[:, 0], -0.74 * act.diagnostics["cte"] - 0.44 * act.diagnostics["he"])


def test_truncated_copy_of_shipped_weights(tmp_path):
    data = WEIGHTS.read_bytes()
    (tmp_path / "cut.pt").write_bytes(data[: len(data) - 100])
    with pytest.raises(UserError) as e:
        TinyTaxiNetPolicy(TinyTaxiNetPolicy.Config(weights=str(tmp_path / "cut.pt")), system())
    assert str(tmp_path / "cut.pt") in str(e.value)


@pytest.mark.slow
def test_morning_estimates_are_roughly_right():
    """Render a handful of morning images along the training runs with the real sensor; the network
    should be roughly right there (off the runs, at the edges of the box, it need not be)."""
    sensor_mod = pytest.importorskip("visreach.plugins.sensors.sapien_runway")
    RunwaySensor = sensor_mod.RunwaySensor
    try:
        sensor = RunwaySensor(RunwaySensor.Config(time_of_day=9.0), system())
    except UserError as exc:
        if "Vulkan" in str(exc):
            pytest.skip(f"no Vulkan rendering device: {exc}")
        raise
    try:
        from visreach.plugins.policies.tiny_taxinet import recipe as R

        runs = R.collect(R.Recipe(R.taxinet_runs(), (9.0,)), 2000, seed=123).states
        inside = runs[(runs[:, 1] >= 105) & (runs[:, 1] <= 245)]
        states = inside[np.random.default_rng(123).choice(len(inside), 24, replace=False)]
        images = sensor.observe(states)
    finally:
        sensor.close()
    act = shipped_policy().run(images, states)
    cte_rmse = float(np.sqrt(np.mean((act.diagnostics["cte"] - states[:, 0]) ** 2)))
    he_rmse = float(np.sqrt(np.mean((act.diagnostics["he"] - states[:, 2]) ** 2)))
    assert cte_rmse < 3.0, cte_rmse
    assert he_rmse < 6.0, he_rmse
    # and the network is not a constant: its estimates follow the truth
    assert np.corrcoef(act.diagnostics["cte"], states[:, 0])[0, 1] > 0.8
    assert np.corrcoef(act.diagnostics["he"], states[:, 2])[0, 1] > 0.8

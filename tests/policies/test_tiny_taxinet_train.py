"""The training command and loop, on synthetic features (no rendering)."""

import json

import numpy as np
import pytest
import torch

from visreach.core.errors import UserError
from visreach.plugins.policies.estimator import load_state_dict
from visreach.plugins.policies.tiny_taxinet import TinyTaxiNet, train


def synthetic(states: np.ndarray) -> np.ndarray:
    """Features that carry px and theta, as a renderer's would, plus a little structure and noise."""
    rng = np.random.default_rng(0)
    basis = rng.normal(size=(2, 128)).astype(np.float32)
    z = np.column_stack([states[:, 0] / 12.0, states[:, 2] / 32.0]).astype(np.float32)
    f = 0.5 + 0.2 * np.tanh(z @ basis) + 0.01 * rng.normal(size=(len(states), 128)).astype(np.float32)
    return np.clip(f, 0, 1).astype(np.float32)


def test_box_states_and_labels():
    s = train.box_states(500, seed=1)
    assert s.shape == (500, 3)
    for i, name in enumerate(train.STATES):
        lo, hi = train.VERIFY_BOX[name]
        assert lo <= s[:, i].min() and s[:, i].max() <= hi
        assert s[:, i].max() - s[:, i].min() > 0.9 * (hi - lo)  # uniform over the box
    np.testing.assert_array_equal(train.box_states(500, seed=1), s)
    np.testing.assert_allclose(train.labels_of(s), s[:, [0, 2]].astype(np.float32))


def test_fit_learns_and_is_deterministic():
    torch.set_num_threads(1)
    s = train.box_states(800, seed=2)
    x, y = torch.from_numpy(synthetic(s)), torch.from_numpy(train.labels_of(s))
    args = (x[200:], y[200:], x[:200], y[:200])
    r1 = train.fit(*args, epochs=8, seed=3, batch_size=32, log=None)
    r2 = train.fit(*args, epochs=8, seed=3, batch_size=32, log=None)
    for a, b in zip(r1.model.state_dict().values(), r2.model.state_dict().values()):
        torch.testing.assert_close(a, b)
    first, last = r1.history[0], r1.history[-1]
    assert last[2] < 0.5 * first[2]  # validation loss (normalised MSE) at least halves
    err = train.rmse(r1.model, x[:200], y[:200])
    assert err["cte"] < 0.6 * float(y[:200, 0].std()) and err["he"] < 0.6 * float(y[:200, 1].std())
    assert 1 <= r1.best_epoch <= 8
    assert min(h[2] for h in r1.history) == pytest.approx(r1.history[r1.best_epoch - 1][2])


def test_command_writes_weights_and_metadata(tmp_path, monkeypatch, capsys):
    calls = []

    def fake_render(states, times, sensor_config, crop=None, workers=1, **kw):
        calls.append((len(states), sorted(set(times.tolist())), sensor_config, crop, workers))
        return synthetic(states)

    monkeypatch.setattr(train, "render_features", fake_render)
    out = tmp_path / "models" / "net.pt"
    cache = tmp_path / "cache.npz"
    argv = ["--out", str(out), "--samples", "600", "--times-of-day", "9", "21", "--eval-samples", "50",
            "--epochs", "3", "--seed", "5", "--data", str(cache)]
    assert train.main(argv) == 0
    assert calls == [(600, [9.0, 21.0], {}, None, 1), (100, [9.0, 21.0], {}, None, 1)]
    printed = capsys.readouterr().out
    assert "train RMSE: cte" in printed and "val   RMSE: cte" in printed
    assert "errors off it" in printed and "edge, heading out" in printed
    net = load_state_dict(out, TinyTaxiNet())  # loads into the policy's architecture
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["samples"]["total"] == 600 and meta["samples"]["train"] + meta["samples"]["validation"] == 600
    assert 0.15 < meta["samples"]["validation"] / 600 < 0.25
    assert meta["seed"] == 5 and meta["training"]["epochs"] == 3
    assert meta["recipe"]["times_of_day"] == [9.0, 21.0] and len(meta["recipe"]["runs"]) == 20
    assert meta["sensor"]["type"] == "sapien-runway" and meta["sensor"]["times_of_day"] == [9.0, 21.0]
    assert set(meta["errors_in_box"]) == {"9", "21"} and "centre" in meta["errors_on_runs"]["9"]
    assert set(meta["rmse"]["validation"]) == {"cte", "he"}
    assert "--data" not in meta["command"] and "--samples 600" in meta["command"]
    # a second run reads the rendered features from the cache, and gives the same weights
    monkeypatch.setattr(train, "render_features", lambda *a, **k: pytest.fail("rendered again"))
    out2 = tmp_path / "again.pt"
    assert train.main(["--out", str(out2)] + argv[2:]) == 0
    assert "read 600 rendered train samples" in capsys.readouterr().out
    again = load_state_dict(out2, TinyTaxiNet())
    for a, b in zip(net.state_dict().values(), again.state_dict().values()):
        torch.testing.assert_close(a, b)
    # another recipe renders its training set again, but reuses the evaluation set
    calls.clear()
    monkeypatch.setattr(train, "render_features", fake_render)
    assert train.main(["--out", str(out2)] + argv[2:] + ["--weave-period", "30"]) == 0
    assert [c[0] for c in calls] == [600]


def test_command_reports_user_errors(tmp_path, monkeypatch, capsys):
    def no_device(*a, **k):
        raise UserError("the sapien-runway sensor needs a Vulkan device")

    monkeypatch.setattr(train, "render_features", no_device)
    assert train.main(["--out", str(tmp_path / "x.pt"), "--samples", "900"]) == 1
    assert "error: the sapien-runway sensor needs a Vulkan device" in capsys.readouterr().err
    assert not (tmp_path / "x.pt").exists()

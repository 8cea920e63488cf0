"""The tiny-taxinet policy: network shape, weights files (good and bad), law, controls, diagnostics."""

import pickle

import numpy as np
import pytest
import torch
from pydantic import ValidationError

from visreach.core.contracts import Action
from visreach.core.errors import UserError
from visreach.plugins.policies import tiny_taxinet
from visreach.plugins.policies.tiny_taxinet import TinyTaxiNet, TinyTaxiNetPolicy
from visreach.plugins.policies.tiny_taxinet.preprocess import preprocess

from taxinet_system import system


def policy(spec_dir, controls=("phi",), **config):
    config.setdefault("weights", "net.pt")
    return TinyTaxiNetPolicy(TinyTaxiNetPolicy.Config(**config), system(spec_dir, controls))


@pytest.fixture
def net(tmp_path):
    torch.manual_seed(0)
    n = TinyTaxiNet()
    torch.save(n.state_dict(), tmp_path / "net.pt")
    return n.eval()


def images(n=6, seed=0):
    return np.random.default_rng(seed).integers(0, 256, size=(n, 128, 256, 3), dtype=np.uint8)


def states(n=6):
    return np.column_stack([np.linspace(-5, 5, n), np.full(n, 120.0), np.linspace(-10, 10, n)])


def test_network_is_128_16_8_8_2_relu():
    n = TinyTaxiNet()
    linears = [m for m in n.modules() if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [(128, 16), (16, 8), (8, 8), (8, 2)]
    kinds = [type(m).__name__ for m in n.net]
    assert kinds == ["Linear", "ReLU", "Linear", "ReLU", "Linear", "ReLU", "Linear"]
    assert sum(p.numel() for p in n.parameters()) == 128 * 16 + 16 + 16 * 8 + 8 + 8 * 8 + 8 + 8 * 2 + 2
    assert n(torch.zeros(4, 128)).shape == (4, 2)


def test_weights_round_trip_and_default_gains(tmp_path, net):
    p = policy(tmp_path)
    obs = images()
    act = p.run(obs, states())
    assert isinstance(act, Action)
    with torch.no_grad():
        est = net(preprocess(obs)).double().numpy()
    np.testing.assert_allclose(act.diagnostics["cte"], est[:, 0], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(act.diagnostics["he"], est[:, 1], rtol=1e-6, atol=1e-6)
    assert act.controls.shape == (6, 1) and act.controls.dtype == np.float64
    np.testing.assert_allclose(act.controls[:, 0], -0.74 * est[:, 0] - 0.44 * est[:, 1], rtol=1e-6, atol=1e-6)
    assert p.diagnostics == TinyTaxiNetPolicy.diagnostics == ("cte", "he")
    assert set(act.diagnostics) == {"cte", "he"} and act.diagnostics["he"].shape == (6,)


def test_gains_law_and_batches(tmp_path, net):
    obs = images(10)
    base = policy(tmp_path).run(obs, states(10))
    est = np.column_stack([base.diagnostics["cte"], base.diagnostics["he"]])
    g = policy(tmp_path, gains={"cte": -1.0, "he": 0.5}, batch_size=3).run(obs, states(10))
    np.testing.assert_allclose(g.controls[:, 0], -est[:, 0] + 0.5 * est[:, 1], atol=1e-5)  # batch 3 vs 10: float32 rounding
    # a law may also use the true states and the parameters
    law = policy(tmp_path, law={"phi": "clip(-0.74 * cte - 0.44 * he, -10, 10) + 0 * px + v - L"})
    out = law.run(obs, states(10))
    np.testing.assert_allclose(out.controls[:, 0], np.clip(-0.74 * est[:, 0] - 0.44 * est[:, 1], -10, 10), atol=1e-9)
    np.testing.assert_allclose(out.diagnostics["cte"], est[:, 0])


def test_absolute_and_crop_config(tmp_path, net):
    other = tmp_path / "elsewhere"
    other.mkdir()
    p = TinyTaxiNetPolicy(
        TinyTaxiNetPolicy.Config(weights=str(tmp_path / "net.pt"), crop=(0, 0, 128, 64)), system(other)
    )
    obs = images(3)
    with torch.no_grad():
        want = net(preprocess(obs, crop=(0, 0, 128, 64))).numpy()
    np.testing.assert_allclose(p.run(obs, states(3)).diagnostics["cte"], want[:, 0], atol=1e-6)


def test_config_validation():
    with pytest.raises(ValidationError):
        TinyTaxiNetPolicy.Config(weights="a.pt", gains={"cte": -1, "he": -1}, law={"phi": "cte"})
    with pytest.raises(ValidationError):
        TinyTaxiNetPolicy.Config(weights="a.pt", wieghts="b.pt")
    with pytest.raises(ValidationError):
        TinyTaxiNetPolicy.Config(weights="a.pt", gains={"cte": -1, "heading": -1})
    with pytest.raises(ValidationError):
        TinyTaxiNetPolicy.Config(weights="a.pt", batch_size=0)
    with pytest.raises(ValidationError):
        TinyTaxiNetPolicy.Config()
    for bad in [(10, 0, 5, 20), (0, 0, 10, 0), (-1, 0, 10, 10), (0, 0, 10)]:
        with pytest.raises(ValidationError):
            TinyTaxiNetPolicy.Config(weights="a.pt", crop=bad)
    assert TinyTaxiNetPolicy.Config(weights="a.pt", crop=[0, 20, 256, 128]).crop == (0, 20, 256, 128)


# -- bad weights files: a UserError naming the file and the problem, never a torch traceback --------


def test_missing_weights(tmp_path):
    with pytest.raises(UserError) as e:
        policy(tmp_path, weights="models/nope.pt")
    assert str(tmp_path / "models" / "nope.pt") in str(e.value) and "does not exist" in str(e.value)


def test_directory_as_weights(tmp_path):
    (tmp_path / "models").mkdir()
    with pytest.raises(UserError, match="is not a file"):
        policy(tmp_path, weights="models")


def test_corrupt_weights(tmp_path, net):
    (tmp_path / "garbage.pt").write_bytes(b"\x00\x01 this is not a torch file" * 10)
    with pytest.raises(UserError) as e:
        policy(tmp_path, weights="garbage.pt")
    assert str(tmp_path / "garbage.pt") in str(e.value) and "cannot be read as torch weights" in str(e.value)
    data = (tmp_path / "net.pt").read_bytes()
    (tmp_path / "truncated.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(UserError, match=r"truncated\.pt cannot be read"):
        policy(tmp_path, weights="truncated.pt")
    (tmp_path / "empty.pt").write_bytes(b"")
    with pytest.raises(UserError, match=r"empty\.pt cannot be read"):
        policy(tmp_path, weights="empty.pt")


class Evil:
    def __reduce__(self):
        return (print, ("this must never run",))


def test_pickle_with_code_is_refused(tmp_path, capsys):
    with open(tmp_path / "evil.pt", "wb") as f:
        pickle.dump({"net.0.weight": Evil()}, f)
    with pytest.raises(UserError, match=r"evil\.pt cannot be read as torch weights"):
        policy(tmp_path, weights="evil.pt")
    assert "this must never run" not in capsys.readouterr().out


def test_mismatched_shapes(tmp_path):
    wide = torch.nn.Sequential(
        torch.nn.Linear(128, 32), torch.nn.ReLU(), torch.nn.Linear(32, 8), torch.nn.ReLU(),
        torch.nn.Linear(8, 8), torch.nn.ReLU(), torch.nn.Linear(8, 2),
    )
    torch.save({"net." + k: v for k, v in wide.state_dict().items()}, tmp_path / "wide.pt")
    with pytest.raises(UserError) as e:
        policy(tmp_path, weights="wide.pt")
    msg = str(e.value)
    assert str(tmp_path / "wide.pt") in msg and "does not match the TinyTaxiNet architecture" in msg
    assert "net.0.weight has shape [32, 128], expected [16, 128]" in msg


def test_mismatched_keys(tmp_path, net):
    sd = net.state_dict()
    torch.save({k.replace("net.", "layers."): v for k, v in sd.items()}, tmp_path / "renamed.pt")
    with pytest.raises(UserError) as e:
        policy(tmp_path, weights="renamed.pt")
    assert "missing net.0.weight" in str(e.value) and "unexpected layers.0.weight" in str(e.value)
    assert str(tmp_path / "renamed.pt") in str(e.value)


def test_not_a_state_dict(tmp_path, net):
    torch.save([v for v in net.state_dict().values()], tmp_path / "list.pt")
    with pytest.raises(UserError, match=r"list\.pt holds a list, not a state_dict"):
        policy(tmp_path, weights="list.pt")
    torch.save({"net.0.weight": 3}, tmp_path / "ints.pt")
    with pytest.raises(UserError, match=r"ints\.pt holds a dict, not a state_dict"):
        policy(tmp_path, weights="ints.pt")


def test_nan_weights(tmp_path, net):
    sd = net.state_dict()
    sd["net.4.bias"][0] = float("nan")
    torch.save(sd, tmp_path / "nan.pt")
    with pytest.raises(UserError, match=r"nan\.pt has non-finite values .* net\.4\.bias"):
        policy(tmp_path, weights="nan.pt")


def test_wrapped_state_dict_is_accepted(tmp_path, net):
    torch.save({"state_dict": net.state_dict(), "epoch": 3}, tmp_path / "ckpt.pt")
    act = policy(tmp_path, weights="ckpt.pt").run(images(2), states(2))
    assert act.controls.shape == (2, 1)


# -- the law --------------------------------------------------------------------------------------


def test_law_errors_name_the_control(tmp_path, net):
    with pytest.raises(UserError, match=r"'steer' is not a control of the system \(controls: phi\)"):
        policy(tmp_path, law={"steer": "-cte"})
    with pytest.raises(UserError, match=r"no expression for the control 'b'"):
        policy(tmp_path, controls=("a", "b"), law={"a": "-cte"})
    with pytest.raises(UserError, match=r"law\.phi.*syntax error"):
        policy(tmp_path, law={"phi": "-0.74 * cte +"})
    with pytest.raises(UserError, match=r"law\.phi.*unknown name 'cte_est'"):
        policy(tmp_path, law={"phi": "-0.74 * cte_est"})
    with pytest.raises(UserError, match=r"gains steer one control"):
        policy(tmp_path, controls=("a", "b"))


def test_controls_follow_system_order(tmp_path, net):
    obs = images(4)
    p = policy(tmp_path, controls=("a", "b", "c"), law={"c": "3 + 0 * cte", "a": "he", "b": "px + v"})
    act = p.run(obs, states(4))
    assert act.controls.shape == (4, 3)
    np.testing.assert_allclose(act.controls[:, 0], act.diagnostics["he"])
    np.testing.assert_allclose(act.controls[:, 1], states(4)[:, 0] + 5.0)
    np.testing.assert_allclose(act.controls[:, 2], 3.0)


def test_registered_by_hookimpl():
    got = []
    tiny_taxinet.register_policies(got.append)
    assert [d.load() for d in got] == [TinyTaxiNetPolicy] and got[0].name == TinyTaxiNetPolicy.name == "tiny-taxinet"
    assert hasattr(tiny_taxinet.register_policies, "visreach_impl")


def test_encode_once_act_per_state(tmp_path, net):
    """The engine encodes each image once and repeats the estimates for the states that share it."""
    p = policy(tmp_path, law={"phi": "-0.74 * cte - 0.44 * he + 0.1 * py"})
    obs = images(2)
    feats = p.encode(obs)
    assert feats.shape == (2, 2) and feats.dtype == np.float64
    with torch.no_grad():
        np.testing.assert_allclose(feats, net(preprocess(obs)).double().numpy(), atol=1e-6)
    rep = np.repeat(feats, 3, axis=0)
    st = np.column_stack([np.zeros(6), np.arange(6.0), np.zeros(6)])
    act = p.act(rep, st)
    np.testing.assert_allclose(act.controls[:, 0], -0.74 * rep[:, 0] - 0.44 * rep[:, 1] + 0.1 * st[:, 1])
    np.testing.assert_allclose(act.diagnostics["cte"], rep[:, 0])
    with pytest.raises(ValueError):
        p.act(obs, st)  # images are not estimates


def test_check_validates_without_building(tmp_path, net):
    cfg = TinyTaxiNetPolicy.Config(weights="net.pt")
    TinyTaxiNetPolicy.check(cfg, system(tmp_path))
    assert TinyTaxiNetPolicy.diagnostics_for(cfg) == ("cte", "he")
    with pytest.raises(UserError, match=r"^policy\.config\.weights: the weights file .*nope\.pt does not exist"):
        TinyTaxiNetPolicy.check(TinyTaxiNetPolicy.Config(weights="nope.pt"), system(tmp_path))
    with pytest.raises(UserError, match=r"^policy\.config\.law: 'psi' is not a control"):
        TinyTaxiNetPolicy.check(TinyTaxiNetPolicy.Config(weights="net.pt", law={"psi": "cte"}), system(tmp_path))
    from visreach.core.expr import ExpressionError

    with pytest.raises(ExpressionError) as e:
        TinyTaxiNetPolicy.check(TinyTaxiNetPolicy.Config(weights="net.pt", law={"phi": "cte +"}), system(tmp_path))
    assert e.value.where == "policy.config.law.phi"


def test_both_policies_register_through_pluggy():
    from visreach.core.registry import build_registry

    reg = build_registry(
        entry_points=False,
        builtins=("visreach.plugins.policies", "visreach.plugins.policies.tiny_taxinet"),
    )
    from visreach.plugins.policies.estimator import TorchEstimatorPolicy

    assert reg.get("policies", "tiny-taxinet").cls is TinyTaxiNetPolicy
    assert reg.get("policies", "torch-estimator").cls is TorchEstimatorPolicy


def test_validate_checks_weights_against_the_network_s_own_shapes():
    """`architecture.state_shapes` (what validate checks a file against, without torch) is the
    state_dict of the network verify builds."""
    from visreach.plugins.policies.tiny_taxinet.architecture import state_shapes
    from visreach.plugins.policies.tiny_taxinet.network import TinyTaxiNet

    assert {k: tuple(v.shape) for k, v in TinyTaxiNet().state_dict().items()} == state_shapes()


@pytest.mark.parametrize("shape, dtype, crop", [
    ((128, 256, 3), "uint8", None), ((32, 64, 1), "float32", (0, 0, 16, 16)), ((32, 64, 4), "uint8", None),
    ((3,), "float64", None), ((32, 64, 2), "uint8", None), ((32, 64, 3), "uint8", (0, 0, 80, 8)),
])
def test_validate_s_input_check_agrees_with_running_the_network(tmp_path, net, shape, dtype, crop):
    """validate checks the sensor's shape against the preprocessing without torch; it refuses exactly
    what running a dummy observation through the built policy refuses, with the same message."""
    config = TinyTaxiNetPolicy.Config(weights="net.pt", crop=crop)
    sys_ = system(tmp_path)

    def outcome(call):
        try:
            call()
            return None
        except UserError as exc:
            return str(exc)

    static = outcome(lambda: TinyTaxiNetPolicy.check_observation(config, sys_, shape, dtype))
    ran = outcome(lambda: TinyTaxiNetPolicy(config, sys_).encode(np.zeros((1, *shape), dtype=dtype)))
    assert static == ran
    assert (static is None) == (shape[-1] in (1, 3, 4) and len(shape) == 3 and crop != (0, 0, 80, 8))

"""The torch-estimator policy: a user's TorchScript network plus a spec-expression law."""

import numpy as np
import pytest
import torch
from pydantic import ValidationError

from visreach.core.errors import UserError
from visreach.plugins.policies.estimator import TorchEstimatorPolicy
from visreach.plugins.policies.tiny_taxinet import TinyTaxiNet, TinyTaxiNetPolicy

from taxinet_system import system

pytestmark = pytest.mark.filterwarnings("ignore:`torch.jit:DeprecationWarning")


class Affine(torch.nn.Module):
    """[B, 3] -> [B, 2]: (2 * x0 + x2, -x1), easy to check by hand."""

    def forward(self, x):
        return torch.stack([2 * x[:, 0] + x[:, 2], -x[:, 1]], dim=1)


@pytest.fixture
def affine(tmp_path):
    (tmp_path / "models").mkdir()
    torch.jit.save(torch.jit.script(Affine()), tmp_path / "models" / "affine.pt")
    return "models/affine.pt"


def make(tmp_path, controls=("phi",), **config):
    return TorchEstimatorPolicy(TorchEstimatorPolicy.Config(**config), system(tmp_path, controls))


def obs_states(n=5):
    obs = np.arange(n * 3, dtype=np.float64).reshape(n, 3)
    st = np.column_stack([np.linspace(-1, 1, n), np.full(n, 150.0), np.zeros(n)])
    return obs, st


def test_estimates_law_and_diagnostics(tmp_path, affine):
    p = make(tmp_path, model=affine, estimates=["cte", "he"], law={"phi": "-0.74 * cte - 0.44 * he"}, batch_size=2)
    obs, st = obs_states()
    act = p.run(obs, st)
    cte, he = 2 * obs[:, 0] + obs[:, 2], -obs[:, 1]
    np.testing.assert_allclose(act.diagnostics["cte"], cte)
    np.testing.assert_allclose(act.diagnostics["he"], he)
    np.testing.assert_allclose(act.controls[:, 0], -0.74 * cte - 0.44 * he)
    assert p.diagnostics == ("cte", "he")


def test_controls_in_system_order_with_states_and_parameters(tmp_path, affine):
    p = make(tmp_path, controls=("a", "b"), model=affine, estimates=["e1", "e2"],
             law={"b": "e1 - px", "a": "v * e2 + 1"})
    obs, st = obs_states()
    act = p.run(obs, st)
    np.testing.assert_allclose(act.controls[:, 0], 5.0 * -obs[:, 1] + 1)
    np.testing.assert_allclose(act.controls[:, 1], 2 * obs[:, 0] + obs[:, 2] - st[:, 0])


def test_law_errors(tmp_path, affine):
    base = dict(model=affine, estimates=["cte", "he"])
    with pytest.raises(UserError, match=r"'psi' is not a control of the system"):
        make(tmp_path, law={"phi": "cte", "psi": "he"}, **base)
    with pytest.raises(UserError, match=r"no expression for the control 'phi'"):
        make(tmp_path, law={}, **base)
    with pytest.raises(UserError, match=r"law\.phi.*unknown name 'x'"):
        make(tmp_path, law={"phi": "x"}, **base)
    with pytest.raises(UserError, match=r"law\.phi.*__class__.*not allowed"):
        make(tmp_path, law={"phi": "cte.__class__"}, **base)
    with pytest.raises(UserError, match=r"estimate 'px' has the name of a state"):
        make(tmp_path, model=affine, estimates=["px", "he"], law={"phi": "he"})
    with pytest.raises(UserError, match=r"repeat a name"):
        make(tmp_path, model=affine, estimates=["he", "he"], law={"phi": "he"})
    with pytest.raises(UserError, match=r"'2x' is not a valid name"):
        make(tmp_path, model=affine, estimates=["2x", "he"], law={"phi": "he"})


def test_output_count_mismatch(tmp_path, affine):
    p = make(tmp_path, model=affine, estimates=["only"], law={"phi": "only"})
    with pytest.raises(UserError, match=r"returned shape \[5, 2\] .* expected \[5, 1\] for the estimates \['only'\]"):
        p.run(*obs_states())


def test_network_failure_is_user_error(tmp_path, affine):
    p = make(tmp_path, model=affine, estimates=["a", "b"], law={"phi": "a"})
    with pytest.raises(UserError, match=r"failed on input of shape \[4, 1\]"):
        p.run(np.zeros((4, 1)), obs_states(4)[1])


def test_bad_model_files(tmp_path, affine):
    with pytest.raises(UserError) as e:
        make(tmp_path, model="models/missing.pt", estimates=["a"], law={"phi": "a"})
    assert str(tmp_path / "models" / "missing.pt") in str(e.value)
    torch.save(TinyTaxiNet().state_dict(), tmp_path / "sd.pt")
    with pytest.raises(UserError, match=r"sd\.pt is not a TorchScript archive but a pickle.*built-in architecture"):
        make(tmp_path, model="sd.pt", estimates=["a"], law={"phi": "a"})
    (tmp_path / "junk.pt").write_bytes(b"junk")
    with pytest.raises(UserError, match=r"junk\.pt is not a TorchScript archive"):
        make(tmp_path, model="junk.pt", estimates=["a"], law={"phi": "a"})


def test_tiny_taxinet_preprocess_shares_the_policy(tmp_path):
    torch.manual_seed(3)
    net = TinyTaxiNet().eval()
    torch.save(net.state_dict(), tmp_path / "w.pt")
    torch.jit.save(torch.jit.script(net), tmp_path / "ts.pt")
    imgs = np.random.default_rng(0).integers(0, 256, size=(4, 150, 300, 3), dtype=np.uint8)
    st = obs_states(4)[1]
    crop = (10, 20, 290, 140)
    a = make(tmp_path, model="ts.pt", preprocess="tiny-taxinet", crop=crop, estimates=["cte", "he"],
             law={"phi": "-0.74 * cte - 0.44 * he"}).run(imgs, st)
    b = TinyTaxiNetPolicy(TinyTaxiNetPolicy.Config(weights="w.pt", crop=crop), system(tmp_path)).run(imgs, st)
    np.testing.assert_allclose(a.controls, b.controls, atol=1e-6)
    np.testing.assert_allclose(a.diagnostics["he"], b.diagnostics["he"], atol=1e-6)


def test_config_validation(tmp_path):
    with pytest.raises(ValidationError):
        TorchEstimatorPolicy.Config(model="m.pt", estimates=[], law={"phi": "0"})
    with pytest.raises(ValidationError):
        TorchEstimatorPolicy.Config(model="m.pt", estimates=["a"], law={"phi": "a"}, preprocess="resnet")
    with pytest.raises(UserError, match="crop needs an image preprocessing"):
        torch.jit.save(torch.jit.script(Affine()), tmp_path / "a.pt")
        make(tmp_path, model="a.pt", estimates=["a", "b"], law={"phi": "a"}, crop=(0, 0, 2, 2))
    with pytest.raises(UserError, match="torch device"):
        make(tmp_path, model="a.pt", estimates=["a", "b"], law={"phi": "a"}, device="nosuchdevice")


def test_registered_by_hookimpl():
    from visreach.plugins import policies

    got = []
    policies.register_policies(got.append)
    assert [d.load() for d in got] == [TorchEstimatorPolicy] and got[0].name == TorchEstimatorPolicy.name == "torch-estimator"


def test_exported_program_model(tmp_path):
    from torch.export import Dim, export

    program = export(Affine(), (torch.zeros(4, 3),), dynamic_shapes={"x": {0: Dim("batch")}})
    torch.export.save(program, tmp_path / "affine.pt2")
    p = make(tmp_path, model="affine.pt2", estimates=["cte", "he"], law={"phi": "cte + he"}, batch_size=3)
    obs, st = obs_states(5)
    np.testing.assert_allclose(p.run(obs, st).controls[:, 0], 2 * obs[:, 0] + obs[:, 2] - obs[:, 1])
    (tmp_path / "bad.pt2").write_bytes(b"not an archive")
    with pytest.raises(UserError, match=r"bad\.pt2 is not an exported program"):
        make(tmp_path, model="bad.pt2", estimates=["a"], law={"phi": "a"})

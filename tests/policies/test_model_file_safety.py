"""Model files that would run code when read are refused by `validate` and `verify`, and the code
never runs (issue 17). Every malicious file is generated here, at test time: its payload writes a
marker file, and each test checks first that the payload is live, then that visreach never lets
it run."""

from __future__ import annotations

import io
import json
import pickle
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest
import sympy
import torch

from visreach.cli.main import main
from visreach.core.contracts import System
from visreach.core.errors import UserError
from visreach.plugins.policies.estimator import TorchEstimatorPolicy
from visreach.plugins.policies.estimator.pt2 import inspect_pt2

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::UserWarning")

SPEC = """\
visreach: 1
name: crafted-model
system:
  states:
    px:    {{range: [-11, 11], points: 11}}
    py:    {{range: [100, 250], points: 3}}
    theta: {{range: [-30, 30], points: 11}}
  controls: {{phi: {{}}}}
  parameters: {{v: 5.0, L: 5.0}}
  dynamics:
    px:    v * sin(radians(theta))
    py:    v * cos(radians(theta))
    theta: degrees(v / L * tan(radians(phi)))
sensor: {{type: state}}
policy:
{policy}
failure: abs(px) >= 10
analysis:
  type: brt
  horizon: 1.0
  solver: {{type: levelset, config: {{accuracy: low}}}}
"""
TORCH_ESTIMATOR = '  type: torch-estimator\n  config: {{model: {file}, estimates: [a], law: {{phi: "-0.74 * a - 0.44 * theta"}}}}'
TINY_TAXINET = "  type: tiny-taxinet\n  config: {{weights: {file}}}"


class Payload:
    """Unpickling this runs `exec`, which writes the marker file."""

    def __init__(self, marker: Path):
        self.code = f"open({str(marker)!r}, 'w').write('code ran')"

    def __reduce__(self):
        return (exec, (self.code,))


def payload_bytes(marker: Path) -> bytes:
    buffer = io.BytesIO()
    torch.save(Payload(marker), buffer)
    data = buffer.getvalue()
    torch.load(io.BytesIO(data), weights_only=False)  # live: it runs when unpickled the way torch.export.load does
    assert marker.read_text() == "code ran"
    marker.unlink()
    return data


class Net(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.fc = torch.nn.Linear(3, 1)

    def forward(self, x):
        return self.fc(x)


def exported(path: Path) -> Path:
    program = torch.export.export(Net(), (torch.zeros(4, 3),), dynamic_shapes=({0: torch.export.Dim("batch")},))
    torch.export.save(program, str(path))
    return path


def rewrite(src: Path, dst: Path, edit) -> Path:
    """Copy the zip archive `src` to `dst`, passing each entry's (name relative to the root, bytes)
    through `edit`, which returns the new bytes."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_STORED) as zout:
        for info in zin.infolist():
            root, inner = info.filename.split("/", 1)
            zout.writestr(info.filename, edit(inner, zin.read(info)))
    return dst


def pickled_weight(clean: Path, dst: Path, marker: Path) -> Path:
    """The weight fc.weight stored 'as a pickle': torch.export.load unpickles it with weights_only=False."""
    evil = payload_bytes(marker)
    with zipfile.ZipFile(clean) as zf:
        config_name = next(n for n in zf.namelist() if n.endswith("_weights_config.json"))
        config = json.loads(zf.read(config_name))
    config["config"]["fc.weight"]["use_pickle"] = True
    weight_file = "data/weights/" + config["config"]["fc.weight"]["path_name"]

    def edit(name, data):
        if name.endswith("_weights_config.json"):
            return json.dumps(config).encode()
        return evil if name == weight_file else data

    return rewrite(clean, dst, edit)


def evaluated_expression(clean: Path, dst: Path, marker: Path) -> Path:
    """A symbolic shape expression that is Python code: torch's deserializer hands it to sympify."""
    code = f"__import__('builtins').exec({Payload(marker).code!r}) or Symbol('s0')"
    sympy.sympify(code)  # live: sympify evaluates it
    assert marker.exists()
    marker.unlink()

    def edit(name, data):
        if name.startswith("models/") and name.endswith(".json"):
            text = data.decode()
            replaced = re.sub(r'"expr_str": "[^"]*"', json.dumps({"expr_str": code})[1:-1], text, count=1)
            assert replaced != text
            return replaced.encode()
        return data

    return rewrite(clean, dst, edit)


def guard_code(clean: Path, dst: Path, marker: Path) -> Path:
    """Guard code is compiled into a Python function by ExportedProgram.module()."""

    def edit(name, data):
        if name.startswith("models/") and name.endswith(".json"):
            graph = json.loads(data)
            graph["guards_code"] = [f"__import__('builtins').exec({Payload(marker).code!r}) is None"]
            return json.dumps(graph).encode()
        return data

    return rewrite(clean, dst, edit)


def foreign_target(clean: Path, dst: Path, marker: Path) -> Path:
    """A call target that names a Python function reachable from torch, not a torch operator."""

    def edit(name, data):
        if name.startswith("models/") and name.endswith(".json"):
            return data.replace(b'"torch.ops.aten.linear.default"', b'"torch.serialization.os.system"')
        return data

    return rewrite(clean, dst, edit)


CRAFTED_PT2 = {
    "pickled-weight": (pickled_weight, "stored as a pickle"),
    "evaluated-expression": (evaluated_expression, "not plain arithmetic"),
    "guard-code": (guard_code, "not a comparison of sizes"),
    "foreign-call-target": (foreign_target, "not a torch operator"),
}


def run_cli(capsys, *args) -> tuple[int, str]:
    with pytest.raises(SystemExit) as info:
        main([str(a) for a in args])
    return info.value.code, capsys.readouterr().err


def validate_and_verify_refuse(tmp_path, capsys, policy: str, marker: Path, expected: str) -> None:
    spec = tmp_path / "spec.yaml"
    spec.write_text(SPEC.format(policy=policy))
    for command in (["validate", spec], ["verify", spec, "--out", tmp_path / "out", "--workers", "1", "--quiet"]):
        code, err = run_cli(capsys, *command)
        assert code == 1, err
        assert "Traceback" not in err
        assert re.search(expected, err), f"{expected!r} not in:\n{err}"
        assert not marker.exists(), f"{command[0]} ran the model file's code"
    assert not (tmp_path / "out" / "results.h5").exists()


def test_a_clean_exported_program_passes_the_inspection_and_loads(tmp_path):
    clean = exported(tmp_path / "clean.pt2")
    inspect_pt2(clean)
    copy = rewrite(clean, tmp_path / "copy.pt2", lambda name, data: data)  # the rewriting keeps it loadable
    inspect_pt2(copy)
    system = System(states=("px", "py", "theta"), controls=("phi",), parameters={}, dynamics={}, spec_dir=tmp_path,
                    depends_on=("px", "py", "theta"))
    policy = TorchEstimatorPolicy(
        TorchEstimatorPolicy.Config(model="copy.pt2", estimates=["a"], law={"phi": "a"}), system
    )
    assert policy.encode(torch.zeros(2, 3).numpy()).shape == (2, 1)


@pytest.mark.parametrize("kind", list(CRAFTED_PT2))
def test_crafted_exported_program_is_refused_and_runs_nothing(tmp_path, capsys, kind):
    make, why = CRAFTED_PT2[kind]
    marker = tmp_path / "marker"
    evil = make(exported(tmp_path / "clean.pt2"), tmp_path / "evil.pt2", marker)
    with pytest.raises(UserError, match=why):
        inspect_pt2(evil)
    validate_and_verify_refuse(
        tmp_path, capsys, TORCH_ESTIMATOR.format(file="evil.pt2"), marker, r"policy.config.model: .*evil\.pt2 is refused: .*" + why
    )


def test_a_pickled_network_is_refused_as_a_model_and_as_weights(tmp_path, capsys):
    marker = tmp_path / "marker"
    (tmp_path / "evil.pt").write_bytes(payload_bytes(marker))
    validate_and_verify_refuse(
        tmp_path, capsys, TORCH_ESTIMATOR.format(file="evil.pt"), marker, r"evil\.pt is not a TorchScript archive but a pickle"
    )
    validate_and_verify_refuse(
        tmp_path, capsys, TINY_TAXINET.format(file="evil.pt"), marker, r"evil\.pt cannot be read as torch weights: it holds objects other than tensors"
    )
    # a plain pickle, not torch's zip format, is refused the same way
    (tmp_path / "raw.pt").write_bytes(pickle.dumps(Payload(marker)))
    validate_and_verify_refuse(tmp_path, capsys, TINY_TAXINET.format(file="raw.pt"), marker, r"raw\.pt cannot be read as torch weights")
    validate_and_verify_refuse(tmp_path, capsys, TORCH_ESTIMATOR.format(file="raw.pt"), marker, r"raw\.pt is not a TorchScript archive")


def test_weights_check_without_torch_accepts_what_a_weights_only_load_accepts(tmp_path):
    """validate reads a state_dict with its own unpickler, without torch: it accepts the files
    torch.load(weights_only=True) accepts, sees their values (NaN in any float type), and refuses any
    other name in the pickle, naming the file and the name, before anything runs."""
    from visreach.plugins.policies.estimator.weights import check_weights
    from visreach.plugins.policies.tiny_taxinet.architecture import state_shapes
    from visreach.plugins.policies.tiny_taxinet.network import TinyTaxiNet

    what = "policy.config.weights: the weights file"
    state = TinyTaxiNet().state_dict()
    for dtype in (torch.float32, torch.float16, torch.bfloat16, torch.float64):
        cast = {k: v.to(dtype).clone() for k, v in state.items()}
        torch.save(cast, tmp_path / "ok.pt")
        torch.load(tmp_path / "ok.pt", weights_only=True)
        assert check_weights(tmp_path / "ok.pt", state_shapes(), "TinyTaxiNet", what)
        cast["net.2.weight"] = cast["net.2.weight"].t()[:3, :4].t()  # a strided view, 3 x 4 of the 8 x 16
        cast["net.2.weight"][1, 2] = float("nan")
        torch.save(cast, tmp_path / "nan.pt")
        with pytest.raises(UserError, match=r"nan\.pt does not match .* net\.2\.weight has shape \[4, 3\]"):
            check_weights(tmp_path / "nan.pt", state_shapes(), "TinyTaxiNet", what)
        cast["net.2.weight"] = torch.full((8, 16), float("nan"), dtype=dtype)
        torch.save(cast, tmp_path / "nan.pt")
        with pytest.raises(UserError, match=r"nan\.pt has non-finite values \(NaN or inf\) in net\.2\.weight"):
            check_weights(tmp_path / "nan.pt", state_shapes(), "TinyTaxiNet", what)

    marker = tmp_path / "marker"
    torch.save({**state, "net.0.bias": Payload(marker)}, tmp_path / "evil.pt")
    with pytest.raises(pickle.UnpicklingError):
        torch.load(tmp_path / "evil.pt", weights_only=True)  # torch refuses it too
    with pytest.raises(UserError, match=r"evil\.pt cannot be read as torch weights: it holds objects other than "
                                        r"tensors \((__builtin__|builtins)\.exec\)"):
        check_weights(tmp_path / "evil.pt", state_shapes(), "TinyTaxiNet", what)
    assert not marker.exists()
    # a storage that does not hold the tensor it is said to
    torch.save(state, tmp_path / "short.pt")
    rewrite(tmp_path / "short.pt", tmp_path / "cut.pt", lambda name, data: data[:8] if name == "data/0" else data)
    with pytest.raises(UserError, match=r"cut\.pt cannot be read as torch weights: it holds .*reaches past its storage"):
        check_weights(tmp_path / "cut.pt", state_shapes(), "TinyTaxiNet", what)
    # not a zip archive: left to torch (its legacy format), which refuses this one
    (tmp_path / "raw.pt").write_bytes(pickle.dumps(Payload(marker)))
    assert not check_weights(tmp_path / "raw.pt", state_shapes(), "TinyTaxiNet", what)
    assert not marker.exists()


def test_validate_loads_no_torchscript(tmp_path, monkeypatch):
    """validate checks a TorchScript file's format only: torch.jit.load is never called."""
    torch.jit.save(torch.jit.script(Net()), tmp_path / "net.pt")
    system = System(states=("px", "py", "theta"), controls=("phi",), parameters={}, dynamics={}, spec_dir=tmp_path,
                    depends_on=("px", "py", "theta"))
    config = TorchEstimatorPolicy.Config(model="net.pt", estimates=["a"], law={"phi": "a"})

    def refuse(*args, **kwargs):
        raise AssertionError("validate loaded the TorchScript model")

    monkeypatch.setattr(torch.jit, "load", refuse)
    monkeypatch.setattr(torch.export, "load", refuse)
    TorchEstimatorPolicy.check(config, system)
    with pytest.raises(UserError, match="validate loaded"):
        TorchEstimatorPolicy(config, system)  # building the policy (verify) does load it


def test_safetensors_weights_load_like_a_state_dict(tmp_path):
    from safetensors.torch import save_file

    from visreach.plugins.policies.tiny_taxinet import TinyTaxiNet, TinyTaxiNetPolicy

    net = TinyTaxiNet()
    torch.save(net.state_dict(), tmp_path / "w.pt")
    save_file(net.state_dict(), str(tmp_path / "w.safetensors"))
    system = System(states=("px", "py", "theta"), controls=("phi",), parameters={}, dynamics={}, spec_dir=tmp_path,
                    depends_on=("px", "py", "theta"))
    images = torch.randint(0, 256, (3, 128, 256, 3), dtype=torch.uint8).numpy()
    states = torch.zeros(3, 3).numpy()
    a, b = (TinyTaxiNetPolicy(TinyTaxiNetPolicy.Config(weights=w), system).run(images, states) for w in ("w.pt", "w.safetensors"))
    assert (a.controls == b.controls).all() and a.controls.std() > 0
    (tmp_path / "bad.safetensors").write_bytes(b"not safetensors")
    with pytest.raises(UserError, match=r"bad\.safetensors cannot be read as a safetensors file"):
        TinyTaxiNetPolicy.check(TinyTaxiNetPolicy.Config(weights="bad.safetensors"), system)


class ConvBN(torch.nn.Module):
    """Parameters, buffers, a lifted constant tensor and a reshape by the symbolic batch size."""

    def __init__(self):
        super().__init__()
        self.conv = torch.nn.Conv2d(3, 4, 3)
        self.bn = torch.nn.BatchNorm2d(4)
        self.register_buffer("gain", torch.full((1,), 0.5))
        self.fc = torch.nn.Linear(4, 1)

    def forward(self, x):
        y = self.bn(self.conv(x)).relu()
        y = y.view(y.shape[0], 4, -1).mean(-1) * self.gain + torch.tensor([0.5, 1.0]).sum()
        return self.fc(y)


class SymbolicArithmetic(torch.nn.Module):
    """Shape arithmetic on the batch size: _operator targets and compound shape expressions."""

    def forward(self, x):
        n = x.shape[0]
        return (x.reshape(n, -1).sum(1) / (n + 1))[:, None]


@pytest.mark.parametrize("net, example", [(ConvBN(), torch.zeros(2, 3, 8, 8)), (SymbolicArithmetic(), torch.zeros(3, 5))],
                         ids=["conv-batchnorm-constants", "symbolic-arithmetic"])
def test_ordinary_exported_programs_pass_the_inspection(tmp_path, net, example):
    program = torch.export.export(net.eval(), (example,), dynamic_shapes=({0: torch.export.Dim("batch", min=2, max=4096)},))
    torch.export.save(program, str(tmp_path / "net.pt2"))
    inspect_pt2(tmp_path / "net.pt2")
    system = System(states=("px", "py", "theta"), controls=("phi",), parameters={}, dynamics={}, spec_dir=tmp_path,
                    depends_on=("px", "py", "theta"))
    policy = TorchEstimatorPolicy(TorchEstimatorPolicy.Config(model="net.pt2", estimates=["a"], law={"phi": "a"}), system)
    observations = torch.rand((4, *example.shape[1:])).numpy()
    with torch.no_grad():
        expected = net(torch.from_numpy(observations)).double().numpy()
    np.testing.assert_allclose(policy.encode(observations), expected, rtol=1e-5, atol=1e-6)

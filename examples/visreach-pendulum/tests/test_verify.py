"""specs/pendulum.yaml end to end through the `visreach` command, on a small grid."""

import json
from pathlib import Path

import h5py
import numpy as np

SPEC = Path(__file__).resolve().parents[1] / "specs" / "pendulum.yaml"


def test_verify_the_spec_on_a_small_grid(tmp_path, visreach_cli):
    out = tmp_path / "run"
    res = visreach_cli("verify", str(SPEC), "--out", str(out), "--workers", "1", "--quiet",
                       "--set", "system.states.theta.points=21", "--set", "system.states.omega.points=21",
                       plugins="pendulum")
    assert res.returncode == 0, res.stdout + res.stderr
    summary = json.loads((out / "summary.json").read_text())
    variants = summary["variants"]
    assert set(variants) == {"nominal", "ideal", "glare"}
    assert variants["nominal"]["plugins"]["sensor"]["source"] == "visreach-pendulum (entry point pendulum)"
    assert variants["nominal"]["plugins"]["dynamics"]["name"] == "pendulum"
    with h5py.File(out / "results.h5") as fh:
        for name in variants:
            tube, target = fh[f"{name}/tube"][...], fh[f"{name}/target"][...]
            assert tube.shape == (21, 21)
            assert tube[target <= 0].all()          # the failure set fails
            assert 0.2 < tube.mean() < 0.95         # and so do some states outside it, but not all
        theta_est = fh["nominal/diagnostics/theta_est"][...]
        theta = fh["nominal/sample_grid/theta"][...]
        assert np.abs(theta_est - theta[:, None]).max() < 0.01   # the camera reads the angle well
    glare, nominal = variants["glare"]["tube_volume_fraction"], variants["nominal"]["tube_volume_fraction"]
    assert glare > nominal                          # the glare spot makes more states fail
    assert (out / "slices").is_dir()
    # the policy declares that theta_est estimates theta, so the report maps the estimate's error
    report = json.loads((out / "report.json").read_text())
    assert {e["variant"] for e in report["error_maps"]} == {"nominal", "glare"}


def test_a_misspelt_camera_key_is_a_spec_error_with_its_place(tmp_path, visreach_cli):
    spec = tmp_path / "bad.yaml"
    spec.write_text(SPEC.read_text().replace("config: {size: 32}", "config: {sise: 32}"))
    res = visreach_cli("validate", spec, plugins="pendulum")
    assert res.returncode == 1
    assert "sensor.config.sise" in res.stderr and "unknown key" in res.stderr


def test_without_the_entry_point_the_plugins_are_unknown(visreach_cli):
    res = visreach_cli("validate", SPEC, plugins="")
    assert res.returncode == 1 and "no sensor plugin named 'pendulum-camera'" in res.stderr


def test_the_registry_lists_the_three_plugins(visreach_registry):
    registry = visreach_registry("pendulum")
    ours = {(r.kind, r.name) for r in registry if r.source.startswith("visreach-pendulum")}
    assert ours == {("dynamics", "pendulum"), ("sensors", "pendulum-camera"), ("policies", "pendulum-moments")}
    assert not registry.broken


def test_the_json_schema_describes_these_configs(visreach_cli):
    """`visreach schema` files each plugin's nested config models under the plugin's own prefix."""
    res = visreach_cli("schema", plugins="pendulum")
    assert res.returncode == 0, res.stderr
    defs = json.loads(res.stdout)["$defs"]
    assert set(defs["policies.pendulum-moments.MomentsGains"]["properties"]) == {"angle", "rate"}
    assert set(defs["sensors.pendulum-camera.PendulumGlare"]["properties"]) == {"x", "y", "radius", "level"}
    sensors = {o["title"]: o for o in defs["SensorChoice"]["anyOf"]}
    camera = sensors["pendulum-camera"]["properties"]["config"]
    assert camera["properties"]["size"]["description"] == "image width and height in pixels"

"""specs/pendulum.yaml end to end through the `visreach` command, on a small grid."""

import json
import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np

from conftest import SPEC


def visreach(*args, plugins="pendulum", cwd=None):
    exe = Path(sys.executable).with_name("visreach")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "visreach.core.cli"]
    env = dict(os.environ, VISREACH_PLUGINS=plugins)
    return subprocess.run(cmd + list(args), env=env, capture_output=True, text=True, cwd=cwd, timeout=900)


def test_verify_the_spec_on_a_small_grid(tmp_path):
    out = tmp_path / "run"
    res = visreach("verify", str(SPEC), "--out", str(out), "--workers", "1", "--quiet",
                   "--set", "system.states.theta.points=21", "--set", "system.states.omega.points=21")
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


def test_a_misspelt_camera_key_is_a_spec_error_with_its_place(tmp_path):
    spec = tmp_path / "bad.yaml"
    spec.write_text(SPEC.read_text().replace("config: {size: 32}", "config: {sise: 32}"))
    res = visreach("validate", str(spec))
    assert res.returncode == 1
    assert "sensor.config.sise" in res.stderr and "unknown key" in res.stderr


def test_without_the_entry_point_the_plugins_are_unknown():
    res = visreach("validate", str(SPEC), plugins="")
    assert res.returncode == 1 and "no sensor plugin named 'pendulum-camera'" in res.stderr

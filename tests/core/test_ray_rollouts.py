"""Rollouts on a real two-node Ray cluster on this machine (the cluster of test_ray_cluster.py): the
camera spec's certificate and the report's agreement, with the real renderer and TinyTaxiNet, the
same as in this process. A chunk (certify) or a variant's sample (agreement) is one task, rolled out
in one batch as it is here, so the outcomes are the same bit for bit.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

ray = pytest.importorskip("ray", reason="Ray is the optional executor: pip install 'visreach[ray]'")
pytest.importorskip("sapien", reason="the rendering sensor needs the render extra")

from test_ray_cluster import _cli, fresh_token, two_nodes  # noqa: E402,F401 - the token fixture, the CLI, the cluster

from visreach.analysis.agreement import measure  # noqa: E402
from visreach.analysis.certify import Options, certify  # noqa: E402
from visreach.analysis.data import from_h5  # noqa: E402
from visreach.analysis.failures import Loops  # noqa: E402
from visreach.api import verify  # noqa: E402
from visreach.core.loader import load_spec  # noqa: E402
from visreach.core.sampling import RayExecutor  # noqa: E402
from visreach.report.context import build_context  # noqa: E402

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
SPEC = ROOT / "specs" / "taxinet.yaml"
# the camera spec on a coarse grid sampled uniformly on it (147 renders), over 0.5 s (5 frames a rollout)
SETS = ["system.states.px.points=7", "system.states.py.points=3", "system.states.theta.points=7",
        "analysis.sampling.mode=uniform", "analysis.sample_points={}", "analysis.horizon=0.5",
        "report.agreement.states=6"]
VARIANTS = ["nominal", "ideal"]  # the camera and a state sensor: two closed loops on one set of workers
# epsilon 0.1 at confidence 0.99: N = 44, one chunk of 64 a variant, so two tasks
CERTIFY = {"epsilon": 0.1, "confidence": 0.99, "tube_samples": 0, "band_samples": 0}


@pytest.fixture(scope="module")
def cluster():
    """One two-node cluster for the module (as test_ray_cluster.py's, which starts one a test): a start
    costs tens of seconds on a loaded machine."""
    with two_nodes() as c:
        yield c


@pytest.fixture(scope="module")
def camera_run(tmp_path_factory):
    """A verified run of the coarse camera spec (local): (loaded, run folder)."""
    loaded = load_spec(SPEC, SETS)
    out = tmp_path_factory.mktemp("ray-rollouts") / "run"
    verify(loaded, out, workers=1, variants=VARIANTS, report=False, log=lambda m: None)
    return loaded, out


def _stores(run: Path) -> dict:
    out = {}
    for path in sorted((run / "certify").glob("*.npz")):
        with np.load(path) as z:
            out[path.name] = {k: z[k] for k in ("key", "x0", "failed", "failure_time", "done", "renders")}
    return out


def _certified(run: Path) -> dict:
    with h5py.File(run / "results.h5") as fh:
        return {v: fh[f"{v}/certified"][...] for v in VARIANTS}


def _without_timings(certs: dict) -> dict:
    return {k: {f: x for f, x in c.items() if f != "rollout_seconds"} for k, c in certs.items()}


def test_certify_on_two_nodes_gives_the_local_certificate(cluster, camera_run):
    loaded, run = camera_run
    sets = [a for s in SETS for a in ("--set", s)]
    cmd = ["certify", str(SPEC), "--run", str(run), *sets, "--epsilon", "0.1", "--confidence", "0.99",
           "--tube-samples", "0", "--band-samples", "0", "--no-report",
           "--executor", "ray", "--address", cluster.address, "--workers", "2"]
    proc = _cli(cmd, cluster.env)
    text, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, text
    assert f"with 2 worker(s) on Ray at {cluster.address}" in text, text
    remote = json.loads((run / "certify" / "certificate.json").read_text())
    remote_stores, remote_cert = _stores(run), _certified(run)
    shutil.rmtree(run / "certify")  # the local run below rolls everything out again, in this process

    datas = from_h5(run, loaded)
    local = certify(loaded, datas, run, VARIANTS, Options(**CERTIFY), workers=1, log=lambda m: None,
                    spec_arg=str(SPEC))
    # rolled out, not read back: a chunk a variant, each rendered or observed
    assert sorted(remote_stores) == ["ideal-safe.npz", "nominal-safe.npz"]
    assert all(s["done"].all() and (s["renders"] > 0).all() for s in remote_stores.values())
    assert _without_timings(remote) == _without_timings(local)
    assert remote["nominal"]["renders"] > 0 and remote["nominal"]["samples"] == 44
    for name, store in _stores(run).items():
        for k, a in store.items():
            np.testing.assert_array_equal(remote_stores[name][k], a, err_msg=f"{name}: {k}")
    for v, a in _certified(run).items():
        np.testing.assert_array_equal(remote_cert[v], a)


def test_the_reports_agreement_and_confirmation_on_two_nodes_are_the_local_ones(cluster, camera_run):
    from visreach.analysis.confirm import confirm_modes
    from visreach.analysis.failures import FailureSet, find_modes

    loaded, run = camera_run
    datas = from_h5(run, loaded)
    logs = []
    ex = RayExecutor(workers=2, address=cluster.address, log=logs.append)
    # the report's context: this coarse run has no failure mode to confirm, so its rollouts are the
    # agreement's, a task a variant
    ctx = build_context(loaded, datas, run, log=logs.append, executor=ex)
    assert any("agreement of the nominal, ideal tube(s)" in m and f"on Ray at {cluster.address}" in m
               for m in logs), logs
    assert not any("agreement" in n for n in ctx.notes), ctx.notes
    assert ctx.renders > 0 and len(ex.placements) >= 1, ex.placements
    loops = Loops(datas)
    try:
        local = {name: measure(d, loops.get(name), 6, 0) for name, d in datas.items()}
    finally:
        loops.close()
    assert {k: a.to_json() for k, a in ctx.agreement.items()} == {k: a.to_json() for k, a in local.items()}
    assert ctx.agreement["nominal"].states == 6

    # A set posed as vision-induced (states outside both tubes, as test_confirm.py poses one): its
    # modes' rollouts on the cluster, round by round, are the local ones, frames and all.
    safe = ~datas["nominal"].tube & ~datas["ideal"].tube

    def posed():
        fs = FailureSet("vision:nominal", "vision", "nominal", "ideal", "posed", safe, datas["nominal"].grid)
        find_modes(fs)
        return fs

    remote, local = posed(), posed()
    assert remote.modes
    logs.clear()
    made = confirm_modes([remote], datas, Loops(datas), tries=2, log=logs.append, executor=ex)
    assert made > 0 and any(f"on Ray at {cluster.address}" in m for m in logs), logs
    loops = Loops(datas)
    try:
        confirm_modes([local], datas, loops, tries=2, log=lambda m: None)
        assert made == loops.renders()  # the same batches rendered
    finally:
        loops.close()
    assert {k: c.to_json() for k, c in remote.confirmations.items()} == \
        {k: c.to_json() for k, c in local.confirmations.items()}
    for mode, shown in local.trajectories.items():
        for v, t in shown.items():
            r = remote.trajectories[mode][v]
            np.testing.assert_array_equal(r.states, t.states)
            np.testing.assert_array_equal(r.controls, t.controls)
            assert [f for f, _ in r.frames] == [f for f, _ in t.frames] and (len(t.frames) > 0 or v == "ideal")
            for (_, a), (_, b) in zip(r.frames, t.frames):
                np.testing.assert_array_equal(a, b)

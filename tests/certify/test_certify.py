"""certify end to end on tiny closed loops with known answers (certify_systems.py): real rollouts,
real results.h5 files, the CLI as a user runs it."""

import json
import math
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest
from certify_systems import BRAT, BRAT_FAILS_FROM, BRT, BRT_FAILS_FROM, certified, in_band, solved
from scipy import stats

from visreach.analysis import certify_rollouts
from visreach.analysis.certify_rollouts import CHUNK
from visreach.core.errors import UserError


@pytest.fixture(scope="module")
def brt_run(tmp_path_factory):
    return solved(tmp_path_factory.mktemp("brt"), BRT)


def test_the_correction_removes_the_region_the_grid_stepped_over(brt_run, tmp_path):
    loaded, run = brt_run
    certs, datas = certified(loaded, run, tube_samples=0, band_samples=0)
    c = certs["nominal"]
    tube = datas["nominal"].tube
    # the tube is the failure set only: the sampled field never saw the band
    x_nodes = datas["nominal"].grid.axes[0].nodes
    assert (tube == (x_nodes >= 1.5)[:, None]).all()
    assert c["samples"] == 688 and c["samples_failed"] > 0
    # every failing sample lies in the band, where the closed loop truly fails
    for f in c["failing_samples"]:
        assert in_band(f["state"]) and f["state"]["x"] > BRT_FAILS_FROM, f
        assert f["margin"] == pytest.approx(1.5 - f["state"]["x"], abs=1e-6)  # V is the distance to x = 1.5 (float32)
    # K = 0: the correction is the largest failing sample's margin, so the certified set holds none of them
    assert c["level"] == pytest.approx(max(f["margin"] for f in c["failing_samples"]))
    assert c["samples_failed_in_certified_set"] == 0
    assert 0 < c["level"] <= 1.5 - BRT_FAILS_FROM
    # the certified set {1.5 - x > delta} leaves out the failing part of the band but a sliver, and that
    # sliver is within epsilon of the complement's volume: the bound holds for this closed loop
    sliver = (1.5 - c["level"] - BRT_FAILS_FROM) * (0.18 - 0.02)
    complement = (1.5 + 2.0) * 2.0
    assert 0 <= sliver / complement <= c["epsilon"]
    with h5py.File(run / "results.h5") as fh:
        cert = fh["nominal/certified"][...]
        assert fh["nominal"].attrs["certified_level"] == c["level"]
        assert fh["nominal/certified"].dims[0][0].name.endswith("x")
    assert (cert == (~tube & (datas["nominal"].value > c["level"]))).all()
    assert c["certified_cells"] == cert.sum() and not cert[x_nodes >= 1.5 - c["level"] - 1e-6].any()
    assert cert[x_nodes < 1.5 - c["level"] - 1e-6].all()
    # the bound is the binomial tail, computed here independently
    assert c["bound"] == pytest.approx((1 - 0.01) ** 688, rel=1e-9) and c["bound"] <= c["beta"]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["variants"]["nominal"]["certificate"]["level"] == c["level"]


def test_k_outliers_keep_the_k_largest_failing_margins(brt_run):
    loaded, run = brt_run
    (certs, _), k = certified(loaded, run, outliers=2, tube_samples=0, band_samples=0), 2
    c = certs["nominal"]
    n = c["samples"]
    by_hand = sum(math.comb(n, i) * 0.01**i * 0.99 ** (n - i) for i in range(k + 1))
    assert c["bound"] == pytest.approx(by_hand, rel=1e-9) and by_hand <= 1e-3
    assert sum(math.comb(n - 1, i) * 0.01**i * 0.99 ** (n - 1 - i) for i in range(k + 1)) > 1e-3
    margins = sorted((f["margin"] for f in c["failing_samples"]), reverse=True)
    assert len(margins) > k and c["level"] == pytest.approx(margins[k])
    assert c["samples_failed_in_certified_set"] == k
    assert sum(f["kept_as_outlier"] for f in c["failing_samples"]) == k


def test_over_approximation_and_boundary_audit_with_exact_intervals(brt_run):
    loaded, run = brt_run
    certs, datas = certified(loaded, run, variants=("spike",), tube_samples=128, band_samples=128)
    c = certs["spike"]
    o = c["over_approximation"]
    # the tube spreads the node row y = 0 over its cells; only |y| < 0.02 truly fails, so most succeed
    assert o["of"] == 128 and o["count"] > 100
    lo, hi = o["interval"]
    conf = c["confidence"]
    assert lo == pytest.approx(stats.beta.ppf((1 - conf) / 2, o["count"], 128 - o["count"] + 1))
    assert hi == pytest.approx(stats.beta.ppf(1 - (1 - conf) / 2, o["count"] + 1, 128 - o["count"]))
    b = c["boundary_audit"]
    assert b["in_tube_but_safe"]["of"] + b["outside_but_failing"]["of"] == 128
    assert b["in_tube_but_safe"]["count"] > 0


def test_brat_certifies_the_reach_avoid_set(tmp_path):
    loaded, run = solved(tmp_path, BRAT)
    certs, datas = certified(loaded, run, tube_samples=0, band_samples=0)
    c = certs["nominal"]
    assert c["mode"] == "brat" and c["samples_failed"] > 0
    for f in c["failing_samples"]:
        assert in_band(f["state"]) and f["state"]["x"] > BRAT_FAILS_FROM, f
    x_nodes = datas["nominal"].grid.axes[0].nodes
    with h5py.File(run / "results.h5") as fh:
        cert = fh["nominal/certified"][...]
    # the reach-avoid value here is x - 1.5: the certified set is x < 1.5 - delta, beside the goal and safe
    assert c["level"] <= 1.5 - BRAT_FAILS_FROM
    assert (cert == (~datas["nominal"].tube & (-datas["nominal"].value > c["level"]))).all()
    assert not cert[x_nodes > 1.5 - c["level"] - 1e-6].any() and cert[x_nodes < 1.5 - c["level"] - 1e-6].all()


def test_same_seed_same_certificate_and_resume_and_extension(tmp_path, monkeypatch):
    def fresh(name):
        return solved(tmp_path, BRT.replace("name: narrow-band", "name: narrow-band"), name)

    loaded_a, run_a = fresh("a.yaml")
    loaded_b, run_b = fresh("b.yaml")
    real = certify_rollouts.roll_chunk
    calls = []

    def counting(loop, variant, x0, dt):
        calls.append(len(x0))
        if len(calls) == 4 and interrupt:
            raise KeyboardInterrupt
        return real(loop, variant, x0, dt)

    monkeypatch.setattr(certify_rollouts, "roll_chunk", counting)
    small = dict(epsilon=0.02, tube_samples=0, band_samples=0)  # N = 342
    few, many = math.ceil(342 / CHUNK), math.ceil(688 / CHUNK)
    interrupt = True
    with pytest.raises(KeyboardInterrupt):
        certified(loaded_a, run_a, **small)
    interrupt = False
    assert len(calls) == 4
    certified(loaded_a, run_a, **small)  # resumes: the 3 finished chunks are kept
    assert len(calls) == 4 + few - 3
    calls.clear()
    (big, _) = certified(loaded_a, run_a, epsilon=0.01, tube_samples=0, band_samples=0)  # N = 688
    assert calls == [CHUNK] * (many - few)  # only what is new
    calls.clear()
    (other, _) = certified(loaded_b, run_b, epsilon=0.01, tube_samples=0, band_samples=0)  # uninterrupted
    assert calls == [CHUNK] * many
    a, b = big["nominal"], other["nominal"]
    assert a["level"] == b["level"] and a["samples_failed"] == b["samples_failed"]
    assert [f["state"] for f in a["failing_samples"]] == [f["state"] for f in b["failing_samples"]]
    with h5py.File(run_a / "results.h5") as fa, h5py.File(run_b / "results.h5") as fb:
        assert (fa["nominal/certified"][...] == fb["nominal/certified"][...]).all()
    za, zb = np.load(run_a / "certify" / "nominal-safe.npz"), np.load(run_b / "certify" / "nominal-safe.npz")
    for k in ("x0", "failed", "failure_time"):
        assert np.array_equal(za[k], zb[k], equal_nan=True)
    calls.clear()
    (again, _) = certified(loaded_a, run_a, epsilon=0.01, seed=1, tube_samples=0, band_samples=0)
    assert calls == [CHUNK] * many  # another seed: other states, rolled out anew


def test_a_run_of_another_spec_is_refused(brt_run, tmp_path):
    _, run = brt_run
    other, _ = solved(tmp_path, BRAT)
    with pytest.raises(UserError, match="this is a run of spec 'narrow-band', not of 'narrow-band-reach'"):
        certified(other, run)
    changed, _ = solved(tmp_path, BRT.replace('0.5, -x), -x)', '0.5, -2*x), -2*x)'), "changed.yaml")
    with pytest.raises(UserError, match="policy is not the one the run was made with|with other settings than this spec gives now"):
        certified(changed, run)


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "visreach.cli.main", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, timeout=600)


def test_the_command_with_two_workers_and_verify_certify(tmp_path):
    spec = tmp_path / "band.yaml"
    spec.write_text(BRT)
    r = run_cli("verify", spec, "--out", tmp_path / "run", "--certify", "--variant", "nominal", "--quiet")
    assert r.returncode == 0, r.stderr
    first = json.loads((tmp_path / "run" / "certify" / "certificate.json").read_text())["nominal"]
    # a copy of the run, certified afresh by two worker processes: the same certificate
    (tmp_path / "copy").mkdir()
    for name in ("results.h5", "summary.json"):
        shutil.copy(tmp_path / "run" / name, tmp_path / "copy" / name)
    r = run_cli("certify", spec, "--run", tmp_path / "copy", "--workers", "2", "--seed", "0", "--tube-samples", "64",
                "--band-samples", "64")
    assert r.returncode == 0, r.stderr
    assert "N = 688" in r.stdout and "at most" in r.stdout and "renders" in r.stdout
    assert "768 rollouts to run (0 kept" in r.stdout  # 11 chunks of the complement, 1 of the band
    assert "visreach simulate" in r.stdout and "--variant nominal" in r.stdout
    second = json.loads((tmp_path / "copy" / "certify" / "certificate.json").read_text())["nominal"]
    assert second["level"] == first["level"]
    assert [f["state"] for f in second["failing_samples"]] == [f["state"] for f in first["failing_samples"]]
    r = run_cli("certify", spec, "--run", tmp_path / "run", "--quiet")  # the first run, once more: nothing new
    assert r.returncode == 0, r.stderr
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    assert report["certificate"]["nominal"]["level"] == first["level"]
    assert "Certificate" in (tmp_path / "run" / "report.html").read_text()
    # the printed command reproduces a failing sample
    cmd = first["failing_samples"][0]["command"].split()
    assert cmd[:2] == ["visreach", "simulate"]
    r = run_cli(*cmd[1:], "--out", tmp_path / "sim", "--no-frames", cwd=tmp_path)
    assert r.returncode == 0 and "fails at t=" in r.stdout, r.stdout + r.stderr
    r = run_cli("certify", spec, "--run", tmp_path / "nowhere")
    assert r.returncode == 1 and "no results.h5" in r.stderr and "Traceback" not in r.stderr


def test_live_only_rollouts_end_as_held_ones_with_fewer_renders(brt_run):
    from visreach.analysis.trajectories import open_loop

    loaded, _ = brt_run
    rng = np.random.default_rng(3)
    x0 = np.stack([rng.uniform(-2, 2, 64), rng.uniform(-1, 1, 64)], axis=1)
    x0[:8, 1] = 0.1  # in the band: these fail early and then no longer need an observation
    x0[:8, 0] = np.linspace(1.1, 1.45, 8)
    loop, counter = open_loop(loaded.variants["nominal"])
    try:
        held = loop.rollout(x0, 1.0, 0.1, hold=True)
        used = counter.renders
        live = loop.rollout(x0, 1.0, 0.1, hold=True, live_only=True)
        fewer = counter.renders - used
    finally:
        loop.close()
    assert np.array_equal(held.failed, live.failed) and held.failed[:8].all()
    assert np.array_equal(held.failure_time, live.failure_time, equal_nan=True)
    assert used == 64 * 10 and fewer < used
    assert np.allclose(held.states[-1], live.states[-1])


def test_the_python_api_certifies_and_reads_the_certified_set(tmp_path):
    import visreach.api as vr

    loaded, run = solved(tmp_path, BRT)
    assert vr.read(run)["nominal"].certified is None
    certs = vr.certify(loaded, run, ["nominal"], tube_samples=0, band_samples=0, log=lambda m: None)
    arrays = vr.read(run)["nominal"]
    assert arrays.certified.dtype == bool and arrays.certified.sum() == certs["nominal"]["certified_cells"]
    assert arrays.attrs["certified_level"] == certs["nominal"]["level"]
    with pytest.raises(UserError, match="holds no variant"):
        vr.certify(loaded, run, ["dawn"], log=lambda m: None)


def test_more_rollouts_than_certify_can_draw_are_refused_before_any(brt_run, tmp_path):
    loaded, run = brt_run
    def written():  # the fixture's run is shared: other tests of this module certify it
        return sorted((p.name, p.stat().st_mtime_ns) for p in (run / "certify").glob("*"))

    before = written()
    with pytest.raises(UserError, match=r"ask for 13,815,510,552 rollouts from the tube's complement, more than "
                                        r"the 1,638,400 uniform states"):
        certified(loaded, run, epsilon=1e-9, confidence=0.999999)
    with pytest.raises(UserError, match=r"--tube-samples asks for 2,000,000 rollouts from the tube"):
        certified(loaded, run, tube_samples=2_000_000)
    assert written() == before  # nothing drawn, rolled out or written


def test_sigterm_stops_certify_with_its_own_exit_code_and_keeps_the_rollouts(tmp_path):
    spec = tmp_path / "band.yaml"
    spec.write_text(BRT)
    assert run_cli("verify", spec, "--out", tmp_path / "run", "--variant", "nominal", "--quiet").returncode == 0
    import signal
    import time

    proc = subprocess.Popen([sys.executable, "-m", "visreach.cli.main", "certify", str(spec), "--run",
                             str(tmp_path / "run"), "--epsilon", "0.00005"], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    folder = tmp_path / "run" / "certify"
    deadline = time.monotonic() + 120
    while not any(folder.glob("*")) and time.monotonic() < deadline:  # the first chunks are stored
        time.sleep(0.2)
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    log = proc.communicate(timeout=120)[0]
    assert proc.returncode == 143, log
    assert "the finished rollouts are kept" in log and "aborted" not in log and "Traceback" not in log

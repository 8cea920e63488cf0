"""The Ray executor on a real multi-node cluster on this machine: a head (`ray start --head`) and a
second node (`ray start --address`), each a raylet of its own with one CPU, the way a cluster runs.

One cluster is up at a time (each test starts its own and always tears it down): they are heavy.
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip("ray", reason="Ray is the optional executor: pip install 'visreach[ray]'")

from visreach.core.engine import verify  # noqa: E402
from visreach.core.errors import UserError  # noqa: E402
from visreach.core.loader import load_spec  # noqa: E402
from visreach.core.sampling import RayExecutor  # noqa: E402
from visreach.testing.ray_cluster import LocalCluster  # noqa: E402

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
SPEC = ROOT / "specs" / "taxinet-ideal.yaml"
TOKEN = secrets.token_hex(32)  # one for every cluster this process joins: Ray caches the first it reads
COARSE = ["system.states.px.points=21", "system.states.py.points=6", "system.states.theta.points=21"]
# The camera spec on a grid as coarse, sampled uniformly on it
CAMERA = ["system.states.px.points=11", "system.states.py.points=4", "system.states.theta.points=11",
          "analysis.sampling.mode=uniform", "analysis.sample_points={}"]


@pytest.fixture(autouse=True)
def fresh_token():
    """Ray caches the auth token a process first reads; each test's cluster (and a local Ray started
    by a later test, with a token of its own) must be joined with the token of its own environment."""
    def reset():
        try:
            from ray._raylet import AuthenticationTokenLoader
        except ImportError:  # a Ray without token authentication
            return
        AuthenticationTokenLoader.instance().reset_cache()

    reset()
    yield
    reset()


@contextlib.contextmanager
def two_nodes():
    """A two-node cluster whose address and token this process's Ray calls read (the environment), torn
    down after; the environment is restored."""
    with pytest.MonkeyPatch.context() as mp, LocalCluster([{"cpus": 1}, {"cpus": 1}], token=TOKEN) as c:
        for k, v in c.env.items():
            mp.setenv(k, v)
        yield c


@pytest.fixture
def cluster():
    with two_nodes() as c:
        yield c


def _local(loaded, out):
    (result,) = verify(loaded, out, workers=1, log=lambda m: None)
    return result


def _same(a, b):
    for key in ("field", "controls"):
        np.testing.assert_array_equal(a.sampled[key], b.sampled[key])
    np.testing.assert_array_equal(a.solution.value, b.solution.value)


def _all_placed(timeout: float = 120.0) -> None:
    """Until the cluster's CPUs are all held (each worker holds one once Ray has placed it)."""
    deadline = time.monotonic() + timeout
    while ray.available_resources().get("CPU", 0) > 0:
        assert time.monotonic() < deadline, "the workers were not all placed"
        time.sleep(0.1)


class Steered:
    """The Ray executor, with its first result held until every worker is placed (so that each node
    gets work however fast the first one is), and optionally a node of the cluster killed at the
    first result after that (from the driver's own thread: the kill lands while the killed node's
    worker has tasks in flight)."""

    def __init__(self, inner: RayExecutor, cluster: LocalCluster, kill: int | None = None):
        self.inner, self.cluster, self.kill = inner, cluster, kill
        self.killed_with: list = []

    n_workers = property(lambda self: self.inner.n_workers)
    where = property(lambda self: self.inner.where)

    def run(self, recipe, batches, on_result):
        seen = []

        def steered(*result):
            on_result(*result)
            seen.append(result[0])
            if len(seen) == 1:
                _all_placed()
            placed = {p["node"] for p in self.inner.placements}
            if self.kill is not None and not self.killed_with and len(placed) == len(self.cluster.nodes):
                self.killed_with = self.inner.placements
                self.cluster.kill(self.kill)

        return self.inner.run(recipe, batches, steered)


def test_two_nodes_give_the_local_field_bit_for_bit(cluster, tmp_path):
    loaded = load_spec(SPEC, COARSE + ["analysis.batch_size=100"])
    logs = []
    ex = RayExecutor(workers=2, address=cluster.address, log=logs.append)
    (remote,) = verify(loaded, tmp_path / "ray", log=logs.append, executor=Steered(ex, cluster))
    assert any(f"on Ray at {cluster.address}" in m for m in logs)
    # one worker per node (each has one CPU), each pinned to its own core of this machine. On a loaded
    # machine the first worker can finish every task before the second is placed (seen in a full
    # suite run), so both nodes are required only where both were placed; the lost-node test below
    # waits for both and so always exercises the second node.
    nodes = {p["node"] for p in ex.placements}
    assert nodes, ex.placements
    if len(nodes) == 2:
        assert sorted(p["rank"] for p in ex.placements) == [0, 1]
    _same(_local(loaded, tmp_path / "local"), remote)


def test_a_lost_node_gives_its_tasks_to_the_survivor(cluster, tmp_path):
    loaded = load_spec(SPEC, COARSE + ["analysis.batch_size=10"])
    logs = []
    ex = Steered(RayExecutor(workers=2, address=cluster.address, log=logs.append, place_timeout_s=20), cluster,
                 kill=1)
    (remote,) = verify(loaded, tmp_path / "ray", log=logs.append, executor=ex)
    # both nodes worked before the second was killed; then its tasks came back and were done
    assert len({p["node"] for p in ex.killed_with}) == 2, ex.killed_with
    lost = [m for m in logs if "was lost" in m]
    assert lost and "go back to the queue" in lost[0] and "starting a replacement (1 of 3)" in lost[0], logs
    _same(_local(loaded, tmp_path / "local"), remote)


def test_gpus_per_worker_places_workers_on_gpu_nodes_only(monkeypatch, tmp_path):
    # the second node declares one GPU (Ray hands its share to the actor; nothing here uses it)
    with LocalCluster([{"cpus": 1}, {"cpus": 1, "gpus": 1}], token=TOKEN) as c:
        for k, v in c.env.items():
            monkeypatch.setenv(k, v)
        loaded = load_spec(SPEC, COARSE)
        with pytest.raises(UserError, match=r"no node of the Ray cluster can host a worker \(each needs 1 CPU and "
                                            r"2 GPU\): [\d.]+:\d+ \(node [0-9a-f]{8}\): 1 CPU, [01] GPU; ") as e:
            verify(loaded, tmp_path / "refused", log=lambda m: None,
                   executor=RayExecutor(workers=1, address=c.address, gpus_per_worker=2))
        assert "1 CPU, 0 GPU" in str(e.value) and "1 CPU, 1 GPU" in str(e.value)
        ex = RayExecutor(workers=1, address=c.address, gpus_per_worker=0.5)
        (remote,) = verify(loaded, tmp_path / "gpu", log=lambda m: None, executor=ex)
        gpu_node = next(n["NodeID"] for n in _nodes(c) if n["Resources"].get("GPU"))
        assert [p["node"] for p in ex.placements] == [gpu_node]
    _same(_local(loaded, tmp_path / "local"), remote)


def _nodes(c: LocalCluster) -> list[dict]:
    ray.init(address=c.address, log_to_driver=False)
    try:
        return ray.nodes()
    finally:
        ray.shutdown()


def _cli(args: list[str], env: dict) -> subprocess.Popen:
    """The command, its output and errors as one stream (`stdout`), as a user reads them."""
    return subprocess.Popen([sys.executable, "-m", "visreach.cli.main", *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True,
                            env=dict(os.environ, **env, VISREACH_PROGRESS_EVERY="0.2", PYTHONPATH=str(ROOT)))


def test_a_lost_head_is_a_clear_error_and_the_same_command_resumes(tmp_path):
    # One state per task, so that sampling lasts while the head is killed. The second node's worker
    # outlives the head; it is given no more work once the head does not answer, so the run cannot
    # finish without its head however fast that worker is.
    sets = [a for s in COARSE + ["analysis.batch_size=1"] for a in ("--set", s)]
    out = tmp_path / "run"
    with LocalCluster([{"cpus": 1}, {"cpus": 1}], token=TOKEN) as c:
        cmd = ["verify", str(SPEC), *sets, "--executor", "ray", "--address", c.address, "--workers", "2",
               "--out", str(out)]
        proc = _cli(cmd, c.env)
        seen = []
        for line in proc.stdout:
            seen.append(line)
            if line.startswith("sampling nominal: ") and not line.startswith("sampling nominal: 0/"):
                break
        c.kill(0)  # the head: its GCS and raylet gone
        try:
            rest, _ = proc.communicate(timeout=180)
        except subprocess.TimeoutExpired:
            proc.kill()
            rest, _ = proc.communicate()
            raise AssertionError("the run did not stop after its head was lost:\n" + "".join(seen) + rest)
        err = "".join(seen) + rest
        assert proc.returncode == 1, err
        assert "error: lost the Ray cluster's head" in err and "run the same command again and it resumes" in err, err
        assert "Traceback" not in err, err
    # The cluster back, smaller: a head of one CPU, and still --workers 2 (the second is never placed).
    with LocalCluster([{"cpus": 1}], token=TOKEN) as c:
        cmd[cmd.index("--address") + 1] = c.address
        proc = _cli(cmd, c.env)
        err, _ = proc.communicate(timeout=600)
        assert proc.returncode == 0, err
    resumed = [line for line in err.splitlines() if "resuming:" in line]
    assert resumed and not resumed[0].split("resuming: ")[1].startswith("0 "), err
    loaded = load_spec(SPEC, COARSE + ["analysis.batch_size=1"])
    logs = []
    (stored,) = verify(loaded, out, workers=1, log=logs.append)  # every batch stored: read, not sampled
    assert any("field reused" in m for m in logs), logs
    _same(_local(loaded, tmp_path / "local"), stored)


def test_the_node_check_names_missing_and_changed_files(tmp_path):
    from visreach.core.sampling.ray_preflight import check_node, spec_files

    variant = load_spec(ROOT / "specs" / "taxinet.yaml", CAMERA).variants["nominal"]
    files = spec_files(variant)
    weights = str((ROOT / "specs" / "models" / "tiny_taxinet.pt").resolve())
    assert weights in files
    assert check_node(variant, files, "0.1.0", build=False)["problems"] == []
    gone = str(tmp_path / "layout.json")
    report = check_node(variant, {**files, weights: "0" * 64, gone: "0" * 64}, "9.9", build=False)
    problems = report["problems"]
    assert problems[0] == "visreach 0.1.0 is installed, the driver runs 9.9"
    # files are listed in path order, which depends on where the checkout and the tmp folder lie
    assert sorted(problems[1:]) == sorted([
        f"the spec's file {gone} is missing",
        f"the spec's file {weights} differs from the driver's copy",
    ])
    assert len(problems) == 3


def test_a_node_without_a_vulkan_driver_is_refused_before_sampling(monkeypatch, tmp_path):
    pytest.importorskip("sapien", reason="the rendering sensor needs the render extra")
    no_vulkan = {"VK_ICD_FILENAMES": "/nonexistent/icd.json", "VK_DRIVER_FILES": "/nonexistent/icd.json"}
    with LocalCluster([{"cpus": 1}, {"cpus": 1, "env": no_vulkan}], token=TOKEN) as c:
        for k, v in c.env.items():
            monkeypatch.setenv(k, v)
        loaded = load_spec(ROOT / "specs" / "taxinet.yaml", CAMERA)
        logs = []
        with pytest.raises(UserError) as e:
            verify(loaded, tmp_path / "run", variants=["nominal"], log=logs.append,
                   executor=RayExecutor(workers=2, address=c.address))
    text = str(e.value)
    assert text.startswith("the Ray cluster cannot run this spec; no work was handed out."), text
    bad = [line for line in text.splitlines()[1:]]
    assert len(bad) == 1 and "Vulkan" in bad[0] and "mesa-vulkan-drivers" in bad[0], text  # only the second node
    assert re.match(r"  [\d.]+:\d+ \(node [0-9a-f]{8}\) \(\S+\): ", bad[0]), text


def test_falsify_rollouts_on_two_nodes_have_the_local_outcomes(cluster):
    from visreach.analysis.falsify import falsify

    loaded = load_spec(SPEC, COARSE)
    ex = RayExecutor(workers=2, address=cluster.address, log=lambda m: None)
    remote = falsify(loaded, "nominal", 48, seed=5, batch=4, log=lambda m: None, executor=ex)
    local = falsify(loaded, "nominal", 48, seed=5, batch=4, log=lambda m: None)
    assert 1 <= len({p["node"] for p in ex.placements}) <= 2, ex.placements  # a batch of rollouts is a task
    keys = ("x0", "failed", "failure_time_s", "renders")
    assert [{k: r[k] for k in keys} for r in remote["records"]] == [{k: r[k] for k in keys} for r in local["records"]]
    assert 0 < remote["failures"] < 48 and remote["renders_done"] == local["renders_done"]

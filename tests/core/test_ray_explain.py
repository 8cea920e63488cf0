"""`visreach explain`, the spec's hypotheses and verify's own explanations on a real two-node Ray
cluster on this machine (the cluster of test_ray_cluster.py), with the real renderer and TinyTaxiNet
on a coarse grid: the same explanations as in this process (verdicts, counterfactual outcomes,
renders, the stored arrays), a mode or a hypothesis a task, stored in the run folder by the driver.
"""

from __future__ import annotations

import copy
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

ray = pytest.importorskip("ray", reason="Ray is the optional executor: pip install 'visreach[ray]'")
pytest.importorskip("sapien", reason="the rendering sensor needs the render extra")

from test_ray_cluster import _cli, fresh_token, two_nodes  # noqa: E402,F401 - the CLI, the token fixture, the cluster

from visreach.analysis.confirm import confirm_modes  # noqa: E402
from visreach.analysis.data import from_h5, reference_of  # noqa: E402
from visreach.analysis.failures import Loops, failure_sets, find_modes  # noqa: E402
from visreach.analysis.hypotheses import run_hypotheses  # noqa: E402
from visreach.analysis.verify_explain import explain_findings  # noqa: E402
from visreach.cli.main import main  # noqa: E402
from visreach.core.engine import verify  # noqa: E402
from visreach.core.loader import load_spec  # noqa: E402
from visreach.core.sampling import RayExecutor  # noqa: E402

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
SPECS = ROOT / "specs"
# the coarse camera grid of tests/explain (528 renders), over 4 s
COARSE = ["system.states.px.points=23", "system.states.py.points=4", "system.states.theta.points=21",
          "analysis.sample_points.px=12", "analysis.sample_points.py=4", "analysis.sample_points.theta=11",
          "analysis.sampling.mode=uniform", "report.agreement.states=0", "analysis.horizon=4.0"]
TAXIWAY = ["right exit taxiway pavement over the grass", "right exit taxiway centreline"]
# two starts near the exit taxiway (docs/taxinet.md), each hypothesis a task
HYPOTHESES = [
    {"name": "exit-start", "suspect": "the exit taxiway is taken for the runway",
     "starts": [{"px": 3.08, "py": 204.0, "theta": 30.0}],
     "counterfactuals": [{"name": "taxiway removed", "remove": TAXIWAY},
                         {"name": "sky corner masked", "mask": ["0,0,16,8:grey"], "control": True}]},
    {"name": "exit-start-2", "suspect": "the same, from further right",
     "starts": [{"px": 5.0, "py": 200.0, "theta": 25.0}],
     "counterfactuals": [{"name": "taxiway removed", "remove": TAXIWAY}]},
]
RENDERS = 400  # each explanation's budget (`explain --max-renders`)


@pytest.fixture(scope="module")
def cluster():
    with two_nodes() as c:
        yield c


@pytest.fixture(scope="module")
def camera_run(tmp_path_factory):
    """A verified run of the coarse camera spec (nominal and ideal), with the hypotheses: (spec, run)."""
    folder = tmp_path_factory.mktemp("ray-explain")
    data = yaml.safe_load((SPECS / "taxinet.yaml").read_text())
    data["policy"]["config"]["weights"] = str(SPECS / "models" / "tiny_taxinet.pt")
    del data["variants"]["night"]
    data["report"]["hypotheses"] = HYPOTHESES
    spec = folder / "taxinet-explain.yaml"
    spec.write_text(yaml.safe_dump(data, sort_keys=False))
    verify(load_spec(spec, COARSE), folder / "run", workers=1, log=lambda m: None)
    return spec, folder / "run"


def _timeless(j):
    """A stored explanation or answer without what the clock decides."""
    if isinstance(j, dict):
        return {k: _timeless(v) for k, v in j.items() if k not in ("seconds", "reused")}
    if isinstance(j, list):
        return [_timeless(v) for v in j]
    return j


def _stored(folder: Path) -> tuple[dict, dict]:
    """The JSON files and the arrays of a folder."""
    texts = {p.name: _timeless(json.loads(p.read_text())) for p in sorted(folder.glob("*.json"))}
    arrays = {}
    for p in sorted(folder.glob("*.npz")):
        with np.load(p) as z:
            arrays[p.name] = {k: z[k] for k in z.files}
    return texts, arrays


def _sets() -> list[str]:
    return [a for s in COARSE for a in ("--set", s)]


def test_explain_on_two_nodes_gives_the_local_explanations(cluster, camera_run):
    spec, run = camera_run
    cmd = ["explain", str(spec), "--run", str(run), *_sets(), "--max-renders", str(RENDERS), "--no-report"]
    proc = _cli(cmd + ["--executor", "ray", "--address", cluster.address, "--workers", "2"], cluster.env)
    text, _ = proc.communicate(timeout=600)
    assert proc.returncode == 0, text
    assert f"one a task on Ray at {cluster.address}" in text, text
    remote = _stored(run / "explain")
    shutil.rmtree(run / "explain")

    # Here, each mode on its own (`--mode N`, fresh loops), as each task is made on the cluster: the
    # renderer's pictures depend on what it drew before (explain_tasks.py), so the modes one after
    # another on one set of loops are not the reference.
    modes = sorted({j["mode"] for j in remote[0].values()})
    assert len(modes) >= 2, modes  # side by side on the two workers
    for m in modes:
        main(cmd + ["--mode", str(m), "--quiet"])
    local = _stored(run / "explain")
    assert remote[0].keys() == local[0].keys() and len(local[0]) >= 2, sorted(local[0])
    made = [j for j in local[0].values() if "tag" in j]
    assert any(j["status"] == "explained" for j in made), [(j["tag"], j["status"]) for j in made]
    assert all(0 < j["renders"] <= RENDERS for j in made)
    for name, j in local[0].items():
        assert remote[0][name] == j, name
    for name, arrays in local[1].items():
        assert remote[1][name].keys() == arrays.keys()
        for k, a in arrays.items():
            np.testing.assert_array_equal(remote[1][name][k], a, err_msg=f"{name}: {k}")


def test_the_hypotheses_on_two_nodes_are_answered_as_here(cluster, camera_run):
    spec, run = camera_run
    shutil.rmtree(run / "hypotheses", ignore_errors=True)
    cmd = ["explain", str(spec), "--run", str(run), *_sets(), "--hypotheses", "--no-report"]
    proc = _cli(cmd + ["--executor", "ray", "--address", cluster.address, "--workers", "2"], cluster.env)
    text, _ = proc.communicate(timeout=600)
    assert proc.returncode == 0, text
    assert f"hypotheses: 2 to test, one a task on Ray at {cluster.address}" in text, text
    remote = _stored(run / "hypotheses")[0]
    shutil.rmtree(run / "hypotheses")
    loaded = load_spec(spec, COARSE)
    datas = from_h5(run, loaded)
    for h in HYPOTHESES:  # each on its own, as each task is made (see above)
        run_hypotheses(loaded, datas, run, log=lambda m: None, only=[h["name"]])
    local = _stored(run / "hypotheses")[0]
    assert sorted(local) == ["exit-start-2.json", "exit-start.json"]
    assert all(j["renders"] > 0 and j["verdict"] for j in local.values())
    assert remote == local


def test_verifys_explanations_on_two_nodes_are_the_local_ones(cluster, camera_run, tmp_path):
    """verify's explanations (report.explain.budget), a mode a task: the same split, explanations and
    renders as here."""
    spec, run = camera_run
    loaded = load_spec(spec, COARSE)
    datas = from_h5(run, loaded)
    sets, _ = failure_sets(datas, reference_of(loaded))
    sets = [fs for fs in sets if fs.kind == "vision"]
    for fs in sets:
        find_modes(fs)
    loops = Loops(datas)
    try:
        confirm_modes(sets, datas, loops, log=lambda m: None)
    finally:
        loops.close()
    confirmed = [(fs.key, m.id) for fs in sets for m in fs.modes if fs.status(m.id) == "confirmed"]
    assert confirmed
    # one mode (its split and each sub-mode's explanation), so that here it starts from fresh loops as
    # its task does there (see above)
    for fs in sets:
        fs.confirmations = {k: c for k, c in fs.confirmations.items() if (fs.key, k) == confirmed[0]}
    budget = loaded.base.spec.report.explain.budget.model_copy(update={"renders": 2 * RENDERS, "seconds": None})

    def explained(folder: Path, executor=None) -> tuple[dict, list]:
        mine = copy.deepcopy(sets)
        loops = Loops(datas)
        try:
            got = explain_findings(mine, datas, loops, budget, folder, log=lambda m: None, executor=executor)
        finally:
            loops.close()
        return got, [{k: s.to_json() for k, s in fs.mechanisms.items()} for fs in mine]

    ex = RayExecutor(workers=2, address=cluster.address, log=lambda m: None)
    remote, remote_splits = explained(tmp_path / "remote", ex)
    local, local_splits = explained(tmp_path / "local")
    assert local["modes"] and local["renders"] > 0
    assert _timeless(remote) == _timeless(local)
    assert remote_splits == local_splits
    assert _stored(tmp_path / "remote")[0] == _stored(tmp_path / "local")[0]

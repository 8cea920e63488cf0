"""`visreach improve`: real rounds of dataset -> retrain -> re-verify on specs/taxinet.yaml's morning camera
(the SAPIEN renderer, TinyTaxiNet) on a small grid; each round's record recomputed from its files, an
interrupted loop resumed, and the inputs it must refuse."""

import hashlib
import json
import shutil

import h5py
import numpy as np
import pytest
from mitigation_helpers import CAMERA_GRID, IDEAL_GRID, SPECS, quiet

from visreach.cli.main import main
from visreach.core.engine import verify
from visreach.core.errors import UserError
from visreach.core.loader import load_spec
from visreach.core.run_identity import check_run_folder
from visreach.mitigation import dataset
from visreach.mitigation.improve import Options, counts, improve, table

ARGS = ["--samples", "200", "--epochs", "1", "--workers", "1", "--quiet"]
# a small certificate (4 rollouts from the tube's complement, 1 from the tube, 1 from the band)
CERTIFY = ["--certify", "--epsilon", "0.5", "--confidence", "0.9", "--tube-samples", "1", "--band-samples", "1"]


def run(capsys, *args):
    try:
        main([str(a) for a in args])
        code = 0
    except SystemExit as exc:
        code = exc.code or 0
    return code, capsys.readouterr()


def tubes(path):
    """Each variant's tube straight from a results.h5, without visreach's readers."""
    with h5py.File(path, "r") as fh:
        return {name: fh[name]["tube"][...].astype(bool) for name in json.loads(fh.attrs["variants"])}


def near_boundary_by_hand(tube):
    """Nodes with a node of the other verdict among their 26 neighbours (edges repeat the edge node)."""
    padded = np.pad(tube, 1, mode="edge")
    out = np.zeros(tube.shape, bool)
    n = tube.shape
    for dx in (0, 1, 2):
        for dy in (0, 1, 2):
            for dz in (0, 1, 2):
                out |= padded[dx:dx + n[0], dy:dy + n[1], dz:dz + n[2]] != tube
    return out


@pytest.fixture(scope="module")
def start(tmp_path_factory):
    """Round 0: the camera loop and the ideal controller on the small grid."""
    out = tmp_path_factory.mktemp("improve-run")
    loaded = load_spec(SPECS / "taxinet.yaml", CAMERA_GRID)
    verify(loaded, out, workers=1, variants=["nominal", "ideal"], log=quiet)
    return loaded, out


@pytest.fixture(scope="module")
def one_round(start, tmp_path_factory):
    """`visreach improve --rounds 1`, as a user types it (the run's --set values are its own)."""
    _, run_dir = start
    out = tmp_path_factory.mktemp("improve-out") / "loop"
    try:
        main(["improve", str(SPECS / "taxinet.yaml"), "--run", str(run_dir), "--rounds", "1", "--out", str(out), *ARGS])
    except SystemExit as exc:
        assert not exc.code, exc
    return out


def test_a_round_records_what_its_files_hold(start, one_round):
    loaded, run_dir = start
    out = one_round
    summary = json.loads((out / "improve.json").read_text())
    assert [r["round"] for r in summary["rounds"]] == [0, 1]
    assert summary["verified"] == ["nominal", "ideal"]
    record = json.loads((out / "round-1" / "round.json").read_text())
    assert summary["rounds"][1] == record
    # recomputed from the two results.h5 files alone
    t0, t1 = tubes(run_dir / "results.h5"), tubes(out / "round-1" / "run" / "results.h5")
    before, after = t0["nominal"], t1["nominal"]
    newly = after & ~before
    assert record["tube_cells"] == after.sum() and record["tube_fraction"] == pytest.approx(after.mean())
    assert record["fixed"] == (before & ~after).sum()
    assert record["newly_failing"] == newly.sum()
    assert record["newly_failing_far"] == (newly & ~near_boundary_by_hand(before)).sum()
    assert record["vision_induced"] == (after & ~t1["ideal"]).sum()
    assert record["vision_induced_removed"] == ((before & ~t0["ideal"]) & ~after).sum()
    assert summary["rounds"][0]["vision_induced"] == (before & ~t0["ideal"]).sum()
    # the count of new failures away from the boundary, on a pair that has some: round 0 against round 1
    back = counts(after, before, None, None, (False, False, False))
    assert back["newly_failing"] == record["fixed"]
    assert back["newly_failing_far"] == (before & ~after & ~near_boundary_by_hand(after)).sum()
    # the printed table gives the vision-induced cells removed, apart from every cell that left the tube
    header, _, line = table(summary["rounds"])[:3]
    assert "vision-induced removed" in header and "left the tube" in header
    share = record["vision_induced_removed"] / max(record["vision_induced_round0"], 1)
    assert f"{record['vision_induced_removed']:,} ({share:.1%})" in line
    # the network was retrained, and its error is measured on held-out records
    rec = json.loads((out / "round-1" / "network.json").read_text())
    assert record["network"]["held_out"] == rec["held_out"] and rec["held_out"]["records"] > 0
    assert set(rec["held_out"]["rmse_on_failing_after"]) == {"cte", "he"}
    original = (SPECS / "models" / "tiny_taxinet.pt").read_bytes()
    assert hashlib.sha256((out / "round-1" / "network.pt").read_bytes()).digest() != hashlib.sha256(original).digest()
    # the round's spec is a plain spec: loaded without --set, it is the run's spec on round 0's grid
    derived = load_spec(out / "round-1" / "spec.yaml")
    check_run_folder(derived, out / "round-1" / "run")
    assert derived.base.grid.shape == loaded.base.grid.shape
    assert derived.base.sample_grid.shape == loaded.base.sample_grid.shape
    assert derived.base.spec.policy.config["weights"] == "network.pt"
    assert derived.variants["ideal"].spec.policy.type == "state-feedback"
    # no training record sits on a pose the round verified at
    train = dataset.read(out / "round-1" / "data.h5", split=0)
    sample = derived.base.sample_grid
    nodes = {tuple(np.round(p, 6)) for p in np.stack(np.meshgrid(*[a.nodes for a in sample.axes], indexing="ij"),
                                                      -1).reshape(-1, 3)}
    assert not {tuple(np.round(s, 6)) for s in train.states} & nodes
    assert record["leakage"]["checked"] and record["leakage"]["shared_poses"] == 0
    assert (out / "improve.png").stat().st_size > 1000
    assert "certificate" not in record


def test_an_interrupted_loop_resumes_after_its_last_finished_round(start, one_round, tmp_path):
    loaded, run_dir = start
    out = tmp_path / "loop"
    shutil.copytree(one_round, out)
    kept = (out / "round-1" / "round.json").read_bytes()
    options = Options(samples=200, epochs=1)

    def stop_at_verify(message):
        if message.startswith("improve: round 2: verifying"):
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        improve(loaded, run_dir, out, 2, options, workers=1, log=stop_at_verify)
    assert (out / "round-2" / "data.h5").exists() and not (out / "round-2" / "round.json").exists()
    said = []
    summary = improve(loaded, run_dir, out, 2, options, workers=1, log=said.append)
    assert "improve: round 1 was finished before: kept" in said
    assert any("resuming at record 200 of 200" in m for m in said)  # round 2's data set, not rendered again
    assert (out / "round-1" / "round.json").read_bytes() == kept
    assert "certificate" not in summary["rounds"][2]
    assert [r["round"] for r in summary["rounds"]] == [0, 1, 2]
    # round 2 starts from round 1: its spec names its own network, trained from round 1's
    derived = load_spec(out / "round-2" / "spec.yaml")
    assert derived.base.spec.policy.config["weights"] == "network.pt"
    t0, t2 = tubes(run_dir / "results.h5"), tubes(out / "round-2" / "run" / "results.h5")
    assert summary["rounds"][2]["fixed"] == (t0["nominal"] & ~t2["nominal"]).sum()
    assert summary["rounds"][2]["newly_failing"] == (t2["nominal"] & ~t0["nominal"]).sum()


def test_certify_certifies_finished_rounds_as_visreach_certify_does(start, one_round, tmp_path, capsys):
    _, run_dir = start
    out = tmp_path / "loop"
    shutil.copytree(one_round, out)
    code, said = run(capsys, "improve", SPECS / "taxinet.yaml", "--run", run_dir, "--rounds", "1", "--out", out,
                     *ARGS, *CERTIFY)
    assert code == 0, said.err
    record = json.loads((out / "round-1" / "round.json").read_text())
    with h5py.File(out / "round-1" / "run" / "results.h5", "r") as fh:
        certified = fh["nominal"]["certified"][...].astype(bool)
    cert = record["certificate"]
    assert cert["certified_cells"] == certified.sum() and cert["samples"] == 4 and cert["epsilon"] == 0.5
    assert not (certified & tubes(out / "round-1" / "run" / "results.h5")["nominal"]).any()  # outside the tube
    assert json.loads((out / "improve.json").read_text())["rounds"][1]["certificate"] == cert
    assert f"{cert['certified_fraction_of_complement']:.1%}" in said.out  # in the table


def test_a_loop_with_other_settings_is_refused_not_mixed(start, one_round, capsys):
    _, run_dir = start
    args = ["improve", SPECS / "taxinet.yaml", "--run", run_dir, "--rounds", "2", "--out", one_round]
    code, said = run(capsys, *args, "--samples", "150", "--epochs", "1", "--quiet")
    assert code == 1 and "options.samples is 200 there, 150 here" in said.err
    assert not (one_round / "round-2").exists()


def test_bad_inputs_are_refused_before_anything_runs(start, tmp_path, capsys):
    loaded, run_dir = start
    code, said = run(capsys, "improve", SPECS / "taxinet.yaml", "--run", run_dir, "--rounds", "0", "--quiet")
    assert code == 1 and "--rounds: at least 1" in said.err
    code, said = run(capsys, "improve", SPECS / "taxinet.yaml", "--run", run_dir, "--mode", "monitor", "--quiet")
    assert code == 1 and "not a monitored policy" in said.err
    code, said = run(capsys, "improve", SPECS / "taxinet.yaml", "--run", run_dir, "--variant", "ideal", "--quiet")
    assert code == 1 and "has no network to retrain" in said.err
    # a run of another spec
    ideal = load_spec(SPECS / "taxinet-ideal.yaml", IDEAL_GRID)
    verify(ideal, tmp_path / "ideal", workers=1, log=quiet)
    code, said = run(capsys, "improve", SPECS / "taxinet.yaml", "--run", tmp_path / "ideal", "--quiet")
    assert code == 1 and "run of spec 'taxinet-ideal'" in said.err
    # a state-feedback policy has no network: refused, in the library too
    with pytest.raises(UserError, match="has no network to retrain"):
        improve(ideal, tmp_path / "ideal", tmp_path / "loop", 1, Options(), log=quiet)
    assert not (tmp_path / "loop").exists() and not (run_dir / "improve").exists()  # nothing written


def test_aggregate_trains_each_round_on_every_rounds_data_so_far(start, tmp_path):
    """--aggregate (DAgger): round 2 fine-tunes on round 1's train split and its own, counted here from the
    data sets' files; round 1 has only its own."""
    loaded, run_dir = start
    out = tmp_path / "loop"
    improve(loaded, run_dir, out, 2, Options(samples=100, epochs=1, aggregate=True), workers=1, log=quiet)

    def train_records(k):
        with h5py.File(out / f"round-{k}" / "data.h5", "r") as fh:
            return int((fh["split"][...] == 0).sum())

    n1, n2 = train_records(1), train_records(2)
    r1, r2 = (json.loads((out / f"round-{k}" / "round.json").read_text()) for k in (1, 2))
    assert r1["data"]["trained_on"] == n1 and r1["data"]["aggregated_rounds"] == []
    assert r2["data"]["trained_on"] == n1 + n2 and r2["data"]["aggregated_rounds"] == [1]
    net = json.loads((out / "round-2" / "network.json").read_text())
    assert net["earlier_data"] == [str(out / "round-1" / "data.h5")]
    assert net["failing_records"] + net["safe_records"] == n1 + n2
    assert r2["leakage"]["checked"] and r2["leakage"]["shared_poses"] == 0


def test_regressions_put_the_last_rounds_new_failures_first(start, tmp_path):
    """--regressions: round 2's failing records are, before any other, the nodes beside round 1's new
    failures (failing in round 1, safe in round 0) that round 1 fails at and that no verification pose
    holds; recomputed here from the results files and the grid."""
    from visreach.mitigation.leakage import verification_poses

    loaded, run_dir = start
    out = tmp_path / "loop"
    improve(loaded, run_dir, out, 2, Options(samples=100, epochs=3, exclude_band=0, regressions=True),
            workers=1, log=quiet)
    tube0, tube1 = tubes(run_dir / "results.h5")["nominal"], tubes(out / "round-1" / "run" / "results.h5")["nominal"]
    new = tube1 & ~tube0
    assert new.any(), "round 1 of this small loop must fail somewhere round 0 did not, or nothing is tested"
    beside = new | near_boundary_by_hand(new) & ~new  # the new failures and every node next to one
    grid = loaded.variants["nominal"].grid
    nodes = np.stack(np.meshgrid(*[a.nodes for a in grid.axes], indexing="ij"), -1).reshape(-1, grid.ndim)
    names = tuple(loaded.variants["nominal"].system.states)
    allowed = np.ones(len(nodes), bool)
    for poses in verification_poses(loaded, names):
        allowed &= poses.node_index(nodes, names) < 0
    candidates = set(np.flatnonzero(beside.reshape(-1) & tube1.reshape(-1) & allowed).tolist())
    assert candidates
    with h5py.File(out / "round-2" / "data.h5", "r") as fh:
        states, label = fh["states"][...], fh["label"][...].astype(bool)
        assert json.loads(fh.attrs["options"])["first"].startswith("round 1's failing nodes")
    index = np.ravel_multi_index(tuple(np.abs(states[:, d][:, None] - grid.axes[d].nodes[None]).argmin(1)
                                       for d in range(grid.ndim)), grid.shape)
    failing = set(index[label].tolist())
    if len(candidates) <= len(failing):
        assert candidates <= failing
    else:
        assert failing <= candidates
    with h5py.File(out / "round-1" / "data.h5", "r") as fh:  # round 1 has no earlier round: drawn as before
        assert "first" not in json.loads(fh.attrs["options"])


def test_until_clean_stops_at_the_first_round_with_no_new_failure(start, tmp_path, capsys):
    """--until-clean: this loop's round 1 has no newly failing cell (counted here from the results files),
    so of --rounds 3 only round 1 runs; without it round 2 runs too, and the finished round 1 is kept."""
    _, run_dir = start
    out = tmp_path / "loop"
    args = ["improve", SPECS / "taxinet.yaml", "--run", run_dir, "--out", out, "--samples", "100", "--epochs", "1",
            "--exclude-band", "0", "--workers", "1"]
    code, printed = run(capsys, *args, "--rounds", "3", "--until-clean")
    assert code == 0, printed.err
    t0, t1 = tubes(run_dir / "results.h5")["nominal"], tubes(out / "round-1" / "run" / "results.h5")["nominal"]
    assert not (t1 & ~t0).any()
    assert "round 1 has no newly failing cell: stopping" in printed.out + printed.err
    assert [r["round"] for r in json.loads((out / "improve.json").read_text())["rounds"]] == [0, 1]
    assert not (out / "round-2").exists()
    code, printed = run(capsys, *args, "--rounds", "2", "--quiet")  # the same loop: its identity is unchanged
    assert code == 0, printed.err
    assert [r["round"] for r in json.loads((out / "improve.json").read_text())["rounds"]] == [0, 1, 2]

"""simulate, compare, falsify and report, end to end through the command line."""

import json
import shutil

import numpy as np
import pytest

from visreach.cli.main import main

from pathlib import Path

SPECS = Path(__file__).resolve().parents[2] / "specs"
OTHER_GRID = ["system.states.px.points=13", "system.states.py.points=5", "system.states.theta.points=13"]

IDEAL = str(SPECS / "taxinet-ideal.yaml")


def run_cli(args, capsys):
    try:
        main(args)
        code = 0
    except SystemExit as exc:
        code = exc.code
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.parametrize("start, fails", [("px=9,py=150,theta=25", True), ("px=1,py=150,theta=0", False)])
def test_simulate_matches_tube_at_clear_states(ideal_run, tmp_path, capsys, start, fails):
    _, results, run = ideal_run
    out = tmp_path / "sim"
    code, text, err = run_cli(["simulate", IDEAL, "--from", start, "--out", str(out), "--run", str(run),
                               "--horizon", "8", *sum((["--set", s] for s in OTHER_GRID), [])], capsys)
    assert code == 0, err
    record = json.loads((out / "record.json").read_text())
    assert record["failed"] is fails and record["in_tube"] is fails and record["tube_agrees"]
    assert (record["failure_time_s"] is not None) == fails
    lines = (out / "trajectory.csv").read_text().splitlines()
    assert lines[0] == "t,px,py,theta,phi" and len(lines) > 2
    assert (out / "topdown.png").read_bytes()[:4] == b"\x89PNG"
    assert record["strip"] is None  # the state sensor gives no images
    assert ("fails at" in text) == fails


def test_simulate_beyond_the_runs_grid_gives_no_tube_verdict(ideal_run, tmp_path, capsys):
    # The nearest edge node's verdict would read as the tube's, for a state the tube never covered.
    _, _, run = ideal_run
    out = tmp_path / "sim"
    code, text, err = run_cli(["simulate", IDEAL, "--from", "px=1,py=900,theta=0", "--out", str(out), "--run",
                               str(run), "--horizon", "1", *sum((["--set", s] for s in OTHER_GRID), [])], capsys)
    assert code == 0, err
    record = json.loads((out / "record.json").read_text())
    assert record["in_tube"] is None and record["tube_agrees"] is None
    assert "beyond the run's grid (py in [100, 250])" in text


def test_simulate_json_and_user_errors(tmp_path, capsys):
    out = tmp_path / "sim"
    code, text, _ = run_cli(["simulate", IDEAL, "--from", "px=2,py=120,theta=5", "--json", "--horizon", "2",
                             "--out", str(out)], capsys)
    assert code == 0
    record = json.loads(text)
    traj = json.loads((out / "trajectory.json").read_text())
    assert record["failed"] is False and len(traj["times"]) == 21 and traj["states"][0] == [2.0, 120.0, 5.0]
    for args, words in [(["--from", "px=2,theta=5"], "give a value for py"),
                        (["--from", "px=2,py=1,theta=x"], "not a number"),
                        (["--from", "px=2,py=120,theta=5", "--variant", "nope"], "no variant named"),
                        (["--from", "px=2,py=120,theta=5", "--mask", "1,2,3:red"], "X0,Y0,X1,Y1"),
                        (["--from", "px=2,py=120,theta=5", "--run", str(tmp_path / "none")], "no results")]:
        code, _, err = run_cli(["simulate", IDEAL, *args, "--out", str(out)], capsys)
        assert code == 1 and words in err and "Traceback" not in err


def test_compare_two_runs_with_resampling(ideal_run, weak_run, tmp_path, capsys):
    _, _, ideal_dir = ideal_run  # the paper's law on a 13 x 5 x 13 grid
    _, weak_results, weak_dir = weak_run  # a weaker law (nominal) and the paper's (ideal) on 17 x 5 x 17
    tubes = {r.variant.name: r.failing for r in weak_results}
    out = tmp_path / "cmp"
    code, _, err = run_cli(["compare", str(weak_dir), str(weak_dir), "--variant-b", "ideal", "--out", str(out),
                            "--slice", "px,theta@py=160"], capsys)
    assert code == 0, err
    result = json.loads((out / "compare.json").read_text())
    assert not result["b"]["resampled_onto_a_grid"]
    assert result["only_a"] == int((tubes["nominal"] & ~tubes["ideal"]).sum()) > 0
    assert result["only_b"] == int((tubes["ideal"] & ~tubes["nominal"]).sum())
    assert result["both"] + result["only_a"] + result["only_b"] + result["neither"] == tubes["nominal"].size
    assert result["differences"]["only_a"]["modes"] and (out / "compare.html").exists()
    assert len(result["slices"]) == 1 and (out / result["slices"][0]["figure"]).exists()
    # another run on another grid: resampled onto A's grid; the same law mostly agrees
    code, _, err = run_cli(["compare", str(weak_dir), str(ideal_dir), "--out", str(tmp_path / "cmp2"),
                            "--slice", "px,theta@py=160", "--variant-a", "ideal"], capsys)
    assert code == 0, err
    r2 = json.loads((tmp_path / "cmp2" / "compare.json").read_text())
    assert r2["b"]["resampled_onto_a_grid"] and r2["jaccard"] > 0.7
    code, _, err = run_cli(["compare", str(ideal_dir), str(tmp_path / "missing")], capsys)
    assert code == 1 and "no results.h5" in err


def load_tube(folder, variant):
    import h5py

    with h5py.File(folder / "results.h5") as fh:
        return fh[f"{variant}/tube"][...]


def test_falsify_small_budget_and_report(weak_spec, weak_run, tmp_path, capsys):
    _, results, run = weak_run
    folder = tmp_path / "run"
    folder.mkdir()
    for name in ("results.h5", "summary.json"):
        shutil.copy(run / name, folder / name)
    code, text, err = run_cli(["falsify", str(weak_spec), "--budget", "24", "--seed", "3",
                               "--out", str(folder), "--quiet"], capsys)
    assert code == 0, err
    result = json.loads((folder / "falsify.json").read_text())
    assert result["budget"] == 24 and len(result["records"]) == 24
    assert result["failures"] == sum(r["failed"] for r in result["records"])
    assert result["renders"] == sum(r["renders"] for r in result["records"]) > 0
    assert result["grid_cells"] == 17 * 5 * 17 and result["grid_estimate_seconds"] > 0
    keys = set(result["modes_found"])
    assert "tube:nominal" in keys and any(k.startswith("vision:nominal M") for k in keys)
    tube = {r.variant.name: r.failing for r in results}["nominal"]
    grid = results[0].variant.grid
    hit = result["modes_found"]["tube:nominal"]
    assert hit["rollouts_started_inside"] == sum(bool(tube[grid.nearest_index(r["x0"])]) for r in result["records"])
    report = json.loads((folder / "report.json").read_text())  # rebuilt with the comparison
    assert report["falsify"]["budget"] == 24 and "records" not in report["falsify"]
    assert "Random forward simulation" in (folder / "report.html").read_text()
    code, _, err = run_cli(["falsify", str(weak_spec), "--budget", "2", "--run", str(tmp_path / "nothing")], capsys)
    assert code == 1 and "no results.h5" in err


@pytest.mark.slow
def test_simulate_with_camera_mask_and_blend(tmp_path, capsys):
    """The TaxiNet camera and network, every image perturbed: a masked rectangle, a blended one."""
    pytest.importorskip("sapien")
    out = tmp_path / "cam"
    code, text, err = run_cli(["simulate", str(SPECS / "taxinet.yaml"), "--from", "px=3,py=110,theta=-10",
                               "--horizon", "0.3", "--out", str(out), "--mask", "0,64,64,128:#ff0000",
                               "--blend", "192,0,256,64:night"], capsys)
    if code == 1 and ("Vulkan" in err or "rendering device" in err):
        pytest.skip(f"no Vulkan device for the renderer: {err.strip()[:200]}")
    assert code == 0, err
    record = json.loads((out / "record.json").read_text())
    assert record["perturbations"] == ["mask 0,64,64,128:#ff0000", "blend 192,0,256,64:night"]
    assert len(record["frames"]) == 3 and record["renders"] == 3 and record["blend_renders"] == 3
    import matplotlib.image as mpimg

    frame = (mpimg.imread(out / record["frames"][0])[..., :3] * 255).round().astype(int)
    assert (frame[64:128, 0:64] == [255, 0, 0]).all()  # the mask, in the saved frame the policy saw
    assert frame[0:64, 192:256].mean() < frame[0:64, 64:128].mean()  # night sky blended in, darker
    assert (out / "strip.png").exists()

"""report.hypotheses on TaxiNet with the real renderer and the shipped network, on a coarse grid: a start
entry and a box entry answered from a real run (rollouts with the camera, the ideal controller and each
counterfactual), the answers stored in the run folder and reused by `visreach report`; and every problem
of bad entries at once, in the spec's terms."""

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from visreach.analysis.data import from_h5
from visreach.analysis.trajectories import open_loop
from visreach.cli.main import main
from visreach.core.engine import verify
from visreach.core.errors import SpecError
from visreach.core.loader import load_spec

SPECS = Path(__file__).resolve().parents[2] / "specs"
COARSE = ["system.states.px.points=23", "system.states.py.points=4", "system.states.theta.points=21",
          "analysis.sample_points.px=12", "analysis.sample_points.py=4", "analysis.sample_points.theta=11",
          "analysis.sampling.mode=uniform", "report.agreement.states=0"]
TAXIWAY = ["right exit taxiway pavement over the grass", "right exit taxiway centreline"]
# the exit taxiway start of docs/taxinet.md: the morning camera loop leaves the runway, the ideal one does not
START = {"px": 3.08, "py": 204.0, "theta": 30.0}
BOX = {"px": [1.0, 7.0], "py": [195.0, 212.0], "theta": [15.0, 30.0]}

HYPOTHESES = [
    {"name": "exit-start", "suspect": "the exit taxiway is taken for the runway", "starts": [START],
     "counterfactuals": [{"name": "taxiway removed", "remove": TAXIWAY},
                         {"name": "sky corner masked", "mask": ["0,0,16,8:grey"], "control": True}]},
    {"name": "exit-box", "suspect": "the exit taxiway is taken for the runway", "box": BOX, "samples": 3,
     "counterfactuals": [{"name": "taxiway removed", "remove": TAXIWAY},
                         {"name": "no such part", "remove": ["the moon"]}]},
]


def _spec_file(folder: Path, hypotheses) -> Path:
    """specs/taxinet.yaml without its night variant, with these hypotheses, written to `folder`."""
    data = yaml.safe_load((SPECS / "taxinet.yaml").read_text())
    data["policy"]["config"]["weights"] = str(SPECS / "models" / "tiny_taxinet.pt")
    del data["variants"]["night"]
    data["report"].pop("explain", None)  # verify's own explanations: not what these tests are about
    data["report"]["hypotheses"] = hypotheses
    path = folder / "taxinet-hypotheses.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("hypotheses")
    spec = _spec_file(folder, HYPOTHESES)
    loaded = load_spec(spec, COARSE)
    verify(loaded, folder / "run", workers=1, log=lambda m: None)
    main(["report", str(spec), "--run", str(folder / "run"), "--quiet", *sum((["--set", s] for s in COARSE), [])])
    return spec, folder / "run", loaded


def _stored(run_dir: Path, name: str) -> dict:
    return json.loads((run_dir / "hypotheses" / f"{name}.json").read_text())


def test_a_start_entry_is_answered_from_rollouts(run):
    spec, run_dir, loaded = run
    j = _stored(run_dir, "exit-start")
    assert j["rollouts"]["sampled"] == 1 and j["states"][0]["start"] == START
    # the camera and the ideal controller, rolled out again here from the same start, agree with the answer
    got = {}
    for name in ("nominal", "ideal"):
        loop, counter = open_loop(loaded.variants[name])
        ro = loop.rollout(np.array([[START[n] for n in ("px", "py", "theta")]]), 8.0, 0.1, hold=True)
        got[name] = bool(ro.failed[0])
        if name == "nominal":
            counter.removed = tuple(TAXIWAY)
            without = loop.rollout(np.array([[START[n] for n in ("px", "py", "theta")]]), 8.0, 0.1, hold=True)
            got["removed"] = bool(without.failed[0])
        loop.close()
    s = j["states"][0]
    assert s["camera"]["failed"] == got["nominal"] and s["reference"]["failed"] == got["ideal"]
    assert s["vision_induced"] == (got["nominal"] and not got["ideal"])
    assert got["nominal"] and not got["ideal"], "the exit taxiway start no longer fails with the camera only"
    removed = j["counterfactuals"][0]
    assert removed["rolled"] == 1 and removed["saved"] == (0 if got["removed"] else 1)
    assert removed["renders"] > 0
    # the verdict follows from the rollouts: found only where the taxiway's removal saves it and the control does not
    control = j["counterfactuals"][1]
    assert control["control"] and control["rolled"] == 1
    expect = "found" if removed["saved"] == 1 and control["saved"] == 0 else "partly"
    assert j["verdict"] == expect, j["says"]
    assert j["crash_sites"] and j["crash_sites"][0]["hit"] == "the failure set"


def test_a_box_entry_samples_its_vision_induced_nodes(run):
    spec, run_dir, loaded = run
    j = _stored(run_dir, "exit-box")
    datas = from_h5(run_dir, loaded)
    grid = datas["nominal"].grid
    inside = np.ones(grid.shape, bool)
    for d, a in enumerate(grid.axes):
        lo, hi = BOX[a.name]
        shape = [1] * grid.ndim
        shape[d] = a.points
        inside &= ((a.nodes >= lo) & (a.nodes <= hi)).reshape(shape)
    vision = datas["nominal"].tube & ~datas["ideal"].tube
    assert j["grid"]["nodes"] == int(inside.sum()) > 1
    assert j["grid"]["vision_induced"] == int((vision & inside).sum())
    assert j["grid"]["vision_induced"] > 0, "no vision-induced node in the exit taxiway box on this grid"
    assert j["rollouts"]["sampled"] == min(3, j["grid"]["vision_induced"])
    for s in j["states"]:
        idx = grid.nearest_index(s["start"])
        assert vision[idx], s["start"]  # sampled from the vision-induced nodes
        assert s["vision_induced"] == (s["camera"]["failed"] and not s["reference"]["failed"])
    induced = sum(s["vision_induced"] for s in j["states"])
    assert j["rollouts"]["vision_induced"] == induced
    assert all(c["rolled"] == induced for c in j["counterfactuals"])
    # a part the sensor does not have is said in its row; the verdict rests on the other counterfactual
    bad = j["counterfactuals"][1]
    if induced:
        assert "no scene part named 'the moon'" in bad["error"]
    assert j["verdict"] in ("found", "partly", "not found")
    if induced == 0:
        assert j["verdict"] == "not found"


def test_the_report_shows_the_answers_and_reuses_them(run, capsys):
    spec, run_dir, loaded = run
    report = json.loads((run_dir / "report.json").read_text())
    shown = {h["name"]: h for h in report["hypotheses"]}
    assert set(shown) == {"exit-start", "exit-box"}
    for name, h in shown.items():
        assert h["verdict"] == _stored(run_dir, name)["verdict"]
    assert report["renders_for_hypotheses"] == sum(_stored(run_dir, n)["renders"] for n in shown)
    html = (run_dir / "report.html").read_text()
    assert "exit-start" in html and "taxiway removed" in html
    before = {n: (run_dir / "hypotheses" / f"{n}.json").read_text() for n in shown}
    sets = sum((["--set", s] for s in COARSE), [])
    # `report` without simulating re-renders the stored answers, rolling nothing out
    (run_dir / "report.json").unlink()
    capsys.readouterr()
    main(["report", str(spec), "--run", str(run_dir), "--no-simulate", *sets])
    log = "".join(capsys.readouterr())
    assert "rolled out with" not in log, log
    again = {h["name"]: h for h in json.loads((run_dir / "report.json").read_text())["hypotheses"]}
    assert {n: h["says"] for n, h in again.items()} == {n: h["says"] for n, h in shown.items()}
    # testing them again finds both answers stored under the same keys
    main(["explain", str(spec), "--run", str(run_dir), "--hypotheses", "--no-report", *sets])
    log = "".join(capsys.readouterr())
    reused = [line for line in log.splitlines() if line.startswith("hypotheses: ") and line.endswith("(stored answer reused)")]
    assert len(reused) == 2 and "rolled out with" not in log, log
    assert {n: (run_dir / "hypotheses" / f"{n}.json").read_text() for n in shown} == before
    # a changed entry is tested again: its stored answer was made under another key
    changed = ["report.hypotheses.1.seed=5", *COARSE]
    main(["report", str(spec), "--run", str(run_dir), "--no-simulate", *sum((["--set", s] for s in changed), [])])
    report = json.loads((run_dir / "report.json").read_text())
    shown = {h["name"]: h for h in report["hypotheses"]}
    assert shown["exit-box"]["verdict"] is None and "not tested" in shown["exit-box"]["skipped"]
    # the other entry's answer does not depend on this one: still shown from the store
    assert shown["exit-start"]["verdict"] == _stored(run_dir, "exit-start")["verdict"]


def _problems(hypotheses) -> list[str]:
    data = yaml.safe_load((SPECS / "taxinet-ideal.yaml").read_text())
    data["variants"] = {"ideal": {"policy": {"type": "state-feedback", "config": {"law": {"phi": "-0.7 * px"}}}}}
    data["report"]["hypotheses"] = hypotheses
    from visreach.core.loader import load_spec_text

    with pytest.raises(SpecError) as exc:
        load_spec_text(yaml.safe_dump(data, sort_keys=False), SPECS)
    return [f"{i.path}: {i.message}" for i in exc.value.issues]


def test_bad_entries_are_refused_all_at_once():
    cf = [{"mask": ["0,0,8,8:grey"]}]
    got = _problems([
        {"name": "edge", "suspect": "s", "box": {"px": [1, 5]}, "counterfactuals": cf},
        {"name": "edge", "suspect": "same name", "box": {"q": [0, 1], "px": [40, 50]}, "counterfactuals": cf},
        {"name": "start", "suspect": "s", "starts": [{"px": 1, "py": 300}], "variant": "ideal",
         "counterfactuals": [{"blend": ["0,0,8,8:night:0.5"]}]},
        {"name": "nothing", "suspect": "s", "counterfactuals": cf},
        {"name": "dusk", "suspect": "s", "box": {}, "variant": "dusk", "counterfactuals": cf},
    ])
    text = "\n".join(got)
    expected = [
        "report.hypotheses[1].name: hypothesis 'edge' is already entry 0",
        "report.hypotheses[1].box.q: 'q' is not a state",
        "report.hypotheses[1].box.px: [40, 50] lies outside the grid's range [-11, 11]",
        "report.hypotheses[2].starts[0].py: outside the grid's range [100, 250]",
        "report.hypotheses[2].starts[0]: a start names every state; this one lacks theta",
        "report.hypotheses[2].variant: 'ideal' is the reference variant",
        "report.hypotheses[2].counterfactuals[0].blend[0]: no variant named 'night' to blend towards",
        "report.hypotheses[3]: give the states to test: starts (a list of states) or a box",
        "report.hypotheses[4].variant: no variant named 'dusk'",
    ]
    for e in expected:
        assert e in text, f"{e!r} not in:\n{text}"
    assert len(got) == len(expected), text


def test_bad_counterfactuals_are_refused_in_the_specs_terms():
    got = "\n".join(_problems([
        {"name": "a", "suspect": "s", "box": {"px": [1, 5]}, "counterfactuals": [
            {"mask": ["0,0,8:grey"]}, {}, {"blend": ["0,0,8,8:ideal:2"]}, {"recolour": {"sky": [2, 0, 0]}},
            {"set": ["no equals sign"]}]},
        {"name": "b", "suspect": "s", "box": {"px": [1, 5]}, "counterfactuals": [], "samples": 0},
    ]))
    for e in ["report.hypotheses[0].counterfactuals[0].mask[0]: write it as X0,Y0,X1,Y1:COLOUR",
              "report.hypotheses[0].counterfactuals[1]: a counterfactual must change something",
              "report.hypotheses[0].counterfactuals[2].blend[0]: the weight after the variant must be a number in [0, 1]",
              "report.hypotheses[0].counterfactuals[3].recolour: colours are RGB in [0, 1]: sky",
              "report.hypotheses[0].counterfactuals[4].set[0]: write it as KEY=VALUE",
              "report.hypotheses[1].counterfactuals", "report.hypotheses[1].samples"]:
        assert e in got, f"{e!r} not in:\n{got}"


def test_a_spec_change_answers_a_state_feedback_hypothesis(tmp_path):
    """No renderer: a sluggish state-feedback loop against the paper's gains. Its failures near the edge are
    vision-induced only by name; the counterfactual that restores the gains saves each of them, and a mask,
    which needs images, is said in its row and not tried."""
    from visreach.analysis.hypotheses import run_hypotheses

    data = yaml.safe_load((SPECS / "taxinet-ideal.yaml").read_text())
    data["policy"]["config"]["law"]["phi"] = "-0.3 * px - 0.2 * theta"
    data["variants"] = {"ideal": {"policy": {"type": "state-feedback",
                                             "config": {"law": {"phi": "-0.74 * px - 0.44 * theta"}}}}}
    data["report"]["hypotheses"] = [
        {"name": "sluggish", "suspect": "the gains are too small", "box": {"px": [4, 9], "theta": [10, 30]},
         "samples": 5, "counterfactuals": [
             {"name": "paper gains", "set": ["policy.config.law.phi=-0.74 * px - 0.44 * theta"]},
             {"name": "no steering", "set": ["policy.config.law.phi=0"], "control": True},
             {"name": "a mask", "mask": ["0,0,4,4:grey"]}]}]
    spec = tmp_path / "sluggish.yaml"
    spec.write_text(yaml.safe_dump(data, sort_keys=False))
    loaded = load_spec(spec, ["system.states.px.points=21", "system.states.py.points=11",
                              "system.states.theta.points=21"])
    verify(loaded, tmp_path / "run", workers=1, log=lambda m: None)
    (j,) = run_hypotheses(loaded, from_h5(tmp_path / "run", loaded), tmp_path / "run", log=lambda m: None)
    assert j["rollouts"]["sampled"] == 5 and j["rollouts"]["vision_induced"] == 5
    gains, none, mask = j["counterfactuals"]
    assert gains["saved"] == 5 and none["saved"] == 0  # without steering the aircraft heading out leaves the runway
    assert "not images" in mask["error"]
    assert j["verdict"] == "found" and "with paper gains, 5 of 5 (100%) succeed" in j["says"]
    # the same entry with the control saving them too is only partly found
    data["report"]["hypotheses"][0]["counterfactuals"][1]["set"] = ["policy.config.law.phi=-0.8 * px - 0.5 * theta"]
    spec.write_text(yaml.safe_dump(data, sort_keys=False))
    loaded = load_spec(spec, ["system.states.px.points=21", "system.states.py.points=11",
                              "system.states.theta.points=21"])
    (j,) = run_hypotheses(loaded, from_h5(tmp_path / "run", loaded), tmp_path / "run", log=lambda m: None)
    assert j["verdict"] == "partly" and "so do 5 of 5 (100%) with the control" in j["says"], j["says"]


def test_a_part_name_split_by_a_yaml_flow_list_is_said_to_be():
    from visreach.analysis.hypotheses import _no_part
    names = ["high table leg at (7.4, 1.8)", "pole at (4.5, 3.5)"]
    split = _no_part("high table leg at (7.4", names)
    assert "'high table leg at (7.4, 1.8)'" in split and "must be quoted" in split
    assert "must be quoted" not in _no_part("the moon", names)


def test_a_partly_verdict_says_where_the_best_counterfactuals_rollouts_still_end():
    from types import SimpleNamespace

    from visreach.analysis.hypotheses import _verdict
    h = SimpleNamespace(starts=[], saves=0.7)
    grid = {"nodes": 10, "vision_induced": 4}
    rolls = {"sampled": 4, "vision_induced": 4, "from": "its vision-induced grid nodes"}
    sites = [{"hit": "glass sill at (9.0, 6.0)", "rollouts": 4}]
    drawn = {"name": "the pane drawn", "control": False, "error": None, "saved": 1, "rolled": 4, "share": 0.25,
             "still_failing": [{"hit": "wall at (10.8, 4.0)", "rollouts": 2}, {"hit": "no goal within the horizon",
                                                                                 "rollouts": 1}]}
    verdict, says = _verdict(h, grid, rolls, sites, [drawn])
    assert verdict == "partly"
    assert "1 of 4 (25%) succeed, the others ending at wall at (10.8, 4.0) (2); no goal within the horizon (1)" in says

"""`visreach explain` on TaxiNet with the real renderer and the shipped network, on a small grid:
every mode it confirms gets a verdict within the budget, with its maps and blend sweep."""

import json
from pathlib import Path

import pytest

from visreach.cli.main import main
from visreach.core.engine import verify
from visreach.core.loader import load_spec

SPECS = Path(__file__).resolve().parents[2] / "specs"
SMALL = ["system.states.px.points=23", "system.states.py.points=4", "system.states.theta.points=21",
         "analysis.sample_points.px=12", "analysis.sample_points.py=4", "analysis.sample_points.theta=11",
         "analysis.sampling.mode=uniform"]
VERDICTS = ("caused by region [", "no single region explains it")


@pytest.mark.slow
def test_every_confirmed_taxinet_mode_gets_a_verdict(tmp_path, capsys):
    loaded = load_spec(SPECS / "taxinet.yaml", SMALL)
    loaded.variants.pop("night")
    verify(loaded, tmp_path / "run", workers=1, log=lambda m: None)
    main(["explain", str(SPECS / "taxinet.yaml"), "--run", str(tmp_path / "run"), "--no-report",
          "--max-renders", "1500"])
    out = capsys.readouterr().out
    assert "budget per mode 1500 renders" in out
    found = [json.loads(p.read_text()) for p in sorted((tmp_path / "run" / "explain").glob("*.json"))]
    assert found
    explained = [j for j in found if j["status"] == "explained"]
    assert explained, [(j["mode"], j["status"], j["evidence"]) for j in found]
    for j in found:
        assert j["renders"] <= 1500
    for j in explained:
        assert j["rollout"]["failed"] and not j["reference_rollout"]["failed"]
        assert j["verdict"].startswith(VERDICTS)
        assert j["error_kind"] == "estimate error"  # TinyTaxiNet declares its estimates of px and theta
        assert all(set(f["estimate_errors"]) == {"cte", "he"} for f in j["frames"])
        if j["region"] is not None:
            x0, y0, x1, y1 = j["region"]
            assert 0 <= x0 < x1 <= 256 and 0 <= y0 < y1 <= 128  # a box in the 256x128 camera image
            assert (tmp_path / "run" / "explain" / j["figures"]["blend"]).exists()
        assert (tmp_path / "run" / "explain" / j["figures"]["map"]).exists()
        # sapien-runway has scene parts: each mode is explained in them too, within the same budget
        parts = j["parts"]
        assert parts["attribution"] and all(r["part"] in parts["names"] for r in parts["attribution"])
        assert parts["counterfactual"]["verdict"] or parts["notes"]
        assert j["verdicts"][-1] == j["verdict"]


@pytest.mark.slow
def test_verify_explains_the_taxinet_modes_within_its_budget(tmp_path):
    """The shipped spec's report.explain.budget, made small: verify itself explains every confirmed
    mode (or each sub-mode of a split one) with the real renderer and network, within the budget,
    from frames before the point of no return."""
    import numpy as np

    from visreach.analysis.data import from_h5
    from visreach.analysis.no_return import ReferenceTube
    from visreach.api import verify as verify_with_report

    budget = 3000
    loaded = load_spec(SPECS / "taxinet.yaml", SMALL + [f"report.explain.budget.renders={budget}",
                                                        "report.explain.budget.seconds=300"])
    loaded.variants.pop("night")
    run = tmp_path / "run"
    verify_with_report(loaded, run, workers=1, log=lambda m: None)
    report = json.loads((run / "report.json").read_text())
    spent = report["explain_run"]
    assert spent["budget"] == {"renders": budget, "seconds": 300.0}
    assert spent["renders"] <= budget
    findings = [m for fs in report["failure_sets"] if fs["kind"] == "vision" for m in fs["modes"]
                if m["status"] == "confirmed"]
    assert findings and all("mechanisms" in m for m in findings)
    rows = report["explanations"]
    assert rows and all(r["status"] not in ("not explained", None) for r in rows), rows
    tube = ReferenceTube(from_h5(run, loaded)["ideal"])
    for p in sorted((run / "explain").glob("vision_*.json")):
        j = json.loads(p.read_text())
        if j["status"] != "explained":
            continue
        assert j["verdicts"]
        frames = np.array([[f["state"][n] for n in ("px", "py", "theta")] for f in j["frames"]])
        assert not tube(frames).any(), j["frames_window"]
        assert all(f["time_s"] < j["frames_window"]["no_return_s"] for f in j["frames"])
    html = (run / "report.html").read_text()
    assert "Why each mode fails" in html and "Not explained yet" not in html


@pytest.mark.slow
def test_a_taxinet_difference_mode_carries_a_coverage_verdict_in_report_json(tmp_path):
    """Morning and night with the real renderer and network on a small grid, the ideal variant left out
    (so verify has no vision-induced mode to spend its budget on, only the modes where one of the two
    fails and the other does not): each such mode verify explains carries a training-coverage verdict
    from TinyTaxiNet's recipe poses under its own time of day and its penultimate features, with the
    point of no return read from the other variant's tube."""
    from visreach.api import verify as verify_with_report

    loaded = load_spec(SPECS / "taxinet.yaml", SMALL + ["report.hypotheses=[]", "report.agreement.states=0",
                                                        "report.explain.budget.renders=8000",
                                                        "report.explain.budget.seconds=300"])
    loaded.variants.pop("ideal")
    run = tmp_path / "run"
    verify_with_report(loaded, run, workers=1, log=lambda m: None)
    report = json.loads((run / "report.json").read_text())
    assert report["explain_run"]["renders"] <= 8000
    rows = [r for r in report["explanations"] if r["set"].startswith("diff:") and r["status"] == "explained"]
    assert rows, report["explain_run"]
    forms = ("outside the training data", "inside the training data", "no farther from the training data")
    for r in rows:
        (cov,) = [k for k in r["kinds"] if k["kind"] == "training coverage"]
        assert cov["verdict"] and cov["verdict"].startswith(forms), cov
    for p in sorted((run / "explain").glob("diff_*.json")):
        j = json.loads(p.read_text())
        if j["status"] != "explained":
            continue
        c = j["coverage"]
        assert "reproduced from the recipe and seed 0 in tiny_taxinet.json" in c["source"]
        own = {"nominal": 9.0, "night": 21.0}[j["variant"]]
        assert c["compared_with"] == f"the training poses under this variant's condition (time_of_day {own})"
        assert c["training_poses"] == 4000 and c["features"]["dims"] == 8
        assert c["point_of_no_return"]["by"] == f"the {j['reference']} tube"
        assert c["failing"]["time_s"] <= c["point_of_no_return"]["time_s"]

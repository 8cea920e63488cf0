"""`visreach explain` in scene parts, on the synthetic `stripe-scene` camera (explain_synth.py): a
failure caused by one named part (the distractor square: removing it from the scene saves the loop,
removing any of the five dark markers of its size does not), and one caused by a missing part (the
centreline stripe out of view), which only the visibility comparison names."""

import json

import pytest

import explain_synth as S
from test_explain import _run, explain, plugins, stored  # noqa: F401  (plugins: a fixture)

MARKERS = {f"marker {k}" for k in range(1, 6)}


@pytest.fixture(scope="module")
def part_run(plugins, tmp_path_factory):  # noqa: F811
    return _run(tmp_path_factory, "parts", S.spec_text(sensor="stripe-scene"))


@pytest.fixture(scope="module")
def missing_run(plugins, tmp_path_factory):  # noqa: F811
    """No distractor (it is drawn in the ground's colour); the stripe leaves the view beyond 6 m."""
    return _run(tmp_path_factory, "missing", S.spec_text(sensor="stripe-scene", camera="{brightness: 40, view_m: 6.0}"))


def _explained(run) -> list[dict]:
    return [j for j in stored(run) if j["status"] == "explained"]


def test_the_part_that_causes_the_failure_is_named_and_control_parts_do_not_save_it(part_run, capsys):
    spec, run = part_run
    out = explain(capsys, spec, run, "--variant", "nominal")
    done = _explained(run)
    assert done, out
    for j in done:
        p = j["parts"]
        assert p["attribution"][0]["part"] == "distractor square"  # its removal cuts the error most
        cf = p["counterfactual"]
        assert cf["caused"] and cf["part"] == "distractor square", cf
        assert cf["verdict"].startswith("caused by the distractor square: removing it from the scene turns the failure")
        (saved,) = [t for t in cf["tried"] if t["part"] == "distractor square"]
        assert not saved["failed"]  # the whole closed loop re-rendered without it succeeds
        controls = [c for c in cf["controls"] if c["control_for"] == "distractor square"]
        area = {r["part"]: r["area"] for r in p["attribution"]}
        assert len(controls) == 5 and len({c["part"] for c in controls} & MARKERS) >= 4
        for c in controls:  # of about the square's area (the markers; the stripe, 3 pixels by 32)
            assert 0.5 <= area[c["part"]] / area["distractor square"] <= 2.0
            assert c["failed"]
        assert "removing any of 5 control parts of the nearest image area does not (the " in cf["verdict"]
        assert j["verdicts"][0] == cf["verdict"] and j["parts_caused"]
        assert j["renders"] <= 3000
    html = (run / "report.html").read_text()
    assert "caused by the distractor square" in html
    report = json.loads((run / "report.json").read_text())
    rows = [r for r in report["explanations"] if r.get("status") == "explained"]
    assert rows and all(r["verdicts"][0].startswith("caused by the distractor square") for r in rows)


def test_a_failure_from_a_missing_part_is_named_by_visibility(missing_run, capsys):
    spec, run = missing_run
    out = explain(capsys, spec, run, "--variant", "nominal", "--no-report")
    done = _explained(run)
    assert done, out
    for j in done:
        p = j["parts"]
        assert not p["counterfactual"]["caused"]  # removing what is there saves nothing
        vis = p["visibility"]
        assert vis["part"] == "centreline stripe" and vis["missing"], vis
        assert vis["safe"]["centreline stripe"] >= 0.9 > 0.5 >= vis["failing"]["centreline stripe"]
        assert vis["neighbours"]  # succeeding neighbours were found and rolled out
        assert vis["verdict"].startswith("the centreline stripe is in view in ")
        assert "of the failing frames and 100% of the safe neighbours'" in vis["verdict"]
        assert vis["verdict"] in j["verdicts"]


def test_the_conformance_kit_checks_the_scene_parts_contract():
    import numpy as np

    from visreach.core.contracts import System
    from visreach.testing.conformance import check_sensor
    from visreach.testing.conformance.report import ConformanceError

    system = System(states=("px", "py", "theta"), controls=("phi",), parameters={}, dynamics={}, spec_dir=S.__file__,
                    depends_on=("px", "py", "theta"))
    states = np.array([[0.0, 120.0, 0.0], [3.0, 200.0, 5.0], [-4.0, 110.0, -5.0], [7.0, 150.0, 0.0]])
    report = check_sensor(S.StripeScene, {"view_m": 6.0}, system, states, spawn=False, descriptions=False)
    assert "scene parts" in report.passed

    with pytest.raises(ConformanceError) as err:
        check_sensor(S.OffByOne, {}, system, states, spawn=False, descriptions=False)
    assert err.value.check == "scene parts" and "index into names" in str(err.value)


def test_the_verdict_when_no_part_saves_the_loop_reads_well_for_one_part_and_for_several():
    from visreach.analysis.parts import none_tried

    assert none_tried(["grass"]) == ("the one part tried, the grass, does not explain it: with it removed from the "
                                     "scene the rollout still fails")
    assert none_tried(["grass", "edge lights"]) == ("none of the 2 parts tried explains it: with each removed from "
                                                    "the scene (grass, edge lights), the rollout still fails")

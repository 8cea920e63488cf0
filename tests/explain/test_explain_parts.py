"""`visreach explain` in scene parts, on the synthetic `stripe-scene` camera (explain_synth.py): a
failure caused by one named part (the distractor square: removing it from the scene saves the loop,
removing any of the five dark markers of its size does not), and one caused by a missing part (the
centreline stripe out of view), which only the visibility comparison names, proved by rollouts of the
safe neighbours with the stripe removed from the scene (they fail; without a marker they do not). Then
the proof's rule on hand-given outcomes, and the bound on a control part's area."""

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


@pytest.fixture(scope="module")
def missing_run_again(plugins, tmp_path_factory):  # noqa: F811
    """The same scene in a run folder of its own (its explanations are made afresh, with a small budget)."""
    return _run(tmp_path_factory, "missing-again", S.spec_text(sensor="stripe-scene",
                                                               camera="{brightness: 40, view_m: 6.0}"))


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
        if j["caused"]:  # the proved box, in the scene's words: the parts it shows, recounted from the labels
            _box_in_parts(j)
    assert any(j["caused"] for j in done), [j["verdict"] for j in done]
    html = (run / "report.html").read_text()
    assert "caused by the distractor square" in html
    report = json.loads((run / "report.json").read_text())
    rows = [r for r in report["explanations"] if r.get("status") == "explained"]
    assert rows and all(r["verdicts"][0].startswith("caused by the distractor square") for r in rows)


def _box_in_parts(j: dict) -> None:
    import numpy as np

    reg = j["parts"]["region"]
    x0, y0, x1, y1 = reg["box"]
    assert reg["box"] == j["region"]
    states = np.array([[f["state"][n] for n in ("px", "py", "theta")] for f in j["frames"]])
    labels = S.StripeScene(S.SceneConfig(), None).draw(states)[1][:, y0:y1, x0:x1]
    counts = {S.PART_NAMES[k]: (labels == k).mean() for k in range(len(S.PART_NAMES))}
    assert {r["part"]: round(r["share"], 9) for r in reg["shows"]} == {
        p: round(float(c), 9) for p, c in counts.items() if c >= 0.05}
    assert reg["shows"][0]["part"] == "distractor square"  # the box is fitted round the square
    assert reg["removed"] == [r["part"] for r in reg["shows"]]  # every part of this scene is removable
    if reg["removed"] == ["distractor square"]:  # its own counterfactual's rollout, reused
        assert reg["outcome"]["failed"] is False
        assert j["verdict"].endswith("; removing the distractor square from the scene saves it too")
    assert j["verdict"].startswith(f"caused by region {j['region']}, which shows the distractor square (")


def test_a_proved_box_is_said_in_the_parts_it_shows_and_what_removing_them_did():
    import numpy as np

    from visreach.analysis.perturb import Rect
    from visreach.analysis.region_parts import removal_text, shown, shows_text

    labels = np.zeros((2, 4, 8), np.int32)
    labels[:, :, 4:] = 1  # the right half: part 1
    labels[0, 0, 7] = 2  # one pixel of part 2: under the share that is named
    rows = shown(labels, ("grass", "edge lights", "sky"), Rect(2, 0, 8, 4))
    assert [(r["part"], round(r["share"], 4)) for r in rows] == [("edge lights", 0.6458), ("grass", 0.3333)]
    reg = {"shows": rows, "removed": ["edge lights", "grass"], "outcome": {"failed": True}}
    assert shows_text(reg) == ", which shows the edge lights (65%) and the grass (33%) at the frames"
    assert removal_text(reg) == ("; removing the edge lights and the grass from the scene together does not (the loop "
                                 "still fails): what the policy reacts to is how that part of the image looks, not "
                                 "whether they are there")
    assert removal_text(dict(reg, removed=["grass"], outcome={"failed": False})) == (
        "; removing the grass from the scene saves it too")
    assert removal_text(dict(reg, removed=[])) == "; the edge lights and the grass cannot be taken out of the scene"
    assert removal_text(dict(reg, outcome=None)) == ""  # the budget ran out: nothing claimed
    assert shows_text(None) == removal_text(None) == ""


def test_a_failure_from_a_missing_part_is_named_by_visibility(missing_run, capsys):
    spec, run = missing_run
    out = explain(capsys, spec, run, "--variant", "nominal")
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
        # proved: the safe neighbours, re-rendered without the stripe, fail; without a marker they do not
        assert vis["proved"] and vis["proved_part"] == "centreline stripe", vis["verdict"]
        (proof,) = vis["proofs"]
        assert proof["missing"] and proof["rule"] == "proved" and proof["neighbours"] == len(vis["neighbours"])
        fails = [r["failed"] for r in proof["removed"]]
        assert 2 * sum(fails) > len(fails)
        assert len(proof["controls"]) == 5 and {c["part"] for c in proof["controls"]} <= MARKERS | {"distractor square"}
        for c in proof["controls"]:
            assert not any(r["failed"] for r in c["outcomes"]) and 0.1 <= c["ratio"] <= 10
        assert (f"; proved: with the centreline stripe removed from the scene, {sum(fails)} of the {len(fails)} safe "
                "neighbours fail; removing any of 5 control parts of the nearest image area fails none (the ") \
            in vis["verdict"]
        kinds = {k["kind"]: k for k in j["kinds"]}
        assert kinds["visibility"]["names_cause"] and not kinds["scene parts"]["names_cause"]
        assert j["chosen_kind"] == "visibility" and j["chosen"] == vis["verdict"]
    html = (run / "report.html").read_text()
    assert "(visibility: proved by rollouts with the part removed from the scene, against control parts)" in html
    assert "Rollouts that test the visibility" in html and "control for the centreline stripe" in html


def test_a_visibility_finding_the_budget_leaves_unproved_is_evidence_not_the_chosen_cause(missing_run_again, capsys):
    """The same missing stripe with a render budget that pays for the explanation and the comparison but
    not for every rollout of the proof: the finding is kept, said to be not proved, and not chosen."""
    spec, run = missing_run_again
    out = explain(capsys, spec, run, "--variant", "nominal", "--no-report", "--max-renders", 1400)
    done = _explained(run)
    assert done, out
    for j in done:
        vis = j["parts"]["visibility"]
        assert vis["part"] == "centreline stripe" and vis["missing"], vis
        assert not vis["proved"] and vis["proofs"][-1]["rule"] == "budget", vis
        assert vis["verdict"].startswith(vis["finding"] + "; not proved: ")
        assert "the render budget ran out" in vis["verdict"]
        assert "the render budget ran out during the rollouts that test the visibility" in j["parts"]["notes"]
        kinds = {k["kind"]: k for k in j["kinds"]}
        assert not kinds["visibility"]["names_cause"] and kinds["visibility"]["verdict"] == vis["verdict"]
        assert j["chosen_kind"] != "visibility" and j["chosen"] != vis["verdict"]
        assert j["cut_short"] and j["renders"] <= 1400


def test_the_proof_rule_on_hand_given_outcomes():
    from visreach.analysis.visibility_proof import CONTROL, NO_CONTROL, NO_EFFECT, PROVED, decide

    # a strict majority of the loops must flip with the part removed, none with any control removed
    assert decide([True, True, False], {"a": [False] * 3, "b": [False] * 3}) == PROVED
    assert decide([True], {"a": [False]}) == PROVED  # the one failing loop, saved
    assert decide([True, False], {"a": [False, False]}) == NO_EFFECT  # 1 of 2 is no majority
    assert decide([False, False, False], {}) == NO_EFFECT
    assert decide([], {}) == NO_EFFECT
    assert decide([True, True, True], {}) == NO_CONTROL  # nothing to weigh it against
    assert decide([True, True, True], {"a": [False] * 3, "b": [False, True, False]}) == CONTROL


def _outcomes(table: dict):
    """A rollout runner on hand-given outcomes (part removed -> failed per loop), recording the calls."""
    calls = []

    def run(removed):
        calls.append(removed[0])
        return [{"failed": f, "failure_time_s": 2.0 if f else None} for f in table[removed[0]]]
    return run, calls


def test_a_missing_part_is_proved_only_when_the_neighbours_fail_without_it_and_not_without_a_control():
    from visreach.analysis.visibility_proof import prove_missing

    area = {"centreline": 0.02, "edge": 0.03, "bar": 0.01, "sign": 0.015, "asphalt": 0.6}
    removable = tuple(area)
    run, calls = _outcomes({"centreline": [True, True, False], "edge": [False] * 3, "bar": [False] * 3,
                            "sign": [False] * 3, "asphalt": [True] * 3})
    got = prove_missing("centreline", [{}] * 3, run, area, removable, 5, 10.0)
    # the asphalt, 30x the centreline's area, is no control of similar area: the three within 10x are
    assert got["proved"] and calls == ["centreline", "sign", "edge", "bar"], got
    assert got["text"] == ("proved: with the centreline removed from the scene, 2 of the 3 safe neighbours fail; "
                           "removing any of 3 control parts of the nearest image area fails none (the sign, 0.75x its "
                           "area, the edge, 1.5x its area, the bar, 0.5x its area; no other removable part in view is "
                           "within 10x its area)")
    run, calls = _outcomes({"centreline": [True, True, True], "edge": [False, True, False], "sign": [False] * 3})
    got = prove_missing("centreline", [{}] * 3, run, area, removable, 5, 10.0)
    assert not got["proved"] and got["rule"] == "control flips"
    assert calls == ["centreline", "sign", "edge"]  # it stops at the first control that fails a neighbour
    assert got["text"].endswith("but removing the edge (a control part, 1.5x its area) fails 1 of them too")
    run, calls = _outcomes({"centreline": [False, True, False]})
    got = prove_missing("centreline", [{}] * 3, run, area, removable, 5, 10.0)
    assert got["rule"] == "no effect" and calls == ["centreline"]  # no control is rolled out
    assert got["text"] == ("not proved: with the centreline removed from the scene, 1 of the 3 safe neighbours fails "
                           "(a majority must)")
    assert prove_missing("sky", [{}] * 3, run, area, removable, 5, 10.0)["rule"] == "not removable"


def test_a_part_also_missing_from_the_failing_view_is_a_co_suspect_not_a_control():
    """Morning M1a of the shipped run: the failing loop sees neither the right edge line nor the aiming-point
    bar its neighbours see; removing the bar breaks the neighbours too, but that does not count against the
    edge line: the bar is another missing part, not a part both loops see."""
    from visreach.analysis.visibility_proof import co_suspects, prove_missing

    vis = {"failing": {"edge": 0.0, "bar": 0.0, "lights": 1.0, "centreline": 0.0, "sky": 1.0},
           "safe": {"edge": 1.0, "bar": 0.95, "lights": 0.65, "centreline": 0.36, "sky": 1.0}}
    assert co_suspects(vis, missing=True) == ("edge", "bar")  # the centreline's 36 points are under the gap
    assert co_suspects(vis, missing=False) == ()  # the lights' 35 points the other way too
    area = {"edge": 0.02, "bar": 0.03, "lights": 0.01, "centreline": 0.015}
    run, calls = _outcomes({"edge": [True] * 3, "bar": [True] * 3, "lights": [False] * 3, "centreline": [False] * 3})
    got = prove_missing("edge", [{}] * 3, run, area, tuple(area), 5, 10.0, co_suspects(vis, True))
    assert got["proved"] and "bar" not in calls and calls == ["edge", "centreline", "lights"], got
    assert got["text"].endswith("(not used as controls, being out of the failing view too: the bar)")
    run, calls = _outcomes({"edge": [True] * 3, "bar": [True] * 3, "lights": [False] * 3, "centreline": [False] * 3})
    without = prove_missing("edge", [{}] * 3, run, area, tuple(area), 5, 10.0)  # as before: the bar a control
    assert not without["proved"] and without["rule"] == "control flips" and calls == ["edge", "centreline", "bar"]


def test_a_present_part_reuses_the_scene_parts_rollouts_and_spends_what_is_left():
    from visreach.analysis.visibility_proof import prove_present

    area = {"taxiway": 0.05, "edge": 0.04, "bar": 0.02, "grass": 0.3}
    known = {"taxiway": {"failed": False, "failure_time_s": None}, "edge": {"failed": True, "failure_time_s": 1.0}}
    calls, budget = [], [1, 1]

    def run(removed):  # two more rollouts paid for, then the budget is spent
        calls.append(removed[0])
        if not budget:
            return None
        budget.pop()
        return {"failed": True, "failure_time_s": 1.5}
    got = prove_present("taxiway", run, known, area, tuple(area), 5, 10.0)
    assert got["proved"] and got["reused"] == 2 and calls == ["bar", "grass"], got  # taxiway, edge reused
    assert got["text"].startswith("proved: removing the taxiway from the scene turns the failure into a success; "
                                  "removing any of 3 control parts of the nearest image area does not (the edge, ")
    calls.clear()
    got = prove_present("taxiway", run, known, area, tuple(area), 5, 10.0)
    assert not got["proved"] and got["rule"] == "budget" and calls == ["bar"]
    assert got["text"] == ("not proved: removing the taxiway from the scene turns the failure into a success, but the "
                           "render budget ran out after 1 of 3 control parts")


def test_control_parts_are_within_the_area_bound_and_a_part_with_none_is_not_called_the_cause():
    from visreach.analysis.parts import PartOptions, controls_for, counterfactuals

    area = {"line": 0.01, "bar": 0.012, "asphalt": 0.43, "sky": 0.2, "sign": 0.05}
    assert controls_for("line", area, tuple(area), 5) == ["bar", "sign"]  # the asphalt (43x) and sky (20x) are not
    assert controls_for("line", area, tuple(area), 5, max_ratio=50) == ["bar", "sign", "sky", "asphalt"]
    rows = [{"part": "line", "area": 0.01, "removal_cut": 1.0}]
    saved = lambda removed: {"failed": False, "failure_time_s": None}  # noqa: E731
    cf = counterfactuals(rows, ("line", "asphalt"), 2.0, saved, PartOptions(), {"line": 0.01, "asphalt": 0.43})
    assert not cf["caused"] and cf["part"] == "line" and cf["controls"] == []
    assert cf["verdict"] == ("removing the line turns the failure into a success, but no other removable part in view "
                             "is within 10x its area to compare with: not shown to be the one cause")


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

"""Training coverage for difference modes (the states that fail with one camera variant and not with
another one setting apart), on the synthetic `stripe-scene` camera (explain_synth.py): in the nominal
variant the centreline stripe leaves the view beyond 6 m of cross-track error, in `wide` it never does
(view_m 100, the one setting they differ in), and the policy declares its training poses only where
the stripe is in view (|px| <= 6 m). verify's own explanations then reach the modes where nominal fails
and wide does not, after the vision-induced ones: each carries a coverage verdict naming the failure
as outside the training data, with its point of no return read from the wide tube."""

import json

import pytest

import explain_synth as S
from test_explain import _run, plugins, stored  # noqa: F401  (plugins: a fixture)

CAMERA = "{brightness: 40, view_m: 6.0}"  # no distractor; the stripe in view while |px| <= 6 m
WIDE = "  wide:\n    sensor: {config: {view_m: 100.0}}\n"
BUDGET = 40000


@pytest.fixture(scope="module")
def wide_run(plugins, tmp_path_factory):  # noqa: F811
    text = S.spec_text("{trained: {px: [-6, 6]}}", CAMERA, sensor="stripe-scene", policy="covered-centroid-policy",
                       variants=WIDE)
    return _run(tmp_path_factory, "wide", text + f"report:\n  explain:\n    budget: {{renders: {BUDGET}}}\n")


def test_verify_explains_the_difference_modes_after_the_vision_induced_ones(wide_run):
    spec, run = wide_run
    report = json.loads((run / "report.json").read_text())
    spent = report["explain_run"]
    assert spent["renders"] <= BUDGET and spent["within_budget"] and not spent["skipped"]
    sets = [e["set"] for e in spent["modes"]]
    diff = [m for fs in report["failure_sets"] if fs["key"] == "diff:nominal-wide" for m in fs["modes"]
            if m["status"] == "confirmed"]
    assert diff and "diff:nominal-wide" in sets, sets
    # the findings (vision-induced) come first: the budget reaches the differences with what they leave
    first = sets.index("diff:nominal-wide")
    assert first > 0 and all(s.startswith("vision:") for s in sets[:first])
    assert all(s.startswith("diff:") for s in sets[first:])
    # the two variants are one setting apart: the other differences (wide fails, nominal does not) hold nothing
    assert {s for s in sets if s.startswith("diff:")} == {"diff:nominal-wide"}


def test_a_difference_mode_carries_a_coverage_verdict_in_report_json(wide_run):
    spec, run = wide_run
    report = json.loads((run / "report.json").read_text())
    rows = [r for r in report["explanations"] if r["set"] == "diff:nominal-wide"]
    assert rows and all(r["status"] == "explained" for r in rows), rows
    for r in rows:
        kinds = {k["kind"]: k for k in r["kinds"]}
        cov = kinds["training coverage"]
        assert cov["names_cause"] and cov["verdict"].startswith("outside the training data: nearest training pose px ")
        # where two variants differ the condition is tried first and chosen: wide's images save the loop
        assert kinds["conditions"]["names_cause"]
        assert r["chosen"] == kinds["conditions"]["verdict"]
        assert r["chosen"].startswith("caused by the nominal condition (view_m 6 rather than 100): with ")
    for j in (j for j in stored(run) if j.get("set") == "diff:nominal-wide"):
        c = j["coverage"]
        assert j["reference"] == "wide" and c["point_of_no_return"]["by"] == "the wide tube"
        # before its point of no return the failing loop is beyond px = 6 m, where no training pose is
        fail, safe = c["failing"], c["safe"]
        assert safe and fail["state"]["px"] > 6.0 and fail["nearest"]["px"] == pytest.approx(6.0)
        assert fail["distance"] >= 2 * max(s["distance"] for s in safe)
        assert fail["time_s"] <= c["point_of_no_return"]["time_s"] <= j["rollout"]["failure_time_s"]
        assert c["features"]["outside"]  # in the policy's features too: no stripe in the failing frames
        assert j["frames_window"]["text"].endswith("stays in the wide tube: the wide loop would no longer save it)")
        assert j["chosen_kind"] == "conditions"
    html = (run / "report.html").read_text()
    assert "nominal M1 (fails where wide does not): " in html
    # the heading says which kind the chosen verdict is and what backs it
    assert "(conditions: proved by rollouts with the other variant&#x27;s image blended in)" in html


def test_the_chosen_verdicts_note_says_whether_a_rollout_proves_it():
    from visreach.report.attribution import chosen_note

    assert chosen_note("scene parts") == " (scene parts: proved by rollouts with parts removed from the scene)"
    assert chosen_note("visibility") == (" (visibility: proved by rollouts with the part removed from the scene, "
                                         "against control parts)")
    assert chosen_note(None) == ""

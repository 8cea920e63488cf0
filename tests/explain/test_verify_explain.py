"""verify's own explanations (report.explain.budget), on the synthetic `stripe-scene` camera
(explain_synth.py) set up with two mechanisms in one connected mode: near the right edge the
centreline stripe leaves the view from py 190 on (the policy, seeing no stripe, steers right: a
failure from a missing part), and before py 180 a bright square on the left drags the estimate left
(it steers right too: a failure caused by a part). One region of failing states, two causes.
"""

import json

import numpy as np
import pytest

import explain_synth as S
from test_explain import _quiet, _run, explain, plugins  # noqa: F401  (plugins: a fixture)
from test_explain import stored as _stored
from visreach.analysis.confirm import confirm_modes
from visreach.analysis.data import from_h5, reference_of
from visreach.analysis.failures import Loops, failure_sets, find_modes
from visreach.analysis.no_return import ReferenceTube, no_return_step, window
from visreach.core.errors import SpecError
from visreach.core.loader import load_spec
from visreach.report.sections import failure_sets as section

CAMERA = "{distractor: [4, 4, 14, 14], distractor_py: [100, 180], view_m: 6.0, view_from_py: 190.0}"
BUDGET = 6000


def _spec(budget: str) -> str:
    return S.spec_text(sensor="stripe-scene", camera=CAMERA) + f"report:\n  explain:\n    budget: {budget}\n"


@pytest.fixture(scope="module")
def two_run(plugins, tmp_path_factory):  # noqa: F811
    return _run(tmp_path_factory, "two", _spec(f"{{renders: {BUDGET}}}"))


def stored(run) -> list[dict]:
    """The stored explanations (not the splits in mechanisms.json)."""
    return [j for j in _stored(run) if "tag" in j]


def _report(run) -> dict:
    return json.loads((run / "report.json").read_text())


def test_verify_explains_every_confirmed_mode_within_its_budget(two_run):
    spec, run = two_run
    report = _report(run)
    spent = report["explain_run"]
    assert spent["budget"] == {"renders": BUDGET, "seconds": None}
    assert 0 < spent["renders"] <= BUDGET and spent["within_budget"]  # no seconds in this budget
    findings = [m for fs in report["failure_sets"] if fs["kind"] == "vision" for m in fs["modes"]
                if m["status"] == "confirmed"]
    assert findings
    rows = report["explanations"]
    assert rows and all(r["status"] == "explained" and r["verdicts"] for r in rows), rows
    # the renders each explanation spent add up within the run's budget, the split's included
    assert sum(e["renders"] for e in spent["modes"]) <= spent["renders"]
    html = (run / "report.html").read_text()
    assert "Why each mode fails" in html and "Not explained" not in html
    assert f"within its budget (report.explain.budget: {BUDGET} renders)" in html


def test_a_mode_with_two_mechanisms_is_split_and_each_part_is_explained(two_run):
    spec, run = two_run
    report = _report(run)
    (mode,) = [m for fs in report["failure_sets"] if fs["key"] == "vision:nominal" for m in fs["modes"]
               if m["status"] == "confirmed"]
    split = mode["mechanisms"]
    assert split["split"] and len(split["submodes"]) == 2, split["reason"]
    by_part = {s["part"]: s for s in split["submodes"]}
    assert set(by_part) == {"distractor square", None}  # one misled by the square, one by nothing there
    # the square's sub-mode lies where the square is seen (py before 180); the other beyond it
    assert by_part["distractor square"]["bbox"]["py"][0] < 180 <= by_part[None]["bbox"]["py"][1]
    done = {j["submode"]: j for j in stored(run) if j.get("submode")}
    assert set(done) == {"a", "b"}
    square = done[by_part["distractor square"]["submode"]]
    missing = done[by_part[None]["submode"]]
    assert square["parts"]["counterfactual"]["caused"] and square["parts"]["counterfactual"]["part"] == "distractor square"
    assert not missing["parts"]["counterfactual"]["caused"]
    vis = missing["parts"]["visibility"]
    assert vis["part"] == "centreline stripe" and vis["missing"], vis
    html = (run / "report.html").read_text()
    assert "M1 holds 2 mechanisms" in html
    assert "nominal M1a: " in html and "nominal M1b: " in html


def test_the_frames_lie_before_the_point_of_no_return(two_run):
    spec, run = two_run
    loaded = load_spec(spec)
    ideal = from_h5(run, loaded)["ideal"]
    tube = ReferenceTube(ideal)
    names = list(ideal.grid.names)
    for j in stored(run):
        if j.get("status") != "explained":
            continue
        w = j["frames_window"]
        assert w["reference"] == "ideal" and w["no_return_s"] is not None
        assert "before the point of no return at t = " in w["text"] and w["text"] in j["evidence"]
        frames = np.array([[f["state"][n] for n in names] for f in j["frames"]])
        assert all(f["time_s"] < w["no_return_s"] for f in j["frames"])
        assert not tube(frames).any()  # the true state could still save the loop at every frame
        assert j["rollout"]["failure_time_s"] >= w["no_return_s"]


def test_the_point_of_no_return_is_where_the_state_stays_in_the_tube():
    assert no_return_step(np.array([False, True, False, True, True])) == 3
    assert no_return_step(np.array([True, True])) == 0
    assert no_return_step(np.array([False, False])) == 2


def test_the_frames_window_says_what_could_no_longer_save_the_loop():
    """Against the reference (the true state) and against another camera variant (a difference mode)."""
    from visreach.analysis.no_return import Window

    times = np.arange(10) * 0.1
    assert Window(0, 4, 4, "ideal").text(times).endswith(
        "before the point of no return at t = 0.4 s (from there the state stays in the ideal tube: the true state "
        "would no longer save it)")
    assert Window(0, 4, 4, "night", "the night loop").text(times).endswith(
        "(from there the state stays in the night tube: the night loop would no longer save it)")


def test_explain_reuses_what_verify_stored(two_run, capsys):
    spec, run = two_run
    before = {j["tag"]: j["key"] for j in stored(run)}
    out = explain(capsys, spec, run, "--no-report", "--max-renders", "3000")
    assert out.count("(reused)") == len(before) == 2, out
    assert "nominal M1a: " in out and "nominal M1b: " in out


def test_a_small_budget_is_respected(plugins, tmp_path_factory):  # noqa: F811
    spec, run = _run(tmp_path_factory, "small_budget", _spec("{renders: 300}"))
    spent = _report(run)["explain_run"]
    assert spent["renders"] <= 300
    assert spent["skipped"] or any(e["cut_short"] for e in spent["modes"])


def test_a_set_smaller_than_the_listing_threshold_still_shows_its_largest_region(two_run):
    spec, run = two_run
    loaded = load_spec(spec)
    datas = from_h5(run, loaded)
    sets, _ = failure_sets(datas, reference_of(loaded))
    (fs,) = [s for s in sets if s.key == "vision:nominal"]
    find_modes(fs, min_cells=fs.cells + 1)  # every region below the threshold
    (m,) = fs.modes
    assert m.extra["small"] and m.cells == max(np.bincount(fs.labels.ravel())[1:])
    loops = Loops(datas)
    try:
        confirm_modes([fs], datas, loops, log=_quiet)
    finally:
        loops.close()
    assert fs.status(m.id) == "confirmed"
    html = section._html(fs.to_json(), {}, fs.grid)
    assert "No such states on this grid" not in html
    assert "M1 (small)" in html and "smaller than the listing threshold" in html and "confirmed" in html


def test_an_empty_budget_is_refused_in_the_specs_terms(plugins, tmp_path):  # noqa: F811
    path = tmp_path / "spec.yaml"
    path.write_text(_spec("{}"))
    with pytest.raises(SpecError) as info:
        load_spec(path)
    text = str(info.value)
    assert "report.explain.budget" in text and "give renders, seconds or both" in text


def test_the_window_without_a_reference_is_the_whole_rollout():
    w = window(np.zeros((5, 3)), None, 3)
    assert (w.first, w.stop, w.no_return) == (0, 5, None)

"""Issue 12's confirmation rule and issue 16's agreement rate, on real rollouts of a small real run."""

import json

import numpy as np

from visreach.analysis.agreement import MARGIN, measure, sample_states
from visreach.analysis.confirm import TRIES, candidates, confirm_modes
from visreach.analysis.data import from_h5
from visreach.analysis.failures import FailureSet, Loops, find_modes
from visreach.analysis.modes import interior_distance


def test_findings_are_the_confirmed_vision_modes(weak_run):
    _, results, out = weak_run
    report = json.loads((out / "report.json").read_text())
    (vision,) = [s for s in report["failure_sets"] if s["kind"] == "vision"]
    tube = {r.variant.name: r.failing for r in results}
    assert vision["modes"]
    for m in vision["modes"]:
        c = m["confirmation"]
        assert m["status"] in ("confirmed", "unconfirmed") and 1 <= c["tries"] <= TRIES
        confirms = [a["confirms"] for a in c["attempts"]]
        assert (m["status"] == "confirmed") == any(confirms)
        if m["status"] == "confirmed":  # the shown rollouts start where it confirmed, and they do confirm
            assert confirms.index(True) == len(confirms) - 1 and c["from"] == c["attempts"][-1]["state"]
            t = m["trajectories"]
            assert t["nominal"]["failed"] and not t["ideal"]["failed"] and t["nominal"]["x0"] == c["from"]
        else:
            assert c["tries"] == min(TRIES, m["cells"]) and c["from"] == m["representative"]
        for a in c["attempts"]:  # every state tried is a cell of the set
            idx = tuple(int(np.argmin(np.abs(ax.nodes - a["state"][ax.name]))) for ax in results[0].variant.grid.axes)
            assert tube["nominal"][idx] and not tube["ideal"][idx]
    assert vision["findings"] == [m["id"] for m in vision["modes"] if m["status"] == "confirmed"]
    assert vision["findings"]  # deep modes of the weak law fail for real and the paper's law holds
    assert not set(vision["findings"]) & set(vision["unconfirmed"])
    html = (out / "report.html").read_text()
    assert "Findings (the nominal rollout fails" in html and "findings (confirmed by rollout)" in html


def test_a_mode_whose_rollouts_do_not_fail_is_unconfirmed(weak_run):
    """States outside both tubes posed as a vision-induced set: the real rollouts stay safe, so after
    TRIES seeded cells the mode is unconfirmed and not a finding."""
    loaded, _, out = weak_run
    datas = from_h5(out, loaded)
    nominal, ideal = datas["nominal"], datas["ideal"]
    safe = ~nominal.tube & ~ideal.tube
    far = safe & (interior_distance(safe, nominal.grid.periodic) > 2)
    fs = FailureSet("vision:nominal", "vision", "nominal", "ideal", "posed", far, nominal.grid)
    find_modes(fs)
    assert fs.modes
    first = candidates(fs, fs.modes[0], TRIES, seed=0)
    assert first == candidates(fs, fs.modes[0], TRIES, seed=0) and len(first) == TRIES
    assert first[0] == fs.modes[0].representative and len({tuple(s.values()) for s in first}) == TRIES
    loops = Loops(datas)
    try:
        confirm_modes([fs], datas, loops, log=lambda _m: None)
    finally:
        loops.close()
    c = fs.confirmations[fs.modes[0].id]
    assert c.status == "unconfirmed" and len(c.attempts) == TRIES
    assert not any(a.actual_failed for a in c.attempts)
    assert fs.findings == [] and fs.to_json()["unconfirmed"][0] == fs.modes[0].id


def test_agreement_sample_and_rate(weak_run):
    loaded, _, out = weak_run
    report = json.loads((out / "report.json").read_text())
    datas = from_h5(out, loaded)
    assert set(report["agreement"]) == {"nominal", "ideal"}
    for name, a in report["agreement"].items():
        assert a["states"] == loaded.base.spec.report.agreement.states == a["in_tube"] + a["outside_tube"]
        assert a["in_tube"] == a["outside_tube"] == 4  # half and half when both sides have room
        assert a["rate"] == (a["agree_in_tube"] + a["agree_outside_tube"]) / a["states"]
        assert len(a["disagreements"]) == a["states"] - a["agree_in_tube"] - a["agree_outside_tube"]
        d = datas[name]
        idx, in_tube = sample_states(d, a["states"], a["seed"])
        dist = np.where(d.tube, interior_distance(d.tube, d.grid.periodic), interior_distance(~d.tube, d.grid.periodic))
        cells = tuple(idx.T)
        assert (dist[cells] > MARGIN).all() and (d.target[cells] > 0).all() and (d.tube[cells] == in_tube).all()
        other, _ = sample_states(d, a["states"], a["seed"] + 1)
        assert not np.array_equal(np.sort(idx, axis=0), np.sort(other, axis=0))
    assert "Agreement of the tube with real-sensor rollouts" in (out / "report.html").read_text()


def test_agreement_counts_real_rollouts(weak_run):
    loaded, _, out = weak_run
    datas = from_h5(out, loaded)
    loops = Loops(datas)
    try:
        got = measure(datas["nominal"], loops.get("nominal"), 6, seed=3)
        renders = loops.renders()
    finally:
        loops.close()
    assert got.states == 6 and renders > 6  # every sampled state rolled out, one observation per step
    report = json.loads((out / "report.json").read_text())
    assert report["agreement"]["nominal"]["seed"] == 0 and got.seed == 3

"""The monitor threshold swept in the closed loop from a finished run's fields (issue 25): each point
must be the tube that re-verifying at that threshold gives, and what cannot be answered without new
samples is refused. The monitor is a real MonitorNet whose weights are set by hand so its score grows
with |px| (0.12 inside 5 m, 0.73 at 7 m, 0.92 at 8 m, 0.98 at 9 m), so thresholds between those
fire on nested sets of states; the fallback brakes to a stop."""

from __future__ import annotations

import json

import numpy as np
import pytest

from visreach.analysis.data import from_h5
from visreach.analysis.failures import on_grid
from visreach.core.engine import verify
from visreach.core.errors import UserError
from visreach.core.loader import load_spec
from visreach.mitigation.dataset import near_boundary
from visreach.mitigation.threshold_sweep import sweep
from mitigation_helpers import TAXI_4D, WEAK, px_monitor

SPEC = """\
visreach: 1
name: taxi-sweep
""" + TAXI_4D + """\
policy:
  type: monitored
  config:
    inner: {weak}
    classifier: {monitor}
    threshold: 0.5
    fallback: {{law: {{phi: "-0.2 * px - 0.1 * theta", a: -3.0}}}}
failure: abs(px) >= 10
analysis:
  type: brt
  horizon: 8.0
  solver: {{type: levelset, config: {{accuracy: low}}}}
variants:
{variants}
"""
UNMONITORED = f"  unmonitored: {{policy: {WEAK}}}\n"
IDEAL = '  ideal: {policy: {type: state-feedback, config: {law: {phi: "-0.74 * px - 0.44 * theta", a: "2 * (5 - v)"}}}}\n'
SWEPT = [0.5, 0.8, 0.95, 0.99]


def graded_monitor(path):
    """score = sigmoid(1.5 * (relu(px - 5) + relu(-px - 5)) - 2)."""
    return px_monitor(path, edge=5.0, gain=1.5)


def write_spec(tmp, name="spec.yaml", variants=UNMONITORED + IDEAL):
    path = tmp / name
    path.write_text(SPEC.format(weak=WEAK, monitor=tmp / "graded.pt", variants=variants.rstrip("\n")))
    return path


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sweep")
    graded_monitor(tmp / "graded.pt")
    spec = write_spec(tmp)
    loaded = load_spec(spec)
    verify(loaded, tmp / "run", workers=1, log=lambda _m: None)
    result = sweep(loaded, tmp / "run", "nominal", SWEPT, log=lambda _m: None)
    return tmp, spec, loaded, result


def test_the_runs_own_threshold_reproduces_its_tube(run):
    tmp, _, loaded, result = run
    stored = from_h5(tmp / "run", loaded)["nominal"]
    point = result.point(0.5)
    np.testing.assert_array_equal(point.tube, stored.tube)
    assert point.record["reproduces_run_tube"] is True
    assert point.record["horizon_check"] == stored.solver["horizon_check"]
    assert result.inner == "unmonitored" and result.reference == "ideal"


def test_a_threshold_is_the_tube_that_reverifying_at_it_gives(run, tmp_path):
    """Re-verify the monitored variant at 0.95 (it samples its field afresh) and recompute the point's
    figures from that run alone."""
    tmp, spec, loaded, result = run
    again = load_spec(spec, ("policy.config.threshold=0.95",))
    (fresh,) = verify(again, tmp_path / "again", workers=1, variants=["nominal"], log=lambda _m: None)
    point = result.point(0.95)
    datas = from_h5(tmp / "run", loaded)
    plain, ideal = datas["unmonitored"], datas["ideal"]
    # a point of its own: neither the run's tube nor the inner policy's
    assert (point.tube != datas["nominal"].tube).any() and (point.tube != plain.tube).any()
    np.testing.assert_array_equal(point.tube, fresh.failing)
    assert point.record["horizon_check"] == fresh.solution.info["horizon_check"]

    vision = plain.tube & ~on_grid(ideal, plain.grid)
    new = fresh.failing & ~plain.tube
    fires = fresh.sampled["diagnostics/monitor_fires"] > 0.5
    safe = ~on_grid(plain, fresh.variant.sample_grid)
    r = point.record
    assert r["vision_removed"] == int((vision & ~fresh.failing).sum()) > 0
    assert r["newly_failing"] == int(new.sum())
    assert r["newly_failing_far"] == int((new & ~near_boundary(plain.tube, 1, plain.grid.periodic)).sum())
    assert r["false_fires"]["all"] == pytest.approx(float(fires[safe].mean()))
    assert r["tube_cells"] == int(fresh.failing.sum())


def test_higher_thresholds_fire_less_and_save_less(run):
    points = [run[3].point(t).record for t in SWEPT]
    fires = [p["fires"] for p in points]
    removed = [p["vision_removed"] for p in points]
    false = [p["false_fires"]["all"] for p in points]
    assert fires == sorted(fires, reverse=True) and fires[0] > fires[-1]
    assert removed == sorted(removed, reverse=True) and removed[0] > removed[-1]
    assert false == sorted(false, reverse=True) and false[0] > 0


def test_thresholds_below_the_runs_are_refused(run):
    tmp, _, loaded, _ = run
    with pytest.raises(UserError, match="below the run's own threshold 0.5.*new renders"):
        sweep(loaded, tmp / "run", "nominal", [0.3, 0.9], log=lambda _m: None)


def test_adaptive_runs_and_unmonitored_variants_are_refused(run):
    tmp, spec, loaded, _ = run
    adaptive = load_spec(spec, ("analysis.sampling.mode=adaptive", "analysis.sampling.start={px: 12, theta: 11}"))
    with pytest.raises(UserError, match="sampled adaptively.*uniform sampling"):
        sweep(adaptive, tmp / "run", "nominal", [0.9], log=lambda _m: None)
    with pytest.raises(UserError, match="not a monitored policy"):
        sweep(loaded, tmp / "run", "unmonitored", [0.9], log=lambda _m: None)


def test_a_spec_without_the_inner_policy_alone_is_refused(run):
    tmp = run[0]
    alone = load_spec(write_spec(tmp, "no-inner.yaml", variants=IDEAL))
    with pytest.raises(UserError, match="no variant of the spec is its inner policy alone"):
        sweep(alone, tmp / "run", "nominal", [0.9], log=lambda _m: None)
    other_sensor = UNMONITORED.replace("{policy:", "{sensor: {type: state, depends_on: [px, theta, v]}, policy:")
    mismatched = load_spec(write_spec(tmp, "other-sensor.yaml", variants=other_sensor + IDEAL))
    with pytest.raises(UserError, match="unmonitored has its policy but another (sensor|system)"):
        sweep(mismatched, tmp / "run", "nominal", [0.9], log=lambda _m: None)


def test_the_command_writes_the_curve_and_the_report_shows_it(run, tmp_path):
    import shutil

    from visreach.cli.main import main
    from visreach.report.write import write_report_from_run

    tmp, spec, loaded, _ = run
    copy = tmp_path / "run"
    shutil.copytree(tmp / "run", copy)
    main(["sweep-monitor", str(spec), "--run", str(copy), "--thresholds", "0.5,0.9", "--quiet"])
    record = json.loads((copy / "monitor-sweep" / "nominal.json").read_text())
    assert record["complete"] and [p["threshold"] for p in record["points"]] == [0.5, 0.9]
    assert set(record["recommended"]) == {"max_false_fire", "all"}
    assert (copy / "monitor-sweep" / "nominal.png").read_bytes()[:4] == b"\x89PNG"
    report = write_report_from_run(loaded, copy, log=lambda _m: None, simulate=False)
    assert "monitor-sweep" in [s.anchor for s in report.sections]
    shown = json.loads((copy / "report.json").read_text())["monitor_sweep"]["nominal"]
    assert shown["points"] == record["points"]
    assert (copy / "report" / "monitor_sweep_nominal.png").exists()


def test_the_recommended_threshold_is_read_off_the_curve(run):
    """The recommendation is recomputed here from the points: the most cells removed within the budget."""
    from visreach.mitigation.threshold_sweep import recommend

    points = [p.record for p in run[3].points]
    budget = sorted(p["false_fires"]["all"] for p in points)[1]  # the two highest thresholds qualify
    ok = [p for p in points if p["false_fires"]["all"] <= budget and p["newly_failing_far"] == 0]
    best = max(ok, key=lambda p: (p["vision_removed"], -p["threshold"]))["threshold"]
    assert recommend(points, budget)["all"] == best
    assert recommend(points, -1.0)["all"] is None


def test_an_armed_monitor_fires_only_where_armed_and_the_sweep_keeps_to_it(run, tmp_path):
    """`armed: "v > 0"`: a stopped aircraft (v' = 0 there) moves under no control, so disarming the
    monitor at v = 0 leaves the tube as it is, bit for bit, and takes every false fire there away; a
    sweep point of the armed run is the tube that re-verifying the armed loop at that threshold gives."""
    tmp, spec, loaded, result = run
    armed = load_spec(spec, ("policy.config.armed=v > 0",))
    (fresh,) = verify(armed, tmp_path / "armed", workers=1, variants=["nominal"], log=lambda _m: None)
    score = fresh.sampled["diagnostics/monitor_score"]
    fires = fresh.sampled["diagnostics/monitor_fires"] > 0.5
    moving = fresh.variant.sample_grid.states()[:, 3].reshape(fires.shape) > 0
    assert fires.any() and not fires[~moving].any()
    np.testing.assert_array_equal(fires, (score >= 0.5) & moving)
    np.testing.assert_array_equal(fresh.failing, result.point(0.5).tube)

    for name in ("unmonitored", "ideal"):  # the sweep reads them from the same folder
        verify(armed, tmp_path / "armed", workers=1, variants=[name], log=lambda _m: None)
    swept = sweep(armed, tmp_path / "armed", "nominal", [0.5, 0.95], log=lambda _m: None)
    again = load_spec(spec, ("policy.config.armed=v > 0", "policy.config.threshold=0.95"))
    (at95,) = verify(again, tmp_path / "armed95", workers=1, variants=["nominal"], log=lambda _m: None)
    np.testing.assert_array_equal(swept.point(0.95).tube, at95.failing)
    plain = from_h5(tmp / "run", loaded)["unmonitored"]
    safe = ~on_grid(plain, fresh.variant.sample_grid)
    unarmed = score >= 0.5
    assert unarmed[safe & ~moving].any()  # the unarmed monitor fired on stopped, safe states
    assert swept.point(0.5).record["false_fires"]["all"] == pytest.approx(float(fires[safe].mean()))
    assert swept.point(0.5).record["false_fires"]["all"] < result.point(0.5).record["false_fires"]["all"]

"""A fallback that only slows the aircraft down delays its failures past a short horizon; one that
brakes to a stop prevents them (issue 25). The monitor here is a real MonitorNet whose weights are set
by hand to fire where |px| > 6.1 m, so what it does is known exactly."""

from __future__ import annotations

import numpy as np
import pytest

from visreach.core.engine import verify
from visreach.core.loader import load_spec
from visreach.core.simulate import ClosedLoop
from mitigation_helpers import TAXI_4D, WEAK, px_monitor

SPEC = """\
visreach: 1
name: taxi-{name}
""" + TAXI_4D + """\
policy: {policy}
failure: abs(px) >= 10
analysis:
  type: brt
  horizon: 8.0
  solver: {{type: levelset, config: {{accuracy: low}}}}
"""
MONITORED = ('{{type: monitored, config: {{inner: {weak}, classifier: {monitor}, threshold: 0.5, '
             'fallback: {{law: {{phi: "-0.2 * px - 0.1 * theta", a: "{a}"}}}}}}}}')
SLOW = "2 * (1 - v)"  # down to 1 m/s, steering the same way
BRAKE = "-3"  # to a stop: v' = a while v > 0


def edge_monitor(path):
    """Fires (score >= 0.5) exactly where |px| > 6.1."""
    return px_monitor(path, edge=6.0, gain=20.0)


def solve(tmp_path, name, policy, horizon=8.0):
    spec = tmp_path / f"{name}.yaml"
    spec.write_text(SPEC.format(name=name, policy=policy).replace("horizon: 8.0", f"horizon: {horizon}"))
    loaded = load_spec(spec)
    (result,) = verify(loaded, tmp_path / name, workers=1, log=lambda _m: None)
    return loaded.variants["nominal"], result


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fallbacks")
    monitor = edge_monitor(tmp / "edge.pt")
    return {
        "unmonitored": solve(tmp, "unmonitored", WEAK),
        "slow": solve(tmp, "slow", MONITORED.format(weak=WEAK, monitor=monitor, a=SLOW)),
        "brake": solve(tmp, "brake", MONITORED.format(weak=WEAK, monitor=monitor, a=BRAKE)),
    }


def test_the_monitor_fires_where_its_weights_say(runs):
    variant, result = runs["slow"]
    fires = result.sampled["diagnostics/monitor_fires"] > 0.5
    px = variant.sample_grid.coordinates[0][:, None, None, None] * np.ones(fires.shape)
    np.testing.assert_array_equal(fires, np.abs(px) > 6.1)


def test_slowing_down_only_delays_the_failure(runs):
    """At 8 s the slow fallback's tube is smaller than the unmonitored one, but the horizon check says
    it is still growing, and rollouts from the states it 'saves' fail when given 60 s."""
    (variant, slow), (_, plain) = runs["slow"], runs["unmonitored"]
    assert slow.failing.sum() < plain.failing.sum()
    assert slow.solution.info["horizon_check"]["status"] == "growing"
    saved = plain.failing & ~slow.failing
    grid = variant.grid
    starts = np.stack([c[i] for c, i in zip(grid.coordinates, np.nonzero(saved))], axis=1)
    starts = starts[starts[:, 3] > 0.5][:40]  # moving at the start
    assert len(starts) >= 10
    loop = ClosedLoop(variant)
    try:
        short = loop.rollout(starts, horizon=8.0, dt=0.05)
        long = loop.rollout(starts, horizon=60.0, dt=0.05)
    finally:
        loop.close()
    assert short.failed.mean() < 0.5 and long.failed.mean() > 0.9  # the "saved" states fail later


def test_braking_to_a_stop_prevents_the_failure(runs):
    (variant, brake), (_, plain) = runs["brake"], runs["unmonitored"]
    assert brake.failing.sum() < plain.failing.sum()
    assert brake.solution.info["horizon_check"]["status"] in ("settled", "converged")
    saved = plain.failing & ~brake.failing
    grid = variant.grid
    starts = np.stack([c[i] for c, i in zip(grid.coordinates, np.nonzero(saved))], axis=1)[:40]
    loop = ClosedLoop(variant)
    try:
        long = loop.rollout(starts, horizon=60.0, dt=0.05)
    finally:
        loop.close()
    assert not long.failed.any()
    assert np.all(long.states[-1][:, 3] < 1e-6)  # they stopped, on the runway

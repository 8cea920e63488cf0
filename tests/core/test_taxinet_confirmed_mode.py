"""A vision-induced failure mode of TaxiNet on a small grid, confirmed by rollouts: with the real
renderer and the shipped network the aircraft leaves the runway from the mode's representative, and
the ideal controller (true state) does not. The shipped network's mode is the paper's finding 1:
near an edge, heading out (docs/taxinet.md)."""

from pathlib import Path

import numpy as np

from visreach.analysis.data import from_results
from visreach.analysis.modes import connected_modes
from visreach.analysis.trajectories import simulate
from visreach.core.engine import verify
from visreach.core.loader import load_spec

SPECS = Path(__file__).resolve().parents[2] / "specs"
SMALL = ["system.states.px.points=23", "system.states.py.points=4", "system.states.theta.points=21",
         "analysis.sample_points.px=12", "analysis.sample_points.py=4", "analysis.sample_points.theta=11",
         "analysis.sampling.mode=uniform"]


def test_a_vision_induced_mode_is_confirmed_by_rollouts(tmp_path):
    loaded = load_spec(SPECS / "taxinet.yaml", SMALL)
    loaded.variants.pop("night")
    results = verify(loaded, tmp_path / "run", workers=1, log=lambda m: None)
    datas = from_results(results)
    morning, ideal = datas["nominal"], datas["ideal"]
    vision = morning.tube & ~ideal.tube
    assert vision.sum() > 0, "the camera adds no failing state on this grid"
    modes, _ = connected_modes(vision, morning.grid, min_cells=2)
    assert modes
    picks = modes[:3]
    x0 = np.array([[m.representative[s] for s in morning.grid.names] for m in picks])
    with_camera = simulate(morning.variant, x0)
    with_truth = simulate(ideal.variant, x0)
    confirmed = [m for m, a, b in zip(picks, with_camera, with_truth) if a.failed and not b.failed]
    seen = [(m.representative, a.failed, b.failed) for m, a, b in zip(picks, with_camera, with_truth)]
    assert confirmed, f"no mode confirmed: (representative, fails with camera, fails with truth) = {seen}"
    # the camera rollout really left the runway: |px| >= 10 at its end
    first = next(t for m, t in zip(picks, with_camera) if m in confirmed)
    assert abs(first.end["px"]) >= 10.0 - 1e-6
    # the shipped network's confirmed mode is finding 1's: near an edge with the nose towards it
    rep = confirmed[0].representative
    assert abs(rep["px"]) >= 4.0 and rep["px"] * rep["theta"] > 0, rep

"""`visreach improve --mode both` on specs/taxinet-recover.yaml (a monitored policy with a recovering
fallback): one real round retrains the watched network from the unmonitored loop's failures and trains
the monitor from the same data; the round's spec names both, and leaves the other variants alone."""

import json

import numpy as np
import pytest
from mitigation_helpers import SPECS, quiet

from visreach.core.engine import verify
from visreach.core.errors import UserError
from visreach.core.loader import load_spec
from visreach.mitigation import dataset
from visreach.mitigation.improve import Options, improve

GRID = ["system.states.px.points=21", "system.states.py.points=5", "system.states.theta.points=21",
        "system.states.v.points=3", "analysis.sample_points.px=7", "analysis.sample_points.py=3",
        "analysis.sample_points.theta=7", "analysis.sampling.mode=uniform", "analysis.horizon=8"]


@pytest.fixture(scope="module")
def start(tmp_path_factory):
    out = tmp_path_factory.mktemp("recover-run")
    loaded = load_spec(SPECS / "taxinet-recover.yaml", GRID)
    verify(loaded, out, workers=1, variants=["nominal", "unmonitored", "ideal"], log=quiet)
    return loaded, out


def test_both_retrains_the_watched_network_and_its_monitor(start, tmp_path):
    loaded, run_dir = start
    out = tmp_path / "loop"
    summary = improve(loaded, run_dir, out, 1, Options(mode="both", samples=200, epochs=2), workers=1, log=quiet)
    assert summary["labels"] == "unmonitored" and summary["verified"] == ["nominal", "unmonitored", "ideal"]
    record = summary["rounds"][1]
    derived = load_spec(out / "round-1" / "spec.yaml")
    nominal = derived.base.spec.policy.config
    assert nominal["inner"]["config"]["weights"] == "network.pt" and nominal["classifier"] == "monitor.pt"
    assert derived.variants["unmonitored"].spec.policy.config["weights"] == "network.pt"
    # the other monitored variants keep the shipped classifier and network
    brake = derived.variants["brake"].spec.policy.config
    assert brake["classifier"].endswith("taxinet_monitor_morning.pt")
    assert brake["inner"]["config"]["weights"].endswith("tiny_taxinet.pt")
    # the threshold is the held-out sweep's recommendation, or the spec's where none keeps false fires low
    monitor = json.loads((out / "round-1" / "monitor.json").read_text())
    recommended = monitor.get("recommended_threshold")
    assert nominal["threshold"] == (recommended if recommended is not None else 0.995)
    assert record["monitor"]["threshold"] == nominal["threshold"]
    # the data are labelled by the unmonitored loop's round-0 tube, at grid nodes
    records = dataset.read(out / "round-1" / "data.h5")
    from visreach.analysis.data import from_h5

    d = from_h5(run_dir, loaded)["unmonitored"]
    idx = [tuple(int(np.argmin(np.abs(a.nodes - s[i]))) for i, a in enumerate(d.grid.axes)) for s in records.states]
    assert np.array_equal(records.label, np.array([d.tube[i] for i in idx]))
    assert record["network"]["held_out"]["records"] > 0 and "recall" in record["monitor"]["held_out"]
    assert record["labels_tube_fraction"] == pytest.approx(
        from_h5(out / "round-1" / "run", derived)["unmonitored"].tube.mean())


def test_retrain_mode_refuses_a_monitored_variant(start, tmp_path):
    loaded, run_dir = start
    with pytest.raises(UserError, match="use --mode both"):
        improve(loaded, run_dir, tmp_path / "loop", 1, Options(), log=quiet)
    with pytest.raises(UserError, match="--labels: .* no variant 'watched'"):
        improve(loaded, run_dir, tmp_path / "loop", 1, Options(mode="monitor", labels="watched"), log=quiet)
    with pytest.raises(UserError, match="is not the policy variant 'nominal' watches"):
        improve(loaded, run_dir, tmp_path / "loop", 1, Options(mode="monitor", labels="ideal"), log=quiet)


def test_focus_leaves_out_the_failures_the_reference_shares(start, tmp_path):
    """dataset --focus ideal: every failing record is a vision-induced node (the unmonitored loop fails
    there, the ideal one does not); the safe records are drawn as before; an unknown variant is refused."""
    from visreach.analysis.data import from_h5

    loaded, run_dir = start
    said = []
    dataset.export(loaded, run_dir, tmp_path / "focus.h5",
                   dataset.Options(variants=("unmonitored",), samples=200, focus="ideal"), log=said.append)
    records = dataset.read(tmp_path / "focus.h5")
    datas = from_h5(run_dir, loaded)
    um, ideal = datas["unmonitored"], datas["ideal"]
    idx = [tuple(int(np.argmin(np.abs(a.nodes - s[i]))) for i, a in enumerate(um.grid.axes)) for s in records.states]
    fails = records.label
    assert fails.any() and (~fails).any()
    assert all(um.tube[i] and not ideal.tube[i] for i, f in zip(idx, fails) if f)
    shared = int((um.tube & ideal.tube).sum())
    assert shared > 0 and any(f"--focus ideal: {shared} of the {int(um.tube.sum())} failing nodes" in m for m in said)
    with pytest.raises(UserError, match="--focus: 'nobody' is not a variant"):
        dataset.export(loaded, run_dir, tmp_path / "x.h5",
                       dataset.Options(variants=("unmonitored",), samples=20, focus="nobody"), log=quiet)

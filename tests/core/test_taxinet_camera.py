"""TaxiNet end to end with the real renderer and the shipped network, on a small grid."""

from pathlib import Path

import h5py
import numpy as np
from scipy import ndimage

from visreach.core.engine import verify
from visreach.core.loader import load_spec

SPECS = Path(__file__).resolve().parents[2] / "specs"


def test_morning_night_and_ideal_side_by_side(tmp_path):
    overrides = ["system.states.px.points=23", "system.states.py.points=4", "system.states.theta.points=21",
                 "analysis.sample_points.px=12", "analysis.sample_points.py=4", "analysis.sample_points.theta=11",
                 "analysis.sampling.mode=uniform"]
    loaded = load_spec(SPECS / "taxinet.yaml", overrides)
    results = {r.variant.name: r for r in verify(loaded, tmp_path / "run", workers=1, log=lambda m: None)}
    morning, ideal, night = results["nominal"], results["ideal"], results["night"]

    # The camera run really used the network: its estimates are stored, and they are not the truth.
    cte = morning.sampled["diagnostics/cte"]
    X = np.meshgrid(*morning.variant.sample_grid.coordinates, indexing="ij")[0]
    err = np.abs(cte - X)
    assert 0.05 < np.median(err) < 4.0

    # The morning tube holds the ideal one, up to one grid cell; the night tube differs from it.
    grown = ndimage.binary_dilation(morning.failing, np.ones((3, 3, 3)))
    assert (ideal.failing & ~grown).sum() == 0
    assert (night.failing != morning.failing).mean() > 0.01

    with h5py.File(tmp_path / "run" / "results.h5") as fh:
        assert set(fh) == {"nominal", "ideal", "night"}
        assert fh["nominal/diagnostics/he"].shape == (12, 4, 11)
        assert [d[0].name for d in fh["nominal/diagnostics/he"].dims] == ["/nominal/px_sample", "/nominal/py_sample",
                                                                          "/nominal/theta_sample"]
        assert fh["nominal/value"].shape == (23, 4, 21)

"""The ideal TaxiNet tube against forward simulation of the same closed loop."""

from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from visreach.core.engine import verify
from visreach.core.loader import load_spec
from visreach.core.simulate import ClosedLoop

SPECS = Path(__file__).resolve().parents[2] / "specs"


def _far_from_boundary(mask: np.ndarray) -> np.ndarray:
    """Cells whose whole 3x3x3 neighbourhood agrees: farther than one cell from the tube's boundary."""
    inside = ndimage.binary_erosion(mask, np.ones((3,) * mask.ndim), border_value=1)
    outside = ndimage.binary_erosion(~mask, np.ones((3,) * mask.ndim), border_value=1)
    return inside | outside


@pytest.mark.parametrize("accuracy", ["low", "high"])
def test_tube_agrees_with_forward_simulation(tmp_path, accuracy):
    overrides = ["system.states.px.points=61", "system.states.py.points=21", "system.states.theta.points=61",
                 f"analysis.solver.config.accuracy={accuracy}"]
    loaded = load_spec(SPECS / "taxinet-ideal.yaml", overrides)
    (result,) = verify(loaded, tmp_path / "run", workers=1, log=lambda m: None)
    grid = result.variant.grid
    tube = result.failing
    assert 0.05 < tube.mean() < 0.5  # the ideal controller saves most but not all states

    rng = np.random.default_rng(0)
    index = tuple(rng.integers(0, n, 600) for n in grid.shape)
    x0 = np.stack([grid.coordinates[d][index[d]] for d in range(grid.ndim)], axis=1)
    clear = _far_from_boundary(tube)[index]
    loop = ClosedLoop(result.variant)
    sim = loop.rollout(x0, horizon=loaded.base.spec.analysis.horizon, dt=0.02)
    loop.close()
    in_tube = tube[index]
    assert clear.sum() > 400
    disagree = (in_tube != sim.failed) & clear
    assert disagree.sum() == 0, f"{disagree.sum()} of {clear.sum()} clear states disagree, e.g. {x0[disagree][:3]}"
    # Both outcomes are represented, so agreement is not trivial.
    assert sim.failed[clear].any() and (~sim.failed[clear]).any()

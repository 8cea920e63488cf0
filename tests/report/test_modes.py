"""Failure-mode grouping on synthetic masks whose components are known."""

import numpy as np

from visreach.core.grid import Axis, Grid
from visreach.analysis.modes import cluster_images, connected_modes, label_periodic


def grid2(periodic_y: bool, nx: int = 20, ny: int = 12) -> Grid:
    return Grid((Axis("x", 0.0, 19.0, nx, False, "m"), Axis("y", 0.0, 12.0 if periodic_y else 11.0, ny, periodic_y, "deg")))


def two_blocks_and_seam() -> np.ndarray:
    mask = np.zeros((20, 12), bool)
    mask[2:7, 3:8] = True  # a 5x5 block centred at (4, 5)
    mask[12:16, 0:2] = True  # touches y's lower end ...
    mask[12:16, 10:12] = True  # ... and its upper end: one region when y is periodic
    return mask


def test_components_and_periodic_wrap():
    mask = two_blocks_and_seam()
    modes, labels = connected_modes(mask, grid2(periodic_y=False))
    assert len(modes) == 3 and sorted(m.cells for m in modes) == [8, 8, 25]
    modes, labels = connected_modes(mask, grid2(periodic_y=True))
    assert len(modes) == 2
    assert [m.cells for m in modes] == [25, 16]  # largest first
    assert set(np.unique(labels)) == {0, 1, 2}
    assert (labels > 0).sum() == mask.sum()
    seam = modes[1]
    lo, hi = seam.bbox["y"]
    assert lo > hi and lo == 10.0 and hi == 1.0  # the wrapped arc, not the whole axis
    assert seam.bbox["x"] == (12.0, 15.0)


def test_representative_is_inside_and_interior():
    mask = two_blocks_and_seam()
    grid = grid2(periodic_y=True)
    modes, labels = connected_modes(mask, grid)
    for m in modes:
        assert labels[m.rep_index] == m.id
        assert mask[m.rep_index]
        assert m.representative == {"x": grid.axes[0].nodes[m.rep_index[0]], "y": grid.axes[1].nodes[m.rep_index[1]]}
    assert modes[0].rep_index == (4, 5) and modes[0].depth == 3.0  # the block's centre


def test_diagonal_strip_is_one_mode_and_rep_in_its_middle():
    mask = np.zeros((20, 12), bool)
    for i in range(10):
        mask[i + 3, i + 1] = True
    modes, _ = connected_modes(mask, grid2(False))
    assert len(modes) == 1 and modes[0].cells == 10
    assert modes[0].rep_index in {(7, 5), (8, 6)}
    # face connectivity would split it into single cells
    assert label_periodic(mask, (False, False), connectivity=1)[1] == 10


def test_min_cells_and_max_modes():
    mask = two_blocks_and_seam()
    mask[0, 0] = True  # a lone cell
    modes, labels = connected_modes(mask, grid2(False), min_cells=2)
    assert all(m.cells >= 2 for m in modes) and labels[0, 0] == 0
    modes, _ = connected_modes(mask, grid2(False), max_modes=1)
    assert len(modes) == 1 and modes[0].cells == 25


def test_image_clusters_find_two_groups():
    rng = np.random.default_rng(1)
    a = rng.normal(0, 0.05, (30, 50)) + 1.0
    b = rng.normal(0, 0.05, (20, 50))
    b[:, :25] += 2.0
    res = cluster_images(np.concatenate([a, b]), k_max=4)
    assert res["k"] == 2 and res["silhouette"] > 0.8
    labels = res["labels"]
    assert len(set(labels[:30])) == 1 and len(set(labels[30:])) == 1 and labels[0] != labels[30]

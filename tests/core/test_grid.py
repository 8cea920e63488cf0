"""The grid: nodes, periodic axes, interpolation, the memory check."""

import numpy as np
import pytest

from visreach.core.errors import UserError
from visreach.core.grid import Axis, Grid


def test_nodes_and_spacing():
    a = Axis("x", -1, 1, 5)
    np.testing.assert_allclose(a.nodes, [-1, -0.5, 0, 0.5, 1])
    p = Axis("t", 0, 2 * np.pi, 4, periodic=True)
    np.testing.assert_allclose(p.nodes, [0, np.pi / 2, np.pi, 3 * np.pi / 2])
    assert p.spacing == pytest.approx(np.pi / 2)


def test_states_are_in_c_order():
    g = Grid((Axis("x", 0, 1, 2), Axis("y", 0, 2, 3)))
    np.testing.assert_allclose(g.states(), [[0, 0], [0, 1], [0, 2], [1, 0], [1, 1], [1, 2]])
    np.testing.assert_allclose(g.states(2, 4), [[0, 2], [1, 0]])


def test_multilinear_interpolation_is_exact_for_multilinear_functions():
    g = Grid((Axis("x", -1, 1, 7), Axis("y", 0, 3, 5), Axis("z", -2, 2, 4)))
    X, Y, Z = np.meshgrid(*g.coordinates, indexing="ij")
    values = 1 + 2 * X - Y + 0.5 * X * Y * Z
    pts = np.random.default_rng(0).uniform([-1, 0, -2], [1, 3, 2], size=(200, 3))
    expect = 1 + 2 * pts[:, 0] - pts[:, 1] + 0.5 * pts[:, 0] * pts[:, 1] * pts[:, 2]
    np.testing.assert_allclose(g.interpolate(values, pts), expect, atol=1e-12)


def test_periodic_interpolation_wraps():
    g = Grid((Axis("t", 0, 4, 4, periodic=True),))
    values = np.array([0.0, 1.0, 2.0, 3.0])
    np.testing.assert_allclose(g.interpolate(values, np.array([[3.5], [-0.5], [4.0]])), [1.5, 1.5, 0.0])


def test_resample_coarse_to_fine_with_trailing_dims():
    coarse = Grid((Axis("x", 0, 1, 3), Axis("y", 0, 1, 3)))
    fine = Grid((Axis("x", 0, 1, 9), Axis("y", 0, 1, 5)))
    X, Y = np.meshgrid(*coarse.coordinates, indexing="ij")
    field = np.stack([X + Y, X - 2 * Y], axis=-1)
    out = coarse.resample(field, fine)
    FX, FY = np.meshgrid(*fine.coordinates, indexing="ij")
    np.testing.assert_allclose(out, np.stack([FX + FY, FX - 2 * FY], axis=-1), atol=1e-12)
    with pytest.raises(ValueError):
        coarse.resample(field, Grid((Axis("a", 0, 1, 2), Axis("y", 0, 1, 2))))


def test_grid_too_large_is_refused_with_the_estimate():
    g = Grid((Axis("x", 0, 1, 10_000), Axis("y", 0, 1, 10_000)))
    with pytest.raises(UserError, match=r"10000 x 10000 .* GiB"):
        g.check_fits(per_node_bytes=200, available=2**30)
    g.check_fits(per_node_bytes=1, available=2**40)


def test_nearest_node_wraps_or_clamps():
    a = Axis("x", 0, 1, 11)
    assert [a.nearest(v) for v in (-5, 0.04, 0.06, 0.5, 7)] == [0, 0, 1, 5, 10]
    p = Axis("t", 0, 4, 4, periodic=True)
    assert [p.nearest(v) for v in (3.6, -0.4, 4.0, 5.2)] == [0, 0, 0, 1]

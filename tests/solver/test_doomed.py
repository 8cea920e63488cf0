"""The doomed set of a spec (visreach.analysis.doomed): its own dynamics at the vertices of a box of
controls, solved with the optimal-control Hamiltonian. Known answer: a double integrator heading for a
wall with bounded deceleration is doomed exactly when its stopping distance v^2 / 2A reaches the wall."""

from __future__ import annotations

import numpy as np
import pytest

from visreach.analysis.doomed import box_vertices, candidate_fields, doomed_set
from visreach.core.errors import UserError
from visreach.core.loader import load_spec_text

SPEC = """
visreach: 1
name: wall
system:
  states:
    p: {range: [-1.5, 0.5], points: 81}
    v: {range: [0.0, 1.0], points: 41}
  controls: {a: {}}
  dynamics: {p: v, v: a}
sensor: {type: state}
policy: {type: state-feedback, config: {law: {a: "0.0"}}}
failure: p >= 0
analysis: {type: brt, horizon: 2.0, solver: {type: levelset, config: {accuracy: high}}}
"""


@pytest.fixture(scope="module")
def variant(tmp_path_factory):
    return load_spec_text(SPEC, tmp_path_factory.mktemp("wall")).base


def test_doomed_is_where_the_stopping_distance_reaches_the_wall(variant):
    A = 0.8
    doomed = doomed_set(variant, {"a": (-A, 1.0)}, saturate=("v",))
    P, V = np.meshgrid(*variant.grid.coordinates, indexing="ij")
    exact = P + V ** 2 / (2 * A) >= 0
    dp = variant.grid.spacing[0]
    sure = np.abs(P + V ** 2 / (2 * A)) > 2 * dp
    assert np.array_equal(doomed.mask[sure], exact[sure])
    assert doomed.info["choose"] == "max" and doomed.info["choices"] == 2


def test_the_speed_limit_holds_at_the_grid_ends(variant):
    fields = candidate_fields(variant, {"a": (-1.0, 1.0)}, saturate=("v",))
    assert fields.shape == (2,) + variant.grid.shape + (2,)
    assert (fields[0][:, 0, 1] == 0).all() and (fields[0][:, 1:, 1] == -1).all()  # no braking below v = 0
    assert (fields[1][:, -1, 1] == 0).all()  # nor speeding up past v = 1
    np.testing.assert_allclose(fields[0][..., 0], np.meshgrid(*variant.grid.coordinates, indexing="ij")[1])


def test_box_vertices_and_bad_bounds(variant):
    assert box_vertices([(-1, 1), (-2, 2)]).tolist() == [[-1, -2], [-1, 2], [1, -2], [1, 2]]
    assert box_vertices([(0.5, 0.5)]).tolist() == [[0.5]]
    with pytest.raises(UserError, match="exactly the controls a"):
        doomed_set(variant, {"alpha": (-1.0, 1.0)})
    with pytest.raises(UserError, match="lower must not exceed"):
        doomed_set(variant, {"a": (1.0, -1.0)})

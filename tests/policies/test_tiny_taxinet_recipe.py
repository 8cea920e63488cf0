"""TinyTaxiNet's training states: along TaxiNet's sinusoidal taxiing runs, under every time of day."""

import math

import numpy as np

from visreach.plugins.policies.tiny_taxinet import recipe as R


def test_the_runs_are_taxinets():
    runs = R.taxinet_runs()
    assert len(runs) == 20
    by_limit = {}
    for r in runs:
        by_limit.setdefault(r.heading_limit, []).append(r)
    assert {k: len(v) for k, v in by_limit.items()} == {5.0: 7, 10.0: 8, 20.0: 3, 25.0: 2}
    np.testing.assert_allclose(sorted(r.centre for r in by_limit[5.0]), np.linspace(-8, 8, 7))
    assert {r.centre for r in by_limit[10.0]} == set(np.linspace(-6, 6, 4)) and len({r.gain for r in by_limit[10.0]}) == 2
    assert all(r.centre == 0 for r in by_limit[20.0] + by_limit[25.0])


def test_states_lie_along_trajectories():
    recipe = R.Recipe(R.taxinet_runs(), (9.0, 21.0))
    data = R.collect(recipe, 4000, seed=3)
    assert data.states.shape == (4000, 3)
    for k in np.unique(data.trajectory):
        s = data.states[data.trajectory == k]
        run = recipe.runs[k % len(recipe.runs)]
        d = np.diff(s, axis=0)
        assert (d[:, 1] > 0).all()  # taxiing down the runway
        assert recipe.py_range[0] <= s[0, 1] < s[-1, 1] <= recipe.py_range[1]
        # the path's direction between frames is its heading: a trajectory of px' = v sin, py' = v cos
        mid = np.radians((s[1:, 2] + s[:-1, 2]) / 2)
        np.testing.assert_allclose(d[:, 0] / d[:, 1], np.tan(mid), atol=0.01)
        assert np.abs(s[:, 2]).max() <= run.heading_limit + 0.5  # within its heading limit
        assert np.abs(s[:, 2]).max() >= 0.8 * run.heading_limit  # and it does weave that far
        assert abs(s[:, 0].mean() - run.centre) < 1.0 + 0.15 * run.heading_limit  # about its centre
    # dense near the centreline at small headings; never far out heading further out
    px, th = data.states[:, 0], data.states[:, 2]
    assert np.abs(px).max() < 10.0
    assert not ((np.abs(px) > 7) & (px * th > 0) & (np.abs(th) > 10)).any()


def test_every_time_of_day_is_present():
    times = (9.0, 14.0, 18.5, 21.0)
    data = R.collect(R.Recipe(R.taxinet_runs(), times), 2000, seed=0)
    counts = {t: int((data.time_of_day == t).sum()) for t in times}
    assert counts == {t: 500 for t in times}
    assert len(np.unique(data.trajectory)) == 80  # every run under every time of day
    for t in times:  # each time of day sees every run: the same spread of offsets and headings
        at = data.states[data.time_of_day == t]
        assert at[:, 0].min() < -7 and at[:, 0].max() > 7 and np.abs(at[:, 2]).max() > 20


def test_validation_holds_out_whole_stretches():
    data = R.collect(R.Recipe(R.taxinet_runs(), (9.0,)), 2000, seed=0)
    val = R.validation_mask(data)
    assert 0.15 < val.mean() < 0.25
    for k in np.unique(data.trajectory):
        v = val[data.trajectory == k]
        assert 1 <= np.count_nonzero(np.diff(v.astype(int)) == 1) <= 2  # two contiguous stretches


def test_deterministic():
    r = R.Recipe(R.taxinet_runs(), (9.0,))
    a, b = R.collect(r, 500, seed=1), R.collect(r, 500, seed=1)
    np.testing.assert_array_equal(a.states, b.states)
    assert not np.array_equal(a.states, R.collect(r, 500, seed=2).states)
    assert math.isclose(r.to_json()["weave_period_s"], 24.0)

"""A sampling session keeps its worker processes between runs with the same plugins (adaptive
sampling's levels), and the results are those of fresh workers."""

import numpy as np

from visreach.core.engine import verify
from visreach.core.grid import Grid
from visreach.core.loader import load_spec
from visreach.core.sampling import LocalExecutor, Plan, Recipe

from test_adaptive import spec


def recipe_for(variant, points):
    grid = Grid(tuple(a.with_points(points) for a in variant.grid.axes))
    plan = Plan.make(grid, variant.system.depends_on, 64)
    tasks = plan.tasks(list(range(plan.n_batches)))
    return Recipe(variant.system, variant.dynamics, variant.sensor, variant.policy, plan, tasks), plan


def collect(executor, recipe, plan):
    out = np.full((plan.n_slots, plan.per_pose, plan.grid.ndim), np.nan)
    def keep(task, f, u, d):
        rows = np.concatenate([np.arange(plan.rows(b).start, plan.rows(b).stop) for b in recipe.tasks[task]])
        out[rows] = f
    executor.run(recipe, list(range(len(recipe.tasks))), keep)
    return plan.to_grid(out)


def test_workers_live_through_a_session_and_give_what_fresh_ones_give(tmp_path):
    variant = load_spec(spec(tmp_path)).base
    (r9, p9), (r17, p17) = recipe_for(variant, 9), recipe_for(variant, 17)
    fresh = LocalExecutor(2)
    expected = [collect(fresh, r9, p9), collect(fresh, r17, p17)]
    assert "pool" not in fresh._state  # outside a session, each run stops its workers
    kept = LocalExecutor(2)
    with kept.session():
        first = collect(kept, r9, p9)
        pool = kept._state["pool"]
        pids = [p.pid for p in pool.procs]
        second = collect(kept, r17, p17)  # another grid, the same plugins: the same processes
        assert kept._state["pool"] is pool and [p.pid for p in pool.procs] == pids
        assert all(p.is_alive() for p in pool.procs)
    assert "pool" not in kept._state and not any(p.is_alive() for p in pool.procs)
    np.testing.assert_array_equal(first, expected[0])
    np.testing.assert_array_equal(second, expected[1])
    assert np.isfinite(second).all()


def test_adaptive_sampling_with_two_workers_matches_one(tmp_path):
    (one,) = verify(load_spec(spec(tmp_path)), tmp_path / "one", workers=1, log=lambda m: None)
    (two,) = verify(load_spec(spec(tmp_path)), tmp_path / "two", workers=2, log=lambda m: None)
    assert [lv["rendered"] for lv in one.levels] == [lv["rendered"] for lv in two.levels]
    np.testing.assert_array_equal(one.failing, two.failing)

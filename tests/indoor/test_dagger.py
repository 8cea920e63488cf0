"""DAgger's aggregation step (issue 26): the states the shipped buildings network visits in closed loop
with the real camera in a training building are labelled by the map expert and added to the data set;
the held-out building is refused and no state of a test room is kept."""

from __future__ import annotations

import json

import numpy as np
import pytest

from visreach.core.errors import UserError
from visreach.plugins.policies.waypoint_nav import dagger
from visreach.plugins.policies.waypoint_nav.expert import Expert, to_robot_frame
from visreach.plugins.policies.waypoint_nav.train import INFLATE, render
from visreach.worlds.layout import load_layout

from indoor_helpers import SPECS

WEIGHTS = SPECS / "models" / "waypoint_nav_buildings.pt"


@pytest.fixture(scope="module")
def office_round(tmp_path_factory):
    """One small round in the office (train rooms and a held-out test room): one goal, two starts."""
    work = tmp_path_factory.mktemp("dagger")
    dagger.main(["--work", str(work), "--init", str(WEIGHTS), "--building", "office", "--goals", "1",
                 "--starts", "2", "--every", "5", "--rounds", "1", "--only", "collect", "--threads", "1"])
    return work


def test_visited_states_are_labelled_by_the_expert_and_added(office_round):
    images, rows, building, stats = dagger._round_data(office_round, 1)
    saved = np.load(office_round / "round_1.npz")
    poses, goals = saved["poses"], saved["goals"]
    record = json.loads(WEIGHTS.with_suffix(".json").read_text())
    names = [n.removesuffix(".yaml") for n in record["layout"]]
    office = stats["by_building"]["office"]
    assert office["rollouts"] == 2 and office["labelled"] == len(rows) == len(images) == len(poses) > 0
    assert office["visited_states"] >= 5 * (len(rows) - 2)  # every 5th visited state (an offset per rollout)
    assert (building == names.index("office")).all()
    assert np.array_equal(rows[:, 0], np.arange(len(rows)))  # one image per labelled state

    layout = load_layout(SPECS / "layouts" / "office.yaml")
    # only the train rooms: the office's held-out test room gives no state
    train_rooms = [i for i, r in enumerate(layout.spec.rooms) if r.split == "train"]
    assert np.isin(layout.room_of(poses[:, :2]), train_rooms).all()
    (goal,) = np.unique(goals, axis=0)  # one goal, one of the record's office training goals
    assert any(np.allclose(goal, g) for g in record["train_goals"]["office"])
    # each label is the expert's waypoint at the visited pose, with the goal in the robot's frame
    _, robot, valid = Expert(layout, tuple(goal), inflate=INFLATE).waypoints(poses)
    assert valid.all()
    np.testing.assert_allclose(rows[:, 5:8], robot, atol=1e-5)
    np.testing.assert_allclose(rows[:, 1:3], to_robot_frame(np.repeat([goal], len(poses), 0), poses), atol=1e-4)
    # the visited states are the closed loop's own: speeds within the planner's limits, not inside the goal
    assert (rows[:, 3] >= -1e-6).all() and (rows[:, 3] <= 0.6 + 1e-3).all() and (np.abs(rows[:, 4]) <= 1.1 + 1e-3).all()
    assert (np.hypot(rows[:, 1], rows[:, 2]) > 0.3 - 1e-6).all()
    assert len(np.unique(poses[:, :2].round(3), axis=0)) > 0.9 * len(poses)  # the robot moved
    # and each image is the camera's at that pose (the renderer is deterministic)
    assert np.array_equal(render(SPECS / "layouts" / "office.yaml", poses[:3], 64, 64), images[:3])


def test_aggregate_appends_a_round_after_the_initial_data(office_round):
    images, rows, _, _ = dagger._round_data(office_round, 1)
    base = {"tr_img": images[:2], "tr_rows": rows[:2].copy(), "tr_building": np.zeros(2, int)}
    all_img, all_rows, all_bld, sizes = dagger.aggregate(base, office_round, 1)
    assert sizes == [len(images)] and len(all_img) == 2 + len(images) and len(all_rows) == 2 + len(rows)
    added = all_rows[2:]
    assert np.array_equal(all_img[added[:, 0].astype(int)], images[rows[:, 0].astype(int)])
    np.testing.assert_array_equal(added[:, 1:], rows[:, 1:])


def test_the_held_out_building_is_refused(tmp_path):
    with pytest.raises(UserError, match="no train rooms"):
        dagger.collect(SPECS / "layouts" / "studio.yaml", [(6.0, 4.5)], WEIGHTS, 2, 5, np.random.default_rng(0))
    with pytest.raises(UserError, match="studio: it has no train rooms"):
        dagger.main(["--work", str(tmp_path), "--init", str(WEIGHTS), "--building", "studio", "--only", "collect"])


def test_colour_jitter_changes_colours_not_the_scene():
    """`train --augment`: real rendered office images, each recoloured on its own, the same way for the same
    seed, within 0-255; within an image and channel the order of pixels' brightness is kept (the scene's
    edges are where they were)."""
    import torch

    from visreach.plugins.policies.waypoint_nav.train import jitter

    images = torch.from_numpy(render(SPECS / "layouts" / "office.yaml",
                                     np.array([[4.0, 4.0, 0.0], [4.0, 4.0, 1.5], [4.0, 4.0, 3.0]]), 32, 32))
    a = jitter(images, torch.Generator().manual_seed(0), 0.4)
    b = jitter(images, torch.Generator().manual_seed(0), 0.4)
    assert torch.equal(a, b) and a.shape == images.shape
    assert float(a.min()) >= 0 and float(a.max()) <= 255
    change = (a - images.float()).abs().mean(dim=(1, 2, 3))
    assert (change > 1.0).all()  # every image recoloured
    # edges: a pixel brighter than its right neighbour in one channel stays at least as bright, bar clipping
    orig, new = images.float()[..., 1], a[..., 1]
    brighter = (orig[:, :, :-1] - orig[:, :, 1:]) > 30
    unclipped = (new[:, :, :-1] < 255) & (new[:, :, 1:] > 0)
    assert brighter.any() and bool((new[:, :, :-1] >= new[:, :, 1:])[brighter & unclipped].all())

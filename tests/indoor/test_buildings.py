"""The shipped buildings (issue 26): three to train the waypoint network in and one held out. They differ
in rooms, furniture and materials, each has the paper's obstacle kinds, each one's free floor is one
connected piece, and the held-out building shares no layout with the training ones."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from visreach.worlds.layout import load_layout

from indoor_helpers import SPECS

TRAINING = ("lab", "library", "clinic")
HELD_OUT = "studio"


@pytest.fixture(scope="module")
def buildings():
    return {name: load_layout(SPECS / "layouts" / f"{name}.yaml") for name in (*TRAINING, HELD_OUT)}


def _geometry(layout) -> set:
    """Everything placed in a layout: rooms, walls, glass, recesses and furniture, by position."""
    s = layout.spec
    out = {("room", r.rect) for r in s.rooms}
    out |= {("wall", w.from_, w.to) for w in s.walls} | {("glass", g.from_, g.to) for g in s.glass}
    out |= {("recess", r.rect) for r in s.recesses} | {(f.type, f.center) for f in s.furniture}
    return out


def test_the_held_out_building_shares_no_layout_with_the_training_ones(buildings):
    held = buildings[HELD_OUT]
    assert {r.split for r in held.spec.rooms} == {"test"}
    for name in TRAINING:
        lay = buildings[name]
        assert {r.split for r in lay.spec.rooms} == {"train"}, name
        assert lay.fingerprint != held.fingerprint and lay.name != held.name
        assert not (_geometry(lay) & _geometry(held)), (name, _geometry(lay) & _geometry(held))
        assert not ({r.name for r in lay.spec.rooms} & {r.name for r in held.spec.rooms})
        assert lay.bounds != held.bounds
        # their own materials differ in colour too
        own = lambda L: {tuple(m.color) for m in L.spec.materials.values()}  # noqa: E731
        assert not (own(lay) & own(held)), name


def test_every_building_has_the_papers_obstacle_kinds_and_one_connected_floor(buildings):
    for name, lay in buildings.items():
        kinds = {r.kind for r in lay.footprints}
        assert {"high table leg", "coat stand pole", "pole", "chair leg", "glass", "recess"} <= kinds, (name, kinds)
        assert any(f.type == "chair" and f.by_parts for f in lay.spec.furniture)
        free = ~lay.occupancy(0.05, inflate=0.18)[0]
        labels, n = ndimage.label(free)
        sizes = np.bincount(labels.ravel())[1:]
        assert sizes.max() >= 0.999 * free.sum(), (name, sorted(sizes)[-3:])  # at most a few stray cells apart
    # differing in room shapes: no two buildings have the same rooms or outline
    outlines = {lay.bounds for lay in buildings.values()}
    assert len(outlines) == len(buildings)
    assert len({len(lay.spec.rooms) for lay in buildings.values()}) >= 2


def test_training_on_several_buildings_records_the_recipe_and_errors_per_building(tmp_path):
    """A tiny run of the training command over two training buildings and the held-out one: the real
    renderer, expert and network; the JSON says how many images each building gave and the errors in each."""
    import json

    from visreach.plugins.policies.waypoint_nav.train import main

    out = tmp_path / "net.pt"
    layouts = [str(SPECS / "layouts" / f"{n}.yaml") for n in ("lab", "clinic", HELD_OUT)]
    assert main(["--out", str(out), *sum((["--layout", p] for p in layouts), []), "--images", "24",
                 "--test-images", "8", "--goals", "2", "--test-goals", "1", "--epochs", "1", "--threads", "1"]) == 0
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["recipe"]["images_per_building"] == {"lab": 12, "clinic": 12, "studio": 0}
    assert set(meta["errors_by_building"]["train"]) == {"lab", "clinic"}
    assert set(meta["errors_by_building"]["test"]) == {"studio"}
    assert set(meta["test_rooms"]) == {r.name for r in load_layout(layouts[2]).spec.rooms}
    assert all(e["labels"] > 0 and np.isfinite(e["waypoint_rmse_m"]) for e in meta["errors_by_building"]["train"].values())
    assert set(meta["errors_by_room"]) <= {r.name for p in layouts for r in load_layout(p).spec.rooms}
    # the sample explain renders where the network is verified in another building: training poses only
    sample = meta["coverage_sample"]
    assert sample["buildings"] == ["lab", "clinic", "studio"]
    rows = np.asarray(sample["poses"])
    assert len(rows) == 24 and np.bincount(rows[:, 0].astype(int), minlength=3).tolist() == [12, 12, 0]
    for b, name in ((0, "lab"), (1, "clinic")):
        layout = load_layout(SPECS / "layouts" / f"{name}.yaml")
        inside = rows[rows[:, 0] == b, 1:3]
        train = [i for i, r in enumerate(layout.spec.rooms) if r.split == "train"]
        assert np.isin(layout.room_of(inside), train).all()

"""Indoor findings are confirmed: on a small run of both variants (the real renderer and the shipped
network, and the expert reference), every vision-induced mode the report lists as a finding comes
with a real rollout from one of its cells in which the camera run fails and the expert's succeeds;
the other modes are listed as unconfirmed, never as findings."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from visreach.api import verify
from visreach.core.loader import load_spec

from indoor_helpers import SPECS
from test_end_to_end import small_spec


@pytest.mark.slow
def test_every_indoor_finding_is_confirmed_by_rollout(tmp_path, layout, sensor):
    spec = yaml.safe_load(small_spec(tmp_path, layout).read_text())
    shipped = yaml.safe_load((SPECS / "waypoint-nav.yaml").read_text())["variants"]
    shipped["ideal"]["policy"]["config"]["layout"] = str(SPECS / "layouts" / "office.yaml")
    spec["variants"] = shipped
    path = tmp_path / "both.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    out = tmp_path / "run"
    results = verify(load_spec(path), out, workers=1, log=lambda m: None)
    tube = {r.variant.name: r.failing for r in results}
    grid = results[0].variant.grid
    report = json.loads((out / "report.json").read_text())
    vision = [s for s in report["failure_sets"] if s["kind"] == "vision"]
    assert len(vision) == 1
    vision = vision[0]
    assert vision["modes"]  # on this grid (horizon 6 s) the camera fails near the goal where the expert does not
    for m in vision["modes"]:
        c = m["confirmation"]
        assert m["status"] in ("confirmed", "unconfirmed")
        assert (m["status"] == "confirmed") == any(a["confirms"] for a in c["attempts"])
        for a in c["attempts"]:  # each state tried is a cell that fails with the camera, not with the expert
            idx = tuple(int(np.argmin(np.abs(ax.nodes - a["state"][ax.name]))) for ax in grid.axes)
            assert tube["nominal"][idx] and not tube["ideal"][idx]
        if m["status"] == "confirmed":
            t = m["trajectories"]
            assert t["nominal"]["failed"] and not t["ideal"]["failed"]
    assert vision["findings"] == [m["id"] for m in vision["modes"] if m["status"] == "confirmed"]
    assert not set(vision["findings"]) & set(vision["unconfirmed"])
    # what the camera loop hits from each mode: real rollouts, grouped by the layout's named parts
    from visreach.worlds.layout import load_layout

    names = {f"{r.kind} at ({r.cx:.1f}, {r.cy:.1f})" for r in load_layout(SPECS / "layouts" / "office.yaml").footprints}
    for m in vision["modes"]:
        cs = m["crash_sites"]
        assert 0 < cs["samples"] <= 24 and cs["failed"] <= cs["samples"]
        assert sum(h["rollouts"] for h in cs["hits"]) == cs["failed"] - cs["timed_out"]
        assert all(h["part"] in names | {"outside the layout"} for h in cs["hits"])
        for h in cs["hits"]:
            idx = tuple(int(np.argmin(np.abs(ax.nodes - h["example_start"][ax.name]))) for ax in grid.axes)
            assert tube["nominal"][idx] and not tube["ideal"][idx]  # the start is a cell of the vision-induced set

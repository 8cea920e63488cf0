"""The report of a real (small) run: files, JSON contents, HTML structure."""

import base64
import json
import re

import numpy as np

from visreach.core.grid import Axis, Grid
from visreach.analysis.data import VariantData, estimate_map, from_h5


def test_report_files_and_json(weak_run):
    loaded, results, out = weak_run
    assert (out / "report.html").exists() and (out / "report.json").exists()
    report = json.loads((out / "report.json").read_text())
    assert set(report["variants"]) == {"nominal", "ideal"}
    for name, v in report["variants"].items():
        assert v["plugins"]["policy"]["name"] == "state-feedback" and v["plugins"]["policy"]["version"]
        assert v["solver"]["stop_reason"] in ("horizon", "converged") and 0 < v["tube_volume_fraction"] < 1
    sets = {s["key"]: s for s in report["failure_sets"]}
    assert set(sets) == {"vision:nominal"}  # no other non-ideal variant to differ from
    weak = sets["vision:nominal"]
    tubes = {r.variant.name: r.failing for r in results}
    expected = tubes["nominal"] & ~tubes["ideal"]
    assert weak["cells"] == int(expected.sum()) > 0
    assert 0 < sum(m["cells"] for m in weak["modes"]) <= weak["cells"]
    for m in weak["modes"]:
        assert expected[tuple(m["representative_index"])]  # the representative is one of the set's states
        for state, (lo, hi) in m["bbox"].items():
            assert lo <= m["representative"][state] <= hi
        t = m["trajectories"]
        assert set(t) == {"nominal", "ideal"}
        if m["depth_cells"] > 1:  # inside, not on the boundary: the weak loop fails, the ideal one does not
            assert t["nominal"]["failed"] and not t["ideal"]["failed"]
    assert len(report["slices"]) == 3 and all(s["figure"].endswith(".png") for s in report["slices"])
    assert any(m["depth_cells"] > 1 for m in weak["modes"])


def test_report_html_is_self_contained(weak_run):
    _, _, out = weak_run
    text = (out / "report.html").read_text()
    srcs = re.findall(r'<img[^>]*\ssrc="([^"]*)"', text)
    assert len(srcs) >= 5
    for src in srcs:
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"
    assert not re.search(r'(src|href)="(https?:|//|file:)', text)
    assert "<link" not in text
    for heading in ("Summary", "Tube slices", "Vision-induced failures: nominal"):
        assert heading in text
    assert 'id="load-check"' in text


def test_estimates_are_what_the_policy_declares(weak_run):
    """Only `Policy.state_estimates(config)` says which diagnostic estimates which state: no
    guessing from names, and nothing for a run whose policy is not known."""
    from visreach.plugins.policies.tiny_taxinet import TinyTaxiNetPolicy

    loaded, _, out = weak_run
    grid = Grid((Axis("px", -1, 1, 3, unit="m"), Axis("theta", -1, 1, 3, unit="deg")))
    z = np.zeros((3, 3))
    diags = {"px": z, "theta_est": z, "cte": z, "he": z}
    d = VariantData("v", grid, grid, z > 0, z, z, "brt", 1.0, diagnostics=diags)
    assert estimate_map(d) == {}
    d.variant = loaded.base  # state-feedback: it estimates nothing
    assert estimate_map(d) == {}
    assert TinyTaxiNetPolicy.state_estimates(None) == {"cte": "px", "he": "theta"}


def test_results_h5_round_trip(weak_run):
    loaded, results, out = weak_run
    datas = from_h5(out, loaded)
    for r in results:
        d = datas[r.variant.name]
        assert d.grid.axes == r.variant.grid.axes
        assert (d.tube == r.failing).all() and d.variant.name == r.variant.name


def test_failure_sets_of_three_variants():
    from visreach.analysis.failures import failure_sets

    grid = Grid((Axis("px", 0, 9, 10, unit="m"), Axis("theta", 0, 9, 10, unit="deg")))
    z = np.zeros((10, 10))
    tubes = {"nominal": np.zeros((10, 10), bool), "ideal": np.zeros((10, 10), bool), "night": np.zeros((10, 10), bool)}
    tubes["ideal"][:2] = True
    tubes["nominal"][:4] = True
    tubes["night"][:2] = True
    tubes["night"][:, 8:] = True
    datas = {n: VariantData(n, grid, grid, t, z, z, "brt", 1.0) for n, t in tubes.items()}
    sets, notes = failure_sets(datas, "ideal")
    got = {s.key: int(s.mask.sum()) for s in sets}
    assert got == {"vision:nominal": 20, "vision:night": 16, "diff:nominal-night": 16, "diff:night-nominal": 12}
    assert not notes
    del datas["ideal"]
    sets, notes = failure_sets(datas, "ideal")  # named, but not among the results
    assert {s.key for s in sets} == {"diff:nominal-night", "diff:night-nominal"} and "'ideal'" in notes[0]
    sets, notes = failure_sets(datas, None)  # no reference at all: only differences, and a note saying so
    assert {s.key for s in sets} == {"diff:nominal-night", "diff:night-nominal"} and "report.reference" in notes[0]
    sets, notes = failure_sets(datas, "night")  # any variant can be the reference
    assert {s.key for s in sets} == {"vision:nominal"} and not notes


def test_error_maps_measure_estimate_minus_truth():
    from visreach.report.plots import error_maps

    grid = Grid((Axis("px", -2, 2, 5, unit="m"), Axis("py", 0, 4, 5, unit="m"), Axis("theta", -4, 4, 9, unit="deg")))
    px, py, th = np.meshgrid(*grid.coordinates, indexing="ij")
    diags = {"cte": px + 0.5, "he": th - 2 * (px > 0)}  # cte off by 0.5 m everywhere; he off by 2 deg right of 0

    class Policy:
        @classmethod
        def state_estimates(cls, config):
            return {"cte": "px", "he": "theta"}

    class Choice:
        class registration:
            cls = Policy
        config = None

    class FakeVariant:
        policy = Choice

    d = VariantData("v", grid, grid, px > 1.5, px, px, "brt", 1.0, diagnostics=diags, variant=FakeVariant)
    est = estimate_map(d)
    assert est == {"cte": "px", "he": "theta"}
    png, stats = error_maps(d, est, ("px", "theta"), {"py": 2.0}, "test")
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert np.isclose(stats["cte"]["mean_abs_error"], 0.5) and np.isclose(stats["cte"]["max_abs_error"], 0.5)
    assert np.isclose(stats["he"]["mean_abs_error"], 2 * 2 / 5) and np.isclose(stats["he"]["max_abs_error"], 2)


def test_the_reference_is_what_the_spec_declares(weak_run, weak_spec, tmp_path):
    """report.reference, not a variant's name, decides what vision-induced failures are measured against;
    without a reference the report and the log say so."""
    import shutil

    from visreach.core.loader import load_spec
    from visreach.report.write import write_report_from_run

    loaded, results, out = weak_run
    coarse = list(loaded.overrides)  # the grid the fixture's run was made on
    run = tmp_path / "run"
    shutil.copytree(out, run)
    swapped = load_spec(weak_spec, coarse + ["report.reference=nominal"])
    write_report_from_run(swapped, run, log=lambda m: None, simulate=False)
    report = json.loads((run / "report.json").read_text())
    assert [s["key"] for s in report["failure_sets"]] == ["vision:ideal"]
    tubes = {r.variant.name: r.failing for r in results}
    assert report["failure_sets"][0]["cells"] == int((tubes["ideal"] & ~tubes["nominal"]).sum())

    renamed = tmp_path / "renamed.yaml"  # the same two systems, neither named ideal
    renamed.write_text(weak_spec.read_text().replace("\n  ideal:", "\n  strong:"))
    alone = load_spec(renamed, coarse)
    assert alone.reference is None and "report.reference" in alone.reference_note
    from visreach.analysis.data import from_results
    from visreach.report.write import write_report_from

    datas = from_results(results)
    datas["strong"] = datas.pop("ideal")
    lines = []
    write_report_from(alone, datas, run, log=lines.append, simulate=False)
    report = json.loads((run / "report.json").read_text())
    assert {s["key"] for s in report["failure_sets"]} == {"diff:nominal-strong", "diff:strong-nominal"}
    assert any("report.reference" in n for n in report["notes"])
    assert any("No reference variant" in line for line in lines)

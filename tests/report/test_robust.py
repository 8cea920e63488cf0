"""The report never falls over as a whole: brat rollouts that time out, a brt spec with a brat variant,
a slice plane that misses every set, a section or figure that raises, and a damaged results.h5
(issue 16's crashes, issue 17 item 8). Real runs on small grids with the state sensor."""

import json
import shutil

import h5py
import numpy as np
import pytest

from visreach.analysis.data import from_h5
from visreach.api import verify
from visreach.cli.main import main
from visreach.core.errors import UserError
from visreach.core.loader import load_spec
from visreach.report import plots
from visreach.report.model import SectionBuilder
from visreach.report.write import SECTIONS, write_report_from

from pathlib import Path

SPECS = Path(__file__).resolve().parents[2] / "specs"


def quiet(_msg):
    pass


SMALL = ["system.states.px.points=17", "system.states.py.points=7", "system.states.theta.points=17"]
BASE = (SPECS / "taxinet-ideal.yaml").read_text().split("\nreport:")[0]
WEAK_LAW, PAPER_LAW = '"-0.3 * px - 0.2 * theta"', '"-0.74 * px - 0.44 * theta"'

# reach a narrow goal downtrack while staying on the runway: from most states a rollout runs out of
# time rather than crashing, which is how a brat run normally fails
BRAT = BASE.replace("name: taxinet-ideal", "name: brat-weak").replace("type: brt", "type: brat").replace(
    "failure: abs(px) >= 10", "goal: py >= 135 and abs(px) <= 1.5\nobstacles: abs(px) >= 10").replace(
    PAPER_LAW, WEAK_LAW) + f"\nvariants:\n  ideal: {{policy: {{config: {{law: {{phi: {PAPER_LAW}}}}}}}}}\n"
MIXED = BASE.replace("name: taxinet-ideal", "name: mixed") + """
variants:
  other:
    analysis: {type: brat, horizon: 8.0}
    failure: null
    goal: py >= 240
    obstacles: abs(px) >= 10
"""
NO_PLANE = BASE.replace("name: taxinet-ideal", "name: no-plane").replace("failure: abs(px) >= 10", "failure: py >= 240") + """
report:
  slices:
    - {axes: [px, theta], at: {py: 110}}
"""


def cli(args) -> int:
    try:
        main(args)
    except SystemExit as exc:
        return exc.code
    return 0


def run(tmp_path, text: str, name: str):
    spec = tmp_path / f"{name}.yaml"
    spec.write_text(text)
    loaded = load_spec(spec, SMALL)
    out = tmp_path / f"run-{name}"
    results = verify(loaded, out, workers=1, log=quiet)
    return loaded, results, out


def timed_out(report: dict) -> list:
    return [(s["key"], m["id"], v) for s in report["failure_sets"] for m in s["modes"]
            for v, t in m["trajectories"].items() if t["timed_out"]]


@pytest.mark.parametrize("text, name, variant", [(BRAT, "brat", "nominal"), (MIXED, "mixed", "other")])
def test_brat_rollouts_that_time_out(tmp_path, text, name, variant):
    loaded, _, out = run(tmp_path, text, name)
    report = json.loads((out / "report.json").read_text())
    late = timed_out(report)
    assert late and all(v == variant for _, _, v in late)  # the case that crashed: failed, no failure time
    for key, mode, v in late:
        t = next(m for s in report["failure_sets"] if s["key"] == key for m in s["modes"] if m["id"] == mode)
        assert t["trajectories"][v]["failed"] and t["trajectories"][v]["failure_time_s"] is None
    assert report["problems"] == []
    assert "does not reach the goal" in (out / "report.html").read_text()


def test_slice_plane_that_meets_no_set(tmp_path):
    loaded, _, out = run(tmp_path, NO_PLANE, "no-plane")
    assert (out / "slices" / "px-theta_py110.png").read_bytes()[:4] == b"\x89PNG"
    report = json.loads((out / "report.json").read_text())
    assert report["slices"][0]["figure"] == "report/slice_px-theta_py110.png" and report["problems"] == []


def test_a_failing_section_or_figure_costs_only_itself(weak_run, tmp_path, monkeypatch):
    loaded, _, run_dir = weak_run
    out = tmp_path / "copy"
    shutil.copytree(run_dir, out)

    def broken(ctx):
        raise RuntimeError("this section is broken")

    def no_slices(*args, **kwargs):
        raise ValueError("Contour levels must be increasing")

    monkeypatch.setattr(plots, "tube_slice", no_slices)
    lines = []
    report = write_report_from(loaded, from_h5(out, loaded), out, log=lines.append, simulate=False,
                               sections=[*SECTIONS[:2], SectionBuilder("broken", "A broken section", broken,
                                                                       {"broken": []}), *SECTIONS[2:]])
    where = [p.where for p in report.problems]
    assert where[:3] == [f"figure slice_{n}" for n in ("px-theta_py110", "px-theta_py160", "px-theta_py210")]
    assert "section 'A broken section'" in where
    text = (out / "report.html").read_text()
    assert text.count("Contour levels must be increasing") == 3 and "this section is broken" in text
    assert "Vision-induced failures: nominal" in text  # the sections after the broken one are there
    data = json.loads((out / "report.json").read_text())
    assert data["broken"] == [] and data["failure_sets"] and all(s["figure"] is None for s in data["slices"])
    assert any("A broken section" in line and "could not be built" in line for line in lines)
    assert sum(line.startswith("report: figure slice_") and "not shown" in line for line in lines) == 3


def test_visreach_report_rebuilds_it(weak_spec, weak_run, tmp_path, capsys):
    _, _, run_dir = weak_run
    out = tmp_path / "copy"
    shutil.copytree(run_dir, out)
    (out / "report.html").unlink()
    overrides = sum((["--set", s] for s in ("system.states.px.points=17", "system.states.py.points=5",
                                            "system.states.theta.points=17")), [])
    assert cli(["report", str(weak_spec), "--run", str(out), *overrides]) == 0, capsys.readouterr().err
    assert "Vision-induced failures" in (out / "report.html").read_text()


def _damage(path, how: str):
    if how == "missing":
        with h5py.File(path, "r+") as fh:
            del fh["nominal/tube"]
        return
    with h5py.File(path, "r") as fh:  # overwrite the first stored chunk of the tube with noise
        info = fh["nominal/tube"].id.get_chunk_info(0)
    with open(path, "r+b") as f:
        f.seek(info.byte_offset)
        f.write(np.random.default_rng(0).integers(0, 256, info.size, dtype=np.uint8).tobytes())


@pytest.mark.parametrize("how, words", [("missing", "is missing"), ("corrupt", "cannot be read")])
def test_damaged_results_file_is_a_user_error(weak_spec, weak_run, ideal_run, tmp_path, capsys, how, words):
    _, _, run_dir = weak_run
    bad = tmp_path / "bad"
    bad.mkdir()
    shutil.copy(run_dir / "results.h5", bad / "results.h5")
    _damage(bad / "results.h5", how)
    with pytest.raises(UserError) as err:
        from_h5(bad)
    assert str(bad / "results.h5") in str(err.value) and "/nominal/tube" in str(err.value)
    for args in (["report", str(weak_spec), "--run", str(bad), "--no-simulate"],
                 ["compare", str(bad), str(ideal_run[2]), "--out", str(tmp_path / "cmp")]):
        code = cli(args)
        text = capsys.readouterr().err
        assert code == 1 and words in text and "/nominal/tube" in text and "Traceback" not in text

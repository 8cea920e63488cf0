"""A run is never mixed up with another spec's, or damaged silently (issue 29, items 1-3, 16, 17, minor).

Two small real runs (the state sensor: seconds): a unicycle BRT with a `biased` variant, and a double
integrator of another spec. Every command that reads a run with a spec refuses the other spec's run,
or the same spec's run under other --set values, before writing anything.
"""

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from visreach.analysis.data import from_h5
from visreach.api import read, verify
from visreach.cli.main import main
from visreach.core.errors import UserError
from visreach.core.loader import load_spec

UNI = """\
visreach: 1
name: unicycle
system:
  states:
    x: {range: [-2, 2], points: 17}
    y: {range: [-2, 2], points: 13}
    th: {range: [-3.14159265, 3.14159265], points: 12, periodic: true}
  controls: {w: {}}
  parameters: {v: 1.0}
  dynamics: {x: v * cos(th), y: v * sin(th), th: w}
policy: {type: state-feedback, config: {law: {w: "-0.5 * x"}}}
failure: x**2 + y**2 >= 1.8**2
analysis: {type: brt, horizon: 1.0, batch_size: 512}
variants:
  biased: {policy: {config: {law: {w: "-0.5 * x + 0.4"}}}}
"""

DINT = """\
visreach: 1
name: dint
system:
  states:
    p: {range: [-2, 2], points: 21}
    v: {range: [-2, 2], points: 21}
  controls: {a: {}}
  dynamics: {p: v, v: a}
policy: {type: state-feedback, config: {law: {a: "-p - v"}}}
failure: abs(p) >= 1.8
analysis: {type: brt, horizon: 1.0}
"""


def quiet(_msg):
    pass


def cli(args, capsys):
    try:
        main([str(a) for a in args])
        code = 0
    except SystemExit as exc:
        code = exc.code
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def files_of(folder: Path) -> dict:
    """Every file under `folder` with its size and modification time: what 'nothing written' compares."""
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in sorted(folder.rglob("*")) if p.is_file() and p.name != ".lock"}


@pytest.fixture(scope="module")
def specs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("specs")
    (folder / "uni.yaml").write_text(UNI)
    (folder / "dint.yaml").write_text(DINT)
    return folder / "uni.yaml", folder / "dint.yaml"


@pytest.fixture(scope="module")
def runs(specs, tmp_path_factory):
    uni, dint = specs
    a = tmp_path_factory.mktemp("uni-run")
    b = tmp_path_factory.mktemp("dint-run")
    verify(load_spec(uni), a, workers=1, report=False, log=quiet)
    verify(load_spec(dint), b, workers=1, report=False, log=quiet)
    return a, b


def copy_run(run: Path, to: Path) -> Path:
    shutil.copytree(run, to)
    return to


def test_report_refuses_a_run_of_another_spec_and_writes_nothing(specs, runs, tmp_path, capsys):
    uni, dint = specs
    a = copy_run(runs[0], tmp_path / "uni")
    before = files_of(a)
    code, _, err = cli(["report", dint, "--run", a, "--no-simulate"], capsys)
    assert code == 1 and "Traceback" not in err
    assert "run of spec 'unicycle', not of 'dint'" in err
    assert files_of(a) == before and not (a / "report.html").exists()


def test_report_refuses_the_same_spec_under_other_settings(specs, runs, tmp_path, capsys):
    uni, _ = specs
    a = copy_run(runs[0], tmp_path / "uni")
    before = files_of(a)
    code, _, err = cli(["report", uni, "--run", a, "--no-simulate", "--set", "system.states.x.points=9"], capsys)
    assert code == 1 and "Traceback" not in err
    assert "system.states.x.points is 17 in the run, 9 here" in err and "no --set" in err
    assert files_of(a) == before
    # a setting the results do not depend on (the report's own) is not a mismatch
    code, _, err = cli(["report", uni, "--run", a, "--no-simulate", "--set", "report.agreement.states=2"], capsys)
    assert code == 0, err
    assert (a / "report.html").exists()


def test_simulate_and_falsify_of_another_specs_run_refuse_without_traceback(specs, runs, tmp_path, capsys):
    uni, dint = specs
    a, b = runs
    out = tmp_path / "sim"
    code, _, err = cli(["simulate", uni, "--at", "x=0,y=0,th=0", "--run", b, "--out", out], capsys)
    assert code == 1 and "Traceback" not in err and "run of spec 'dint', not of 'unicycle'" in err
    assert not out.exists()
    code, _, err = cli(["simulate", dint, "--at", "p=0,v=0", "--run", a, "--out", out], capsys)
    assert code == 1 and "Traceback" not in err and "run of spec 'unicycle', not of 'dint'" in err
    assert not out.exists()
    code, _, err = cli(["falsify", dint, "--budget", 5, "--run", a, "--out", tmp_path / "fal"], capsys)
    assert code == 1 and "Traceback" not in err and "run of spec 'unicycle', not of 'dint'" in err
    assert not (tmp_path / "fal").exists()
    # a run of this spec on another grid: said, not silently looked up on the wrong grid
    code, _, err = cli(["simulate", uni, "--at", "x=0,y=0,th=0", "--run", a, "--out", out,
                        "--set", "system.states.y.points=7"], capsys)
    assert code == 1 and "system.states.y.points is 13 in the run, 7 here" in err
    # the run's own settings: accepted, and it says whether the start is in the tube
    code, text, err = cli(["simulate", uni, "--at", "x=0,y=0,th=0", "--run", a, "--out", out, "--no-frames"], capsys)
    assert code == 0, err
    assert "outside the tube" in text


def test_explain_and_dataset_refuse_another_specs_run(specs, runs, tmp_path, capsys):
    uni, dint = specs
    a, b = runs
    code, _, err = cli(["explain", uni, "--run", b], capsys)
    assert code == 1 and "Traceback" not in err and "run of spec 'dint', not of 'unicycle'" in err
    data = tmp_path / "data.h5"
    code, _, err = cli(["dataset", dint, "--run", a, "--out", data, "--samples", 10, "--quiet"], capsys)
    assert code == 1 and "Traceback" not in err and "run of spec 'unicycle', not of 'dint'" in err
    assert not data.exists()


def test_dataset_out_of_another_run_does_not_keep_its_labels(specs, runs, tmp_path, capsys):
    uni, _ = specs
    a = runs[0]
    law = "policy.config.law.w=-2 * x"  # another run of the same spec: other tubes, same states and sensor
    other = tmp_path / "other"
    verify(load_spec(uni, [law]), other, workers=1, report=False, log=quiet)
    data = tmp_path / "data.h5"
    code, _, err = cli(["dataset", uni, "--run", a, "--out", data, "--samples", 20, "--exclude-band", 0,
                        "--quiet"], capsys)
    assert code == 0, err
    with h5py.File(data) as fh:
        labels_a = fh["label"][...]
    code, _, err = cli(["dataset", uni, "--run", other, "--out", data, "--samples", 20, "--exclude-band", 0,
                        "--quiet", "--set", law], capsys)
    assert code == 1 and "made from another run" in err and "Traceback" not in err
    with h5py.File(data) as fh:
        assert (fh["label"][...] == labels_a).all()  # the file is left as it was, not relabelled halfway


def test_verify_one_variant_into_a_run_keeps_the_others(specs, runs, tmp_path, capsys):
    uni, dint = specs
    a = copy_run(runs[0], tmp_path / "uni")
    before = read(a)
    with h5py.File(a / "results.h5") as fh:
        check = fh["nominal"].attrs["horizon_check"]
    code, _, err = cli(["verify", uni, "--out", a, "--variant", "biased", "--variant", "biased", "--quiet",
                        "--workers", 1], capsys)
    assert code == 0, err
    after = read(a)
    assert list(after) == ["nominal", "biased"]
    with h5py.File(a / "results.h5") as fh:
        assert fh["nominal"].attrs["horizon_check"] == check  # the kept tube keeps its horizon check
    assert (after["nominal"].tube == before["nominal"].tube).all()
    assert (after["biased"].tube == before["biased"].tube).all()
    summary = json.loads((a / "summary.json").read_text())
    assert list(summary["variants"]) == ["nominal", "biased"]
    report = (a / "report.html").read_text()
    assert "reference" not in report or "missing" not in report
    assert "biased" in report and "nominal" in report
    # the same spec under other settings: refused before sampling, the run untouched
    files = files_of(a)
    code, _, err = cli(["verify", uni, "--out", a, "--variant", "biased", "--quiet", "--workers", 1,
                        "--set", "system.states.x.points=9"], capsys)
    assert code == 1 and "Traceback" not in err
    assert "system.states.x.points is 17 in the run, 9 here" in err and "no --variant" in err
    assert files_of(a) == files
    # another spec's run: refused too
    b = copy_run(runs[1], tmp_path / "dint")
    files = files_of(b)
    code, _, err = cli(["verify", uni, "--out", b, "--variant", "biased", "--quiet", "--workers", 1], capsys)
    assert code == 1 and "run of spec 'dint', not of 'unicycle'" in err
    assert files_of(b) == files


def flip_bit(path: Path, dataset: str, index: int = 0) -> None:
    """Flip one bit of an uncompressed dataset's first value, in the file's bytes."""
    with h5py.File(path, "r") as fh:
        ds = fh[dataset]
        offset = ds.id.get_offset()
        assert offset is not None  # contiguous storage: the bytes are where the offset says
        item = ds.dtype.itemsize
    with open(path, "r+b") as f:
        f.seek(offset + index * item + item - 2)
        byte = f.read(1)
        f.seek(offset + index * item + item - 2)
        f.write(bytes([byte[0] ^ 0x10]))


def test_a_flipped_bit_in_the_results_is_a_clear_error(specs, runs, tmp_path, capsys):
    uni, _ = specs
    a = copy_run(runs[0], tmp_path / "uni")
    with h5py.File(a / "results.h5") as fh:
        px0 = fh["nominal/grid/x"][0]
    flip_bit(a / "results.h5", "nominal/x")
    with h5py.File(a / "results.h5") as fh:
        assert fh["nominal/grid/x"][0] != px0  # the damage is real: h5py reads it without a complaint
    for reader in (lambda: from_h5(a), lambda: read(a), lambda: from_h5(a, load_spec(uni))):
        with pytest.raises(UserError, match="does not match its checksum"):
            reader()
    before = files_of(a)
    code, _, err = cli(["report", uni, "--run", a, "--no-simulate"], capsys)
    assert code == 1 and "/nominal/grid/x does not match its checksum" in err and "Traceback" not in err
    assert files_of(a) == before


def test_a_run_of_an_older_format_says_so(specs, runs, tmp_path, capsys):
    uni, _ = specs
    a = copy_run(runs[0], tmp_path / "uni")
    with h5py.File(a / "results.h5", "r+") as fh:
        fh.attrs["format"] = 1
        for name in ("nominal", "biased"):
            del fh[name].attrs["spec_identity"]
    for args in (["report", uni, "--run", a, "--no-simulate"], ["compare", a, runs[0], "--out", tmp_path / "c"]):
        code, _, err = cli(args, capsys)
        assert code == 1 and "older visreach (results format 1)" in err and "Traceback" not in err


def test_a_tube_of_the_wrong_shape_is_refused(specs, runs, tmp_path, capsys):
    """Even with checksums rewritten to match (they guard against damage, not against an edit)."""
    from visreach.core import digests

    uni, _ = specs
    a = copy_run(runs[0], tmp_path / "uni")
    with h5py.File(a / "results.h5", "r+") as fh:
        del fh["nominal/tube"]
        fh["nominal"].create_dataset("tube", data=np.zeros((17, 13, 5), bool))
        digests.seal(fh)
    code, _, err = cli(["report", uni, "--run", a, "--no-simulate"], capsys)
    assert code == 1 and "/nominal/tube has shape [17, 13, 5], not the grid's [17, 13, 12]" in err
    assert not (a / "report.html").exists()
    with pytest.raises(UserError, match="nominal/tube has shape"):
        read(a)


FLOOR = """\
visreach: 1
name: floor
system:
  states:
    x: {range: [6.0, 16.0], points: 21}
    y: {range: [4.5, 14.5], points: 17}
  controls: {ux: {}, uy: {}}
  dynamics: {x: ux, y: uy}
policy: {type: state-feedback, config: {law: {ux: "11 - x", uy: "9.5 - y"}}}
goal: (x - 11)**2 + (y - 9.5)**2 <= 0.3**2
obstacles: {layout: maps/office.yaml}
analysis: {type: brat, horizon: 1.0}
"""


def test_a_run_whose_layout_file_changed_is_refused(tmp_path, capsys):
    """The identity covers the bytes of the files a spec names, not only their names."""
    office = Path(__file__).resolve().parents[2] / "specs" / "layouts" / "office.yaml"
    (tmp_path / "maps").mkdir()
    layout = tmp_path / "maps" / "office.yaml"
    layout.write_text(office.read_text())
    spec = tmp_path / "floor.yaml"
    spec.write_text(FLOOR)
    run = tmp_path / "run"
    verify(load_spec(spec), run, workers=1, report=False, log=quiet)
    layout.write_text(office.read_text() + "\n# moved a wall\n")
    before = files_of(run)
    code, _, err = cli(["report", spec, "--run", run, "--no-simulate"], capsys)
    assert code == 1 and "file maps/office.yaml has changed since the run" in err and "Traceback" not in err
    assert files_of(run) == before


def test_another_specs_run_made_with_set_values_is_named_not_misapplied(specs, tmp_path, capsys):
    """The run's own --set values (system.states.p.points) would not fit this spec: the message says
    whose run it is, not that this spec lacks a state p."""
    uni, dint = specs
    run = tmp_path / "dint"
    verify(load_spec(dint, ["system.states.p.points=15"]), run, workers=1, report=False, log=quiet)
    for args in (["simulate", uni, "--at", "x=0,y=0,th=0", "--run", run, "--out", tmp_path / "sim"],
                 ["falsify", uni, "--budget", 3, "--run", run, "--out", tmp_path / "fal"],
                 ["report", uni, "--run", run, "--no-simulate"]):
        code, _, err = cli(args, capsys)
        assert code == 1 and "Traceback" not in err and "run of spec 'dint', not of 'unicycle'" in err, err
    assert not (tmp_path / "sim").exists() and not (tmp_path / "fal").exists()


def test_an_empty_grid_axis_and_another_runs_summary_are_not_a_traceback(specs, runs, tmp_path, capsys):
    from visreach.core import digests

    uni, dint = specs
    a = copy_run(runs[0], tmp_path / "uni")
    shutil.copy(runs[1] / "summary.json", a / "summary.json")  # the dint run's summary beside the unicycle's results
    datas = from_h5(a, load_spec(uni))
    assert datas["nominal"].timings == {}  # not the other run's figures
    with h5py.File(a / "results.h5", "r+") as fh:
        del fh["nominal/grid/x"]
        fh["nominal"].create_dataset("grid/x", data=np.zeros(0))
        digests.seal(fh)
    code, _, err = cli(["report", uni, "--run", a, "--no-simulate"], capsys)
    assert code == 1 and "Traceback" not in err and "damaged results file" in err, err

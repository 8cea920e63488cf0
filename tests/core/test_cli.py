"""The command line as a user runs it: exit codes, messages, no tracebacks for user errors."""

import json
import os
import subprocess
import sys
from pathlib import Path

import click
import h5py
import jsonschema
import yaml

SPECS = Path(__file__).resolve().parents[2] / "specs"


def run(*args, cwd=None, env=None):
    full_env = dict(os.environ, **(env or {}))
    return subprocess.run([sys.executable, "-m", "visreach.cli.main", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, env=full_env, timeout=600)


def test_validate_good_spec():
    r = run("validate", SPECS / "taxinet-ideal.yaml")
    assert r.returncode == 0, r.stderr
    assert "valid" in r.stdout and "101 x 101 x 101" in r.stdout


def test_validate_bad_spec_lists_every_error_without_traceback(tmp_path):
    bad = tmp_path / "bad.yaml"
    text = (SPECS / "taxinet-ideal.yaml").read_text()
    text = text.replace("points: 101, unit: m,   label: cross-track", "points: 0, unit: m,   label: cross-track")
    text = text.replace("type: state-feedback", "type: state-feedbak").replace("horizon: 8.0", "horizon: soon")
    bad.write_text(text)
    r = run("validate", bad)
    assert r.returncode == 1
    assert "Traceback" not in r.stderr
    assert "3 problems" in r.stderr
    assert f"{bad}:11: system.states.px.points" in r.stderr
    assert "policy.type" in r.stderr and "state-feedbak" in r.stderr
    assert "analysis.horizon" in r.stderr


def test_debug_shows_the_traceback(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("visreach: 1\nname: x\n")
    assert "Traceback" not in run("validate", bad).stderr
    assert "Traceback" in run("validate", bad, env={"VISREACH_DEBUG": "1"}).stderr


def test_missing_spec_file(tmp_path):
    r = run("validate", tmp_path / "nope.yaml")
    assert r.returncode == 1 and "no such spec file" in r.stderr and "Traceback" not in r.stderr


def test_schema_validates_the_shipped_specs():
    r = run("schema")
    assert r.returncode == 0
    schema = json.loads(r.stdout)
    for path in SPECS.glob("*.yaml"):
        jsonschema.validate(yaml.safe_load(path.read_text()), schema)
    names = {o["title"] for o in schema["$defs"]["PolicyChoice"]["anyOf"]}
    assert "state-feedback" in names
    bad = yaml.safe_load((SPECS / "taxinet-ideal.yaml").read_text())
    bad["analysis"]["solver"]["config"]["accuracy"] = "extreme"
    try:
        jsonschema.validate(bad, schema)
    except jsonschema.ValidationError:
        pass
    else:
        raise AssertionError("the schema accepted an unknown solver accuracy")


def test_verify_with_overrides_writes_results_then_reuses_the_field(tmp_path):
    out = tmp_path / "run"
    args = ["verify", SPECS / "taxinet-ideal.yaml", "--out", out, "--workers", "1",
            "--set", "system.states.px.points=21", "--set", "system.states.py.points=5",
            "--set", "system.states.theta.points=21"]
    first = run(*args)
    assert first.returncode == 0, first.stderr
    assert "sampling 2,205 states" in first.stdout
    # not a terminal: progress comes as lines, closed by one per task
    assert "sampling nominal: 2,205/2,205 states (100%) in" in first.stderr, first.stderr
    assert "solving nominal: 8.00/8 s of the horizon (100%) in" in first.stderr
    with h5py.File(out / "results.h5") as fh:
        g = fh["nominal"]
        assert g["value"].shape == (21, 5, 21) and g["tube"].dtype == bool
        assert list(g["grid/px"][...][[0, -1]]) == [-11, 11]
        assert g["controls"].shape == (21, 5, 21, 1)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["variants"]["nominal"]["grid"]["px"]["points"] == 21
    assert 0 < summary["variants"]["nominal"]["tube_volume_fraction"] < 1
    assert len(list((out / "slices").glob("*.png"))) == 3
    second = run(*args)
    assert second.returncode == 0 and "field reused" in second.stdout


def test_unknown_variant_is_a_user_error(tmp_path):
    r = run("verify", SPECS / "taxinet-ideal.yaml", "--out", tmp_path, "--variant", "night")
    assert r.returncode == 1 and "no variant named night" in r.stderr


def test_render_state_sensor_reports_the_observation(tmp_path):
    r = run("render", SPECS / "taxinet-ideal.yaml", "--at", "px=1,py=110,theta=-3", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "[1.0, 110.0, -3.0]" in r.stdout
    r = run("render", SPECS / "taxinet-ideal.yaml", "--at", "px=1,theta=-3", cwd=tmp_path)
    assert r.returncode == 1 and "give a value for py" in r.stderr


def test_listing_plugins_and_validating_import_no_heavy_package():
    """Start-up stays fast: registration and validating the shipped specs (state-only, and camera
    ones with their networks' weights) import neither torch, SAPIEN nor matplotlib."""
    code = ("import sys; from visreach.cli.main import main\n"
            "for argv in (['plugins'], *(['validate', spec] for spec in sys.argv[1:])):\n"
            "    try: main(argv)\n"
            "    except SystemExit as exc: assert not exc.code, exc.code\n"
            "print(sorted(m for m in ('torch', 'sapien', 'matplotlib') if m in sys.modules))")
    specs = [str(SPECS / name) for name in ("taxinet-ideal.yaml", "taxinet.yaml", "waypoint-nav.yaml")]
    r = subprocess.run([sys.executable, "-c", code, *specs], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.count(": valid.") == 3, r.stdout
    assert r.stdout.strip().splitlines()[-1] == "[]"


# These write one file that another command takes as its input (a data set, a monitor, weights).
FILE_OUT = {"dataset", "train-monitor", "retrain"}


def test_every_option_of_every_command_has_help_and_quiet():
    from visreach.cli.main import cli

    for name, command in cli.commands.items():
        params = [p for p in command.params if isinstance(p, click.Option)]
        assert any(p.name == "quiet" for p in params), f"{name} has no --quiet"
        bare = [p.opts[0] for p in params if not p.help]
        assert not bare, f"visreach {name}: options without help: {bare}"
        outs = [p for p in params if p.name == "out"]
        if name not in FILE_OUT:
            assert all(p.metavar == "DIR" for p in outs), f"visreach {name} --out is not a folder"


def test_at_and_from_are_one_option(tmp_path):
    for option in ("--at", "--from"):
        r = run("render", SPECS / "taxinet-ideal.yaml", option, "px=1,py=110,theta=-3", "--quiet", cwd=tmp_path)
        assert r.returncode == 0 and "[1.0, 110.0, -3.0]" in r.stdout, r.stderr


def test_progress_lines_when_output_is_not_a_terminal():
    import io

    from visreach.core.progress import Reporter

    now = [0.0]
    stream = io.StringIO()
    reporter = Reporter(every=10, stream=stream, clock=lambda: now[0])
    with reporter.task("sampling nominal", total=1000, unit="states") as advance:
        for _ in range(10):
            now[0] += 4.0
            advance(50)
    lines = stream.getvalue().splitlines()
    # a line each time 10 s have passed (at 12, 24 and 36 s of the 40), then the closing one
    assert lines[0] == "sampling nominal: 150/1,000 states (15%), 12.5 states/s, about 1 min 8 s left"
    assert len(lines) == 4 and lines[-1] == "sampling nominal: 500/1,000 states (50%) in 40 s"
    silent = io.StringIO()
    with Reporter(enabled=False, stream=silent).task("x", total=3, unit="states") as advance:
        advance(3)
    assert silent.getvalue() == ""


def test_the_shipped_schema_is_what_visreach_schema_writes(tmp_path):
    """The specs' first line points editors at docs/visreach.schema.json: it must exist and be current."""
    r = run("schema", "--out", tmp_path, "--quiet")
    assert r.returncode == 0, r.stderr
    shipped = SPECS.parent / "docs" / "visreach.schema.json"
    assert json.loads(shipped.read_text()) == json.loads((tmp_path / "visreach.schema.json").read_text()), \
        "docs/visreach.schema.json is stale: run `make schema` (visreach schema --out docs)"
    for spec in SPECS.glob("*.yaml"):
        assert spec.read_text().startswith("# yaml-language-server: $schema=../docs/visreach.schema.json")
    configs = (tmp_path / "plugin-configs.md").read_text()
    assert (SPECS.parent / "docs" / "plugin-configs.md").read_text() == configs, \
        "docs/plugin-configs.md is stale: run `make schema` (visreach schema --out docs)"
    from visreach.core.registry import build_registry

    for reg in build_registry(entry_points=False):
        assert f"### `{reg.name}`" in configs, f"docs/plugin-configs.md does not document {reg.name}"

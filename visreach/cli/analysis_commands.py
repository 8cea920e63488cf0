"""Commands of the failure report: simulate, compare, falsify, report (registered on `visreach`)."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import click

from ..core.errors import UserError

set_option = click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
                          help="Override a spec value, e.g. --set system.states.px.points=21 (repeatable).")


def _load(spec: str, overrides):
    from ..core.loader import load_spec

    if not Path(spec).exists():
        raise UserError(f"{spec}: no such spec file")
    return load_spec(Path(spec), overrides)


def _run_overrides(run_dir: Path, overrides) -> tuple:
    """The --set values the run was made with (from its summary.json), unless others are given."""
    if overrides:
        return tuple(overrides)
    try:
        return tuple(json.loads((run_dir / "summary.json").read_text()).get("overrides") or ())
    except (OSError, ValueError):
        return ()


def _variant(loaded, name: str | None):
    name = name or "nominal"
    if name not in loaded.variants:
        raise UserError(f"--variant: no variant named {name!r} (variants: {', '.join(loaded.variants)})")
    return loaded.variants[name]


def _reporter(quiet: bool = False):
    from ..core.progress import Reporter

    return Reporter(enabled=not quiet and sys.stderr.isatty())


@click.command()
@click.argument("spec", type=click.Path(dir_okay=False))
@click.option("--from", "start", required=True, metavar="NAME=VALUE,...", help="Start state, e.g. px=3,py=110,theta=-10.")
@click.option("--variant", default=None, help="Which variant's sensor and policy (default: nominal).")
@click.option("--out", type=click.Path(file_okay=False), help="Output folder (default: runs/NAME/simulate).")
@click.option("--json", "as_json", is_flag=True, help="Trajectory as JSON (not CSV); print the record as JSON.")
@click.option("--horizon", type=click.FloatRange(min=0, min_open=True), help="Seconds to simulate (default: the spec's).")
@click.option("--dt", type=click.FloatRange(min=0, min_open=True), default=0.1, show_default=True,
              help="Step: one camera frame per step, the control held in between.")
@click.option("--mask", "masks", multiple=True, metavar="X0,Y0,X1,Y1:COLOR",
              help="Paint this pixel rectangle in every image (COLOR: name, #RRGGBB, R/G/B or 'mean'). Repeatable.")
@click.option("--blend", "blends", multiple=True, metavar="X0,Y0,X1,Y1:VARIANT[:W]",
              help="Replace this rectangle by the same region of VARIANT's image at the same state, with weight W "
                   "(default 1 = fully replaced). Repeatable.")
@click.option("--run", "run", type=click.Path(file_okay=False), help="A verify run folder: also say whether the "
              "start state is in its tube.")
@click.option("--frames/--no-frames", default=True, show_default=True, help="Write every camera frame under frames/.")
@set_option
def simulate(spec, start, variant, out, as_json, horizon, dt, masks, blends, run, frames, overrides):
    """One closed-loop rollout with the real sensor and policy; the images seen along it."""
    import numpy as np

    from .main import parse_state
    from ..report import plots
    from ..analysis.perturb import Perturbation, parse_blend, parse_mask
    from ..analysis.trajectories import simulate as run_sim
    from ..analysis.trajectories import topdown_axes
    from ..report.write import _atomic_write

    loaded = _load(spec, overrides)
    v = _variant(loaded, variant)
    state = parse_state(start, v.system.states, "--from")
    mask_specs = [parse_mask(m) for m in masks]
    blend_specs = [parse_blend(b, loaded.variants) for b in blends]
    run_data = None
    if run:
        from ..analysis.data import from_h5

        datas = from_h5(Path(run), loaded)
        if v.name not in datas:
            raise UserError(f"--run {run}: holds no variant {v.name!r} (it has {', '.join(datas)})")
        run_data = datas[v.name]
    out_dir = Path(out) if out else Path("runs") / loaded.name / "simulate"
    out_dir.mkdir(parents=True, exist_ok=True)
    perturb = Perturbation(mask_specs, blend_specs, loaded, v) if (mask_specs or blend_specs) else None
    x0 = np.array([[state[n] for n in v.system.states]])
    t0 = time.perf_counter()
    try:
        (traj,) = run_sim(v, x0, horizon=horizon, dt=dt, modify=perturb, keep_all_frames=True)
    finally:
        if perturb is not None:
            perturb.close()
    wall = time.perf_counter() - t0
    names, controls = list(v.system.states), list(v.system.controls)
    if as_json:
        _atomic_write(out_dir / "trajectory.json", json.dumps(traj.to_json(points=True) | {"controls_names": controls}) + "\n")
        traj_file = "trajectory.json"
    else:
        lines = [",".join(["t"] + names + controls)]
        for k, t in enumerate(traj.times):
            lines.append(",".join(f"{x:.6g}" for x in [t, *traj.states[k], *traj.controls[k]]))
        _atomic_write(out_dir / "trajectory.csv", "\n".join(lines) + "\n")
        traj_file = "trajectory.csv"
    record = {"spec": loaded.name, "variant": v.name, "from": state, "horizon": horizon or v.spec.analysis.horizon,
              "dt": dt, "failed": traj.failed, "failure_time_s": traj.failure_time, "end_state": traj.end,
              "perturbations": perturb.describe() if perturb else [], "renders": traj.renders,
              "blend_renders": perturb.renders if perturb else 0,
              "wall_s": round(wall, 3), "trajectory": traj_file, "frames": [], "strip": None}
    if run_data is not None:
        idx = run_data.grid.nearest_index(state)
        record["in_tube"] = bool(run_data.tube[idx])
        record["tube_agrees"] = record["in_tube"] == traj.failed
    grid = v.grid
    label = v.name + (" (perturbed)" if perturb else "")
    td = topdown_axes(v, grid)
    from ..core.engine import level_functions

    target, obstacle = level_functions(v, grid)
    outcome = f"fails at t={traj.failure_time:.1f} s" if traj.failed else "stays safe"
    brat = v.spec.analysis.type == "brat"
    _atomic_write(out_dir / "topdown.png", plots.topdown(
        grid, td, [(label, traj, "#D55E00", "-")], f"{loaded.name} / {label}: {outcome}",
        obstacle if brat else target, target_label="obstacles" if brat else "failure set",
        goal=target if brat else None))
    if traj.frames:
        pick = np.linspace(0, len(traj.frames) - 1, min(8, len(traj.frames))).round().astype(int)
        strip = plots.image_strip([traj.frames[i] for i in sorted(set(pick.tolist()))],
                                  f"{label} camera from {start} ({outcome})")
        _atomic_write(out_dir / "strip.png", strip)
        record["strip"] = "strip.png"
        if frames:
            import matplotlib.pyplot as plt

            fdir = out_dir / "frames"
            fdir.mkdir(exist_ok=True)
            for old in fdir.glob("[0-9][0-9][0-9][0-9]_t*.png"):  # frames of an earlier, longer run
                old.unlink()
            for k, (t, img) in enumerate(traj.frames):
                plt.imsave(fdir / f"{k:04d}_t{t:06.2f}.png", img)
                record["frames"].append(f"frames/{k:04d}_t{t:06.2f}.png")
    record["topdown"] = "topdown.png"
    _atomic_write(out_dir / "record.json", json.dumps(record, indent=2) + "\n")
    if as_json:
        click.echo(json.dumps(record, indent=2))
    else:
        extra = f"; start state {'in' if record.get('in_tube') else 'outside'} the tube" if run_data is not None else ""
        click.echo(f"{label} from {start}: {outcome} ({traj.renders} renders, {wall:.1f} s){extra}; "
                   f"written to {out_dir}/ ({traj_file}, record.json, topdown.png"
                   + (", strip.png, frames/" if traj.frames else "") + ")")


@click.command()
@click.argument("run_a", type=click.Path(file_okay=False))
@click.argument("run_b", type=click.Path(file_okay=False))
@click.option("--out", type=click.Path(file_okay=False), help="Output folder (default: RUN_A/compare-NAME_B).")
@click.option("--variant-a", default=None, help="Variant of RUN_A (default: nominal).")
@click.option("--variant-b", default=None, help="Variant of RUN_B (default: nominal).")
@click.option("--slice", "slices", multiple=True, metavar="X,Y@NAME=V,...",
              help="A plane to draw, e.g. px,theta@py=110 (repeatable; default: 3 planes).")
def compare(run_a, run_b, out, variant_a, variant_b, slices):
    """Overlay and difference of two finished runs (their results.h5)."""
    from ..report.compare import compare_runs

    a, b = Path(run_a), Path(run_b)
    for r in (a, b):
        if not (r / "results.h5").exists():
            raise UserError(f"{r}: no results.h5 here; run `visreach verify SPEC --out {r}` first")
    out_dir = Path(out) if out else a / f"compare-{b.name}"
    compare_runs(a, b, out_dir, variant_a, variant_b, list(slices), log=click.echo)


@click.command()
@click.argument("spec", type=click.Path(dir_okay=False))
@click.option("--budget", type=click.IntRange(1, 10_000_000), required=True, help="Number of random rollouts.")
@click.option("--variant", default=None, help="Which variant (default: nominal).")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--out", type=click.Path(file_okay=False), help="Output folder (default: runs/NAME).")
@click.option("--run", "run", type=click.Path(file_okay=False),
              help="A verify run to compare with (default: --out when it holds results.h5).")
@click.option("--dt", type=click.FloatRange(min=0, min_open=True), default=0.1, show_default=True)
@click.option("--no-report", is_flag=True, help="Do not rebuild the run's report.html with the comparison.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
@set_option
def falsify(spec, budget, variant, seed, out, run, dt, no_report, quiet, overrides):
    """Random forward simulations with the real sensor and policy: the baseline to compare with."""
    from ..analysis.falsify import check_run, falsify as run_falsify, write_falsify

    loaded = _load(spec, overrides)
    out_dir = Path(out) if out else Path("runs") / loaded.name
    run_dir = check_run(Path(run)) if run else (out_dir if (out_dir / "results.h5").exists() else None)
    if run_dir is not None and not overrides:
        loaded = _load(spec, _run_overrides(run_dir, overrides))  # the run's own grid
    v = _variant(loaded, variant)
    result = run_falsify(loaded, v.name, budget, seed, dt, run=run_dir, reporter=_reporter(quiet), log=click.echo)
    path = write_falsify(result, out_dir)
    click.echo(f"falsify: written {path}")
    for key, hit in result["modes_found"].items():
        if hit["found"]:
            click.echo(f"  {key}: found after {hit['found_after_rollouts']} rollouts ({hit['found_after_renders']} renders)")
        else:
            click.echo(f"  {key}: not found ({hit['rollouts_started_inside']} rollouts started inside, "
                       f"{hit['cells']} cells)")
    if run_dir is not None and not no_report and run_dir.resolve() == out_dir.resolve():
        from ..report.write import write_report_from_run

        write_report_from_run(loaded, out_dir, log=click.echo)


@click.command()
@click.argument("spec", type=click.Path(dir_okay=False))
@click.option("--run", "run", type=click.Path(file_okay=False), help="The verify run folder (default: runs/NAME).")
@click.option("--no-simulate", is_flag=True, help="Skip trajectories and images (fast).")
@set_option
def report(spec, run, no_simulate, overrides):
    """(Re)build DIR/report.html and report.json from a finished run."""
    from ..report.write import write_report_from_run

    run_dir = Path(run) if run else Path("runs") / _load(spec, overrides).name
    if not (run_dir / "results.h5").exists():
        raise UserError(f"{run_dir}: no results.h5 here; run `visreach verify {spec} --out {run_dir}` first")
    loaded = _load(spec, _run_overrides(run_dir, overrides))
    write_report_from_run(loaded, run_dir, log=click.echo, simulate=not no_simulate)


def register(cli) -> None:
    for command in (simulate, compare, falsify, report):
        if command.name not in cli.commands:
            cli.add_command(command)

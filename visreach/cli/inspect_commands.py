"""Commands that look at one state with the real sensor: render (what it sees) and simulate (one
closed-loop rollout, with the images seen along it)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import click

from .options import (default_out, load, load_for_run, logger, out_option, parse_state, pick_variant, quiet_option,
                      renderer_note, set_option, spec_argument, state_option, variant_option)


@click.command()
@spec_argument
@state_option(help="The state, e.g. px=3,py=110,theta=-10 (the sensor's depends_on states).")
@variant_option("sensor")
@out_option("runs/NAME/render; the picture is DIR/VARIANT.png")
@set_option
@quiet_option
def render(spec, state, variant, out, overrides, quiet):
    """Write what the sensor observes at one state, to look before a long run."""
    import numpy as np

    loaded = load(spec, overrides)
    v = pick_variant(loaded, variant)
    names = v.system.depends_on
    at = parse_state(state, names, "--at")
    renderer_note(v, logger(quiet))
    sensor = v.sensor.create(v.system)
    try:
        obs = np.asarray(sensor.observe(np.array([[at[n] for n in names]])))[0]
    finally:
        sensor.close()
    if not (obs.ndim == 3 and obs.shape[-1] in (3, 4) or obs.ndim == 2):
        click.echo(f"the {v.sensor.name!r} sensor observes {obs.tolist()} at {state} (not an image)")
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out) if out else default_out(loaded, "render")
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{v.name}.png"
    plt.imsave(path, obs if obs.dtype == np.uint8 else np.clip(obs, 0, 1), cmap="gray" if obs.ndim == 2 else None)
    click.echo(f"wrote {path} ({obs.shape[1]}x{obs.shape[0]} image seen at {state})")


@click.command()
@spec_argument
@state_option(help="Start state, e.g. px=3,py=110,theta=-10.")
@variant_option()
@out_option("runs/NAME/simulate")
@click.option("--json", "as_json", is_flag=True, help="Trajectory as JSON (not CSV); print the record as JSON.")
@click.option("--horizon", type=click.FloatRange(min=0, min_open=True), help="Seconds to simulate (default: the spec's).")
@click.option("--dt", type=click.FloatRange(min=0, min_open=True), default=0.1, show_default=True,
              help="Step in seconds: one camera frame per step, the control held in between.")
@click.option("--mask", "masks", multiple=True, metavar="X0,Y0,X1,Y1:COLOR",
              help="Paint this pixel rectangle in every image (COLOR: name, #RRGGBB, R/G/B or 'mean'). Repeatable.")
@click.option("--blend", "blends", multiple=True, metavar="X0,Y0,X1,Y1:VARIANT[:W]",
              help="Replace this rectangle by the same region of VARIANT's image at the same state, with weight W "
                   "(default 1 = fully replaced). Repeatable.")
@click.option("--run", "run", type=click.Path(file_okay=False), metavar="DIR",
              help="A verify run folder: also say whether the start state is in its tube.")
@click.option("--frames/--no-frames", default=True, show_default=True, help="Write every camera frame under frames/.")
@set_option
@quiet_option
def simulate(spec, state, variant, out, as_json, horizon, dt, masks, blends, run, frames, overrides, quiet):
    """One closed-loop rollout with the real sensor and policy; the images seen along it."""
    import numpy as np

    from ..analysis.perturb import Perturbation, parse_blend, parse_mask
    from ..analysis.trajectories import simulate as run_sim
    from ..core.errors import UserError
    from ..core.files import atomic_write as _atomic_write

    from ..core.simulate import step_count

    # --run: the run's own settings, checked to be this spec's before anything is written
    loaded = load_for_run(spec, Path(run), overrides) if run else load(spec, overrides)
    v = pick_variant(loaded, variant)
    start = parse_state(state, v.system.states, "--at/--from")
    step_count(horizon or v.spec.analysis.horizon, dt, "--horizon/--dt" if horizon else "--dt")  # before any render
    mask_specs = [parse_mask(m) for m in masks]
    blend_specs = [parse_blend(b, loaded.variants) for b in blends]
    run_data = None
    if run:
        from ..analysis.data import from_h5

        datas = from_h5(Path(run), loaded)
        if v.name not in datas:
            raise UserError(f"--run {run}: holds no variant {v.name!r} (it has {', '.join(datas)})")
        run_data = datas[v.name]
    out_dir = Path(out) if out else default_out(loaded, "simulate")
    out_dir.mkdir(parents=True, exist_ok=True)
    perturb = Perturbation(mask_specs, blend_specs, loaded, v) if (mask_specs or blend_specs) else None
    x0 = np.array([[start[n] for n in v.system.states]])
    renderer_note(v, logger(quiet or as_json))
    t0 = time.perf_counter()
    try:
        (traj,) = run_sim(v, x0, horizon=horizon, dt=dt, modify=perturb, keep_all_frames=True)
    finally:
        if perturb is not None:
            perturb.close()
    wall = time.perf_counter() - t0
    traj_file = _write_trajectory(traj, v, out_dir, as_json, _atomic_write)
    record = {"spec": loaded.name, "variant": v.name, "from": start, "horizon": horizon or v.spec.analysis.horizon,
              "dt": dt, "failed": traj.failed, "failure_time_s": traj.failure_time, "end_state": traj.end,
              "perturbations": perturb.describe() if perturb else [], "renders": traj.renders,
              "blend_renders": perturb.renders if perturb else 0,
              "wall_s": round(wall, 3), "trajectory": traj_file, "frames": [], "strip": None}
    beyond = run_data.grid.outside(start) if run_data is not None else ()
    if run_data is not None:
        # Beyond the grid the nearest edge node's verdict is not the tube's: say so instead of guessing.
        record["in_tube"] = None if beyond else bool(run_data.tube[run_data.grid.nearest_index(start)])
        record["tube_agrees"] = None if beyond else record["in_tube"] == traj.failed
    label = v.name + (" (perturbed)" if perturb else "")
    outcome = _outcome(traj)
    _write_pictures(v, traj, label, outcome, state, out_dir, frames, record, _atomic_write)
    _atomic_write(out_dir / "record.json", json.dumps(record, indent=2) + "\n")
    if as_json:
        click.echo(json.dumps(record, indent=2))
    else:
        extra = "" if run_data is None else f"; start state {'in' if record['in_tube'] else 'outside'} the tube"
        if beyond:
            extra = "; start state beyond the run's grid (" + ", ".join(
                f"{a.name} in [{a.lo:g}, {a.hi:g}]" for a in beyond) + "), where its tube says nothing"
        click.echo(f"{label} from {state}: {outcome} ({traj.renders} renders, {wall:.1f} s){extra}; "
                   f"written to {out_dir}/ ({traj_file}, record.json, topdown.png"
                   + (", strip.png, frames/" if traj.frames else "") + ")")


def _outcome(traj) -> str:
    if not traj.failed:
        return "stays safe"
    if traj.failure_time is None:  # a brat rollout that never reached the goal
        return "fails (does not reach the goal)"
    if traj.failure_time == 0:
        return "fails at t=0: the start state is already in the failure set" + (f" ({traj.hit})" if traj.hit else "")
    return f"fails at t={traj.failure_time:.1f} s" + (f" ({traj.hit})" if traj.hit else "")


def _write_trajectory(traj, v, out_dir: Path, as_json: bool, write) -> str:
    names, controls = list(v.system.states), list(v.system.controls)
    if as_json:
        write(out_dir / "trajectory.json", json.dumps(traj.to_json(points=True) | {"controls_names": controls}) + "\n")
        return "trajectory.json"
    lines = [",".join(["t"] + names + controls)]
    for k, t in enumerate(traj.times):
        lines.append(",".join(f"{x:.6g}" for x in [t, *traj.states[k], *traj.controls[k]]))
    write(out_dir / "trajectory.csv", "\n".join(lines) + "\n")
    return "trajectory.csv"


def _write_pictures(v, traj, label, outcome, state, out_dir: Path, frames: bool, record: dict, write) -> None:
    import numpy as np

    from ..analysis.trajectories import topdown_axes
    from ..core.engine import level_functions
    from ..report import plots

    grid = v.grid
    target, obstacle = level_functions(v, grid)
    brat = v.spec.analysis.type == "brat"
    write(out_dir / "topdown.png", plots.topdown(
        grid, topdown_axes(v, grid), [(label, traj, "#D55E00", "-")], f"{v.spec.name} / {label}: {outcome}",
        obstacle if brat else target, target_label="obstacles" if brat else "failure set",
        goal=target if brat else None))
    record["topdown"] = "topdown.png"
    if not traj.frames:
        return
    pick = np.linspace(0, len(traj.frames) - 1, min(8, len(traj.frames))).round().astype(int)
    strip = plots.image_strip([traj.frames[i] for i in sorted(set(pick.tolist()))],
                              f"{label} camera from {state} ({outcome})")
    write(out_dir / "strip.png", strip)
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


COMMANDS = (render, simulate)

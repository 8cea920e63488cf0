"""`visreach explain`: which part of the image (and, where the sensor has scene parts, of the scene) causes
each failure mode, proved by a counterfactual rollout."""

from __future__ import annotations

import json
import time
from pathlib import Path

import click

from ..core.errors import UserError
from .options import (cluster_options, default_out, load, load_for_run, logger, quiet_option, rollout_executor,
                      set_option)


def _loaded(spec: str, run_dir: Path, overrides):
    return load_for_run(spec, run_dir, overrides)  # the run's own grid unless --set says otherwise; checked


def _mode_id(text: str | None) -> tuple[int | None, str | None]:
    """(mode number, sub-mode letter or None) from "2", "M2" or "M1a"."""
    if text is None:
        return None, None
    t = text.strip().removeprefix("M").removeprefix("m")
    letter = t[-1].lower() if t and t[-1].isalpha() else None
    t = t[:-1] if letter else t
    if not t.isdigit():
        raise UserError(f"--mode {text!r}: give a mode's number as the report lists it, e.g. 1, M1 or M1a")
    return int(t), letter


@click.command()
@click.argument("spec", type=click.Path(dir_okay=False))
@click.option("--run", "run", type=click.Path(file_okay=False), help="The verify run folder (default: runs/NAME).")
@click.option("--mode", "mode", default=None, metavar="ID", help="Only this mode (e.g. 2 or M2; default: every mode), "
              "or one sub-mode of a mode verify split by mechanism (e.g. M1a).")
@click.option("--variant", default=None, help="Only this variant's modes: its vision-induced ones, and those where it fails and a "
              "variant one sensor setting apart does not (default: every variant).")
@click.option("--fill", type=click.Choice(["background", "blur", "reference"]), default="background", show_default=True,
              help="What replaces occluded pixels: the median colour around them, a blur, or the reference "
                   "variant's image of the same state (needs an image sensor there).")
@click.option("--fill-from", "fill_from", default=None, metavar="VARIANT",
              help="With --fill reference: this variant's images (default: the reference's), e.g. the morning "
                   "images for the night variant.")
@click.option("--frames", type=click.IntRange(1, 16), default=3, show_default=True,
              help="Frames to map: those where the policy departs most from the reference controller.")
@click.option("--patch", type=click.IntRange(2, 4096), default=None, help="Occluding patch side in pixels "
              "(default: an eighth of the image's shorter side).")
@click.option("--max-renders", type=click.IntRange(1), default=3000, show_default=True, help="Render budget per mode.")
@click.option("--max-seconds", type=click.FloatRange(min=0, min_open=True), default=600.0, show_default=True,
              help="Time budget per mode.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the control box's position.")
@click.option("--parts/--no-parts", "parts", default=True, show_default=True,
              help="Also explain in scene parts where the sensor has them: attribution per part, rollouts with a "
                   "part removed from the scene against 5 control parts, what the failing loop sees against its "
                   "succeeding neighbours.")
@click.option("--hypotheses", "hypotheses", is_flag=True,
              help="Test only the spec's report.hypotheses (stored answers made from the same run and entry are reused).")
@click.option("--report/--no-report", "rebuild", default=True, show_default=True,
              help="Rebuild the run's report.html with the verdicts.")
@cluster_options("the explanations (a mode a task) and the hypotheses (one a task)")
@set_option
@quiet_option
def explain(spec, run, mode, variant, fill, fill_from, frames, patch, max_renders, max_seconds, seed, parts, hypotheses,
            rebuild, executor, address, gpus_per_worker, workers, overrides, quiet):
    """Why each failure mode fails: occlusion, scene parts, training coverage and conditions, each proved or
    refuted by re-simulation where it can be; the verdict chosen first."""
    from ..analysis.data import from_h5, reference_of
    from ..analysis.confirm import TRIES, candidates
    from ..analysis.explanation import Options, explain_mode
    from ..analysis.failures import failure_sets, find_modes
    from ..analysis.trajectories import open_loop
    from ..analysis.verify_explain import stored_split

    log = logger(quiet)
    run_dir = Path(run) if run else default_out(load(spec, overrides))
    if not (run_dir / "results.h5").exists():
        raise UserError(f"--run {run_dir}: no results.h5 here; run `visreach verify {spec} --out {run_dir}` first")
    loaded = _loaded(spec, run_dir, overrides)
    for option, name in (("--variant", variant), ("--fill-from", fill_from)):
        if name is not None and name not in loaded.variants:
            raise UserError(f"{option}: no variant named {name!r} (variants: {', '.join(loaded.variants)})")
    if fill_from is not None and fill != "reference":
        raise UserError("--fill-from: only with --fill reference")
    wanted, letter = _mode_id(mode)
    where = rollout_executor(executor, address, workers, gpus_per_worker, log)
    datas = from_h5(run_dir, loaded)
    if hypotheses:
        _hypotheses(loaded, datas, run_dir, log, rebuild, where)
        return
    sets, notes = failure_sets(datas, reference_of(loaded))
    from ..analysis.conditions import one_apart

    # vision-induced sets, and the sets where two variants that differ by one condition differ (night-only)
    sets = [fs for fs in sets if (fs.kind == "vision" or one_apart(fs, datas))
            and (variant is None or fs.actual == variant)]
    if not sets:
        raise UserError(" ".join(notes) or f"{run_dir}: no vision-induced failures of {variant or 'any variant'} "
                        "to explain")
    todo = []
    folder = run_dir / "explain"
    for fs in sets:
        find_modes(fs)
        for m in fs.modes:
            if wanted is not None and m.id != wanted:
                continue
            split = stored_split(folder, fs, m)  # verify split it by mechanism: each sub-mode on its own
            if split is not None and split.split:
                subs = [(fs, s.as_mode(m), [dict(s.start)] + [dict(x) for x in s.starts if x != s.start])
                        for s in split.submodes if s.confirmed]
                todo += [t for t in subs if letter is None or t[1].extra.get("submode") == letter]
            elif letter is None:
                todo.append((fs, m, candidates(fs, m, TRIES, seed)))  # the report's confirmation rule
    if not todo:
        have = ", ".join(f"{fs.actual} M{m.id}" for fs in sets for m in fs.modes) or "none"
        raise UserError(f"--mode {mode}: no such mode (modes: {have})")
    options = Options(frames=frames, patch=patch, fill=fill, fill_from=fill_from, max_renders=max_renders,
                      max_seconds=max_seconds, seed=seed, parts=parts)
    fill_variant = loaded.variants[fill_from] if fill_from else None
    log(f"explain: {len(todo)} mode(s); budget per mode {max_renders} renders and {max_seconds:g} s; "
        f"fill {fill}{' from ' + fill_from if fill_from else ''}, {frames} frame(s), seed {seed}")
    loops: dict = {}
    results = []
    started = time.perf_counter()
    try:
        if where is not None:  # a mode a task on the cluster's workers, each stored here as it comes back
            from ..analysis.explain_tasks import ExplainOn

            for j in ExplainOn(where, datas, loaded, folder, log).modes(todo, options, fill_variant):
                results.append(_with_figures(folder, j))
            todo = []
        for fs, m, starts in todo:
            for name in (fs.actual, fs.reference):
                if name not in loops:
                    loops[name] = open_loop(datas[name].variant)
            j = explain_mode(fs, m, datas, folder, options, log=log, loops=loops, starts=starts,
                             fill_variant=fill_variant)
            results.append(_with_figures(folder, j))
    except KeyboardInterrupt:
        click.echo(f"\ninterrupted: the {len(results)} finished explanation(s) are kept in {folder}", err=True)
        raise
    finally:
        for loop, _ in loops.values():
            loop.close()
    click.echo(f"explain: done in {time.perf_counter() - started:.1f} s; written to {folder}/")
    for j in results:
        verdict = j.get("chosen") or "; ".join(j.get("verdicts") or []) or j.get("verdict") or j.get("status")
        spent = "reused" if j.get("reused") else f"{j['renders']} renders, {j['seconds']:.1f} s"
        against = "" if j["set"].startswith("vision:") else f" (against {j['reference']})"
        click.echo(f"  {j['variant']} M{j['mode']}{j.get('submode') or ''}{against}: {verdict} ({spent})")
        for k in j.get("kinds", []):
            click.echo(f"      {k['kind']}: {k['verdict'] or 'no verdict (' + '; '.join(k.get('notes') or []) + ')'}")
        for line in j.get("evidence", []):
            click.echo(f"      - {line}")
    if rebuild:
        from ..report.write import write_report_from_run

        write_report_from_run(loaded, run_dir, log=log, executor=where)


def _with_figures(folder: Path, j: dict) -> dict:
    """The explanation with its figures drawn (and named in its stored JSON) unless they are there."""
    from ..report.attribution import write_figures

    drawn = j.get("figures") or {}
    if not j.get("reused") or not all((folder / f).exists() for f in drawn.values()) or not drawn:
        j["figures"] = write_figures(folder, j)
        stored = {k: v for k, v in j.items() if k != "reused"}
        (folder / f"{j['tag']}.json").write_text(json.dumps(stored, indent=2) + "\n")
    return j


def _hypotheses(loaded, datas, run_dir: Path, log, rebuild: bool, executor=None) -> None:
    from ..analysis.hypotheses import entries, run_hypotheses

    if not entries(loaded):
        raise UserError("--hypotheses: the spec has no report.hypotheses (docs/spec.md#hypotheses)")
    started = time.perf_counter()
    answers = run_hypotheses(loaded, datas, run_dir, log=log, executor=executor)
    click.echo(f"explain: {len(answers)} hypotheses in {time.perf_counter() - started:.1f} s; answers in "
               f"{run_dir / 'hypotheses'}/")
    for j in answers:
        spent = "stored answer reused" if j.get("reused") else f"{j.get('renders', 0)} renders"
        click.echo(f"  {j['name']}: {j['verdict'] or j.get('skipped')}" + (f" ({spent})" if j["verdict"] else ""))
        if j["verdict"]:
            click.echo(f"      {j['says']}")
    if rebuild:
        from ..report.write import write_report_from_run

        write_report_from_run(loaded, run_dir, log=log, executor=executor)


COMMANDS = (explain,)

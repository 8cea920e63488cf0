"""Commands that turn a run's failures into a fix: dataset, train-monitor, retrain."""

from __future__ import annotations

import json
import time
from pathlib import Path

import click

from ..core.errors import UserError
from .options import load as _load
from .options import load_for_run as _load_for_run
from .options import reporter as _reporter
from .options import set_option


@click.command()
@click.argument("spec", type=click.Path(dir_okay=False))
@click.option("--run", "run", required=True, type=click.Path(file_okay=False), help="The finished verify run folder.")
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="The data set file to write (.h5).")
@click.option("--variant", "variants", multiple=True, help="Variant(s) whose tube labels the data (default: nominal).")
@click.option("--samples", type=click.IntRange(2, 10_000_000), default=2000, show_default=True,
              help="Records per variant.")
@click.option("--sampling", type=click.Choice(["balanced", "stratified"]), default="balanced", show_default=True,
              help="balanced: half failing, half safe; stratified: in the proportion the grid holds them.")
@click.option("--exclude-band", type=click.IntRange(0, 100), default=1, show_default=True,
              help="Leave out states within this many cells of the tube's boundary.")
@click.option("--held-out", type=click.FloatRange(0, 1, max_open=True), default=0.2, show_default=True,
              help="Fraction of records kept apart for measuring (never trained on).")
@click.option("--seed", type=click.IntRange(0), default=0, show_default=True, help="Seed of the state selection.")
@click.option("--avoid", type=click.Path(dir_okay=False), default=None,
              help="A spec that will verify what is trained on this data: its variants' sample-grid poses are left out.")
@click.option("--avoid-set", "avoid_overrides", multiple=True, metavar="KEY=VALUE",
              help="--set values for the --avoid spec (default: those the run was made with).")
@click.option("--focus", default="", metavar="VARIANT",
              help="No failing record where this variant (the ideal reference) fails too: only the vision-induced "
                   "failures, which a better estimate can fix.")
@click.option("--quiet", is_flag=True, help="No progress lines.")
@set_option
def dataset(spec, run, out, variants, samples, sampling, exclude_band, held_out, seed, avoid, avoid_overrides, focus,
            quiet, overrides):
    """Export BRT-labelled observations of a finished run, to train a monitor or retrain the network."""
    from ..mitigation.dataset import Options, export
    from .options import run_overrides

    run_dir = Path(run)
    loaded = _load_for_run(spec, run_dir, overrides)  # refuses a run of another spec, before writing
    avoided = _load(avoid, avoid_overrides or run_overrides(run_dir, overrides)) if avoid else None
    options = Options(variants=tuple(variants) or ("nominal",), samples=samples, sampling=sampling,
                      exclude_band=exclude_band, held_out=held_out, seed=seed,
                      avoid=f"{avoid} {' '.join(avoid_overrides)}".strip() if avoid else "", focus=focus)
    t0 = time.perf_counter()
    result = export(loaded, run_dir, Path(out), options, log=click.echo, reporter=_reporter(quiet), avoid=avoided)
    click.echo(f"dataset: {result['records']} records ({result['fails']} failing, {result['safe']} safe; "
               f"{result['held_out']} held out) in {time.perf_counter() - t0:.1f} s -> {out}")


@click.command("train-monitor")
@click.argument("data", type=click.Path(dir_okay=False))
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="The monitor file to write (.pt).")
@click.option("--epochs", type=click.IntRange(1, 10_000), default=60, show_default=True, help="Passes over the data.")
@click.option("--threshold", type=click.FloatRange(0, 1), default=0.5, show_default=True,
              help="Failure probability at which the precision and recall are measured.")
@click.option("--seed", type=click.IntRange(0), default=0, show_default=True, help="Seed of initialisation and order.")
@click.option("--max-false-fire", type=click.FloatRange(0, 1), default=0.02, show_default=True,
              help="False-fire budget on held-out safe states for the recommended threshold.")
@click.option("--verify", "verify_spec", type=click.Path(dir_okay=False), default=None,
              help="The spec the monitor will be verified with: training on its sample-grid poses is refused.")
@click.option("--allow-leakage", is_flag=True, help="Train even where --verify finds shared poses (recorded).")
@click.option("--quiet", is_flag=True, help="No progress lines.")
@set_option
def train_monitor(data, out, epochs, threshold, seed, max_false_fire, verify_spec, allow_leakage, quiet, overrides):
    """Train the runtime monitor's failure classifier on a data set from `visreach dataset`."""
    from ..mitigation.monitor_training import train

    log = (lambda m: None) if quiet else (lambda m: click.echo(m, err=True))
    leak = _leakage(Path(data), verify_spec, overrides, allow_leakage, "the monitor's train split")
    record = train(Path(data), Path(out), epochs=epochs, seed=seed, threshold=threshold,
                   max_false_fire=max_false_fire, log=log, leakage=leak)
    Path(out).with_suffix(".json").write_text(json.dumps(record, indent=2) + "\n")
    click.echo(f"train-monitor: {_describe(record['leakage'])}")
    h = record["held_out"]
    click.echo(f"train-monitor: held-out precision {h['precision']:.3f}, recall {h['recall']:.3f}, fires on "
               f"{h['fires_on_safe']:.1%} of safe states ({record['held_out_records']} records) in "
               f"{record['seconds']} s -> {out} (record {Path(out).with_suffix('.json')})")
    if "sweep" in record:
        click.echo("train-monitor: held-out trade-off (threshold: failures caught / false fires on safe states): "
                   + ", ".join(f"{r['threshold']:g}: {r['recall']:.0%}/{r['fires_on_safe']:.1%}" for r in record["sweep"]))
        best = record["recommended_threshold"]
        click.echo(f"train-monitor: recommended threshold {best:g} (the lowest with at most {max_false_fire:.1%} "
                   "false fires on held-out safe states; set it as policy.config.threshold)" if best is not None else
                   f"train-monitor: no threshold keeps false fires at or under {max_false_fire:.1%} on held-out safe states")


@click.command()
@click.argument("spec", type=click.Path(dir_okay=False))
@click.option("--data", required=True, type=click.Path(dir_okay=False), help="A data set from `visreach dataset`.")
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="The weights file to write (.pt).")
@click.option("--variant", default="nominal", show_default=True, help="The variant whose policy is retrained.")
@click.option("--original", type=click.Path(dir_okay=False), default=None,
              help="The original training cache (npz with states and features) to mix in.")
@click.option("--epochs", type=click.IntRange(1, 10_000), default=40, show_default=True, help="Passes over the data.")
@click.option("--repeat", type=click.IntRange(1, 100), default=4, show_default=True,
              help="How many times each failing record counts against one safe or original record.")
@click.option("--seed", type=click.IntRange(0), default=0, show_default=True, help="Seed of the batch order.")
@click.option("--safe-labels", type=click.Choice(["truth", "original"]), default="truth", show_default=True,
              help="Label the safe records with their true states, or with the original network's own estimates "
                   "(so that where the loop was safe the network stays as it was).")
@click.option("--verify", "verify_spec", type=click.Path(dir_okay=False), default=None,
              help="The spec the retrained network will be verified with: training on its sample-grid poses is refused.")
@click.option("--verify-set", "verify_overrides", multiple=True, metavar="KEY=VALUE",
              help="--set values for the --verify spec (default: this command's --set values).")
@click.option("--allow-leakage", is_flag=True, help="Train even where --verify finds shared poses (recorded).")
@click.option("--quiet", is_flag=True, help="No progress lines.")
@set_option
def retrain(spec, data, out, variant, original, epochs, repeat, seed, safe_labels, verify_spec, verify_overrides,
            allow_leakage, quiet, overrides):
    """Fine-tune the policy's network on the failures of a data set, labelled with their true states."""
    from ..mitigation.retrain import retrain as run_retrain

    loaded = _load(spec, overrides)
    if variant not in loaded.variants:
        raise UserError(f"--variant: no variant named {variant!r} (variants: {', '.join(loaded.variants)})")
    log = (lambda m: None) if quiet else (lambda m: click.echo(m, err=True))
    leak = _leakage(Path(data), verify_spec, verify_overrides or overrides, allow_leakage,
                    "the retraining's train split")
    record = run_retrain(loaded.variants[variant], Path(data), Path(out), Path(original) if original else None,
                         epochs=epochs, repeat=repeat, seed=seed, log=log, leakage=leak, safe_labels=safe_labels)
    click.echo(f"retrain: {_describe(record['leakage'])}")
    h = record["held_out"]
    held = (f"; on {h['failing_records']} held-out failing records {h['rmse_on_failing_before']} -> "
            f"{h['rmse_on_failing_after']}" if "rmse_on_failing_before" in h else "; no held-out failing records")
    click.echo(f"retrain: RMSE on the failing train records {record['rmse_on_failing_before']} -> "
               f"{record['rmse_on_failing_after']}{held} in {record['seconds']} s -> {out} "
               f"(record {Path(out).with_suffix('.json')})")


def _leakage(data: Path, verify_spec, overrides, allow: bool, what: str) -> dict:
    """The leakage report of a data set's train split against the spec it will be verified with;
    refused (UserError) where they share poses, unless allowed. Checked before any training."""
    from ..mitigation import dataset as ds
    from ..mitigation import leakage

    if not verify_spec:
        return {"checked": False, "why": "no --verify spec given"}
    states, names = ds.read_states(data, split=0)
    report = leakage.check(states, names, _load(verify_spec, overrides), what)
    leakage.refuse(report, allow)
    return report


def _describe(report: dict) -> str:
    from ..mitigation.leakage import describe

    return describe(report)


COMMANDS = (dataset, train_monitor, retrain)

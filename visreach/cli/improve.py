"""`visreach improve`: dataset -> retrain and/or monitor -> re-verify, round after round (mitigation.improve)."""

from __future__ import annotations

import sys
import time
from functools import partial
from pathlib import Path

import click

from .options import load_for_run, logger, quiet_option, reporter, set_option, spec_argument

_EPS = click.FloatRange(min=0, max=1, min_open=True, max_open=True)


@click.command()
@spec_argument
@click.option("--run", "run", required=True, type=click.Path(file_okay=False), metavar="DIR",
              help="The finished verify run the loop starts from (round 0).")
@click.option("--rounds", type=int, default=1, show_default=True, help="Rounds to have finished (at least 1).")
@click.option("--out", type=click.Path(file_okay=False), metavar="DIR", help="Where the rounds go (default: RUN/improve).")
@click.option("--variant", default="nominal", show_default=True, metavar="NAME",
              help="The variant whose network (or monitor) is improved.")
@click.option("--mode", type=click.Choice(["retrain", "monitor", "both"]), default="retrain", show_default=True,
              help="Retrain the network, retrain a monitored policy's monitor, or both.")
@click.option("--labels", default="", metavar="NAME",
              help="--mode monitor/both: the variant with the watched policy alone, whose tube labels the data "
                   "(default: the variant running the watched policy alone, with the same sensor and grids).")
@click.option("--samples", type=click.IntRange(2, 10_000_000), default=2000, show_default=True,
              help="Data set records per round.")
@click.option("--sampling", type=click.Choice(["balanced", "stratified"]), default="balanced", show_default=True,
              help="As `visreach dataset --sampling`.")
@click.option("--exclude-band", type=click.IntRange(0, 100), default=1, show_default=True,
              help="Leave out states within this many cells of the tube's boundary.")
@click.option("--held-out", type=click.FloatRange(0, 1, max_open=True), default=0.2, show_default=True,
              help="Fraction of each round's records kept apart for measuring.")
@click.option("--epochs", type=click.IntRange(1, 10_000), default=40, show_default=True, help="Passes over the data.")
@click.option("--repeat", type=click.IntRange(1, 100), default=4, show_default=True,
              help="How many times each failing record counts (as `visreach retrain --repeat`).")
@click.option("--original", type=click.Path(dir_okay=False), default=None,
              help="The network's original training cache to mix in (as `visreach retrain --original`).")
@click.option("--safe-labels", type=click.Choice(["truth", "original"]), default="truth", show_default=True,
              help="As `visreach retrain --safe-labels`.")
@click.option("--focus", "focus", is_flag=True,
              help="Failing records only where the reference loop does not fail too (as `visreach dataset --focus`).")
@click.option("--aggregate", "aggregate", is_flag=True,
              help="Retrain on every round's data set so far (DAgger), not the round's alone.")
@click.option("--regressions", "regressions", is_flag=True,
              help="Each round's failing records start with the last round's new failures (failing where round 0 "
                   "did not) and the states beside them.")
@click.option("--until-clean", "until_clean", is_flag=True,
              help="Stop after the first round with no newly failing cell.")
@click.option("--max-false-fire", type=click.FloatRange(0, 1), default=0.02, show_default=True,
              help="Monitor: its threshold is the lowest with at most this false-fire rate on held-out safe states.")
@click.option("--seed", type=click.IntRange(0), default=0, show_default=True,
              help="Seed of the data selection and the training (round K uses SEED + K).")
@click.option("--workers", type=click.IntRange(1, 256), help="Sampling (and certify) worker processes.")
@click.option("--report", "write_report", is_flag=True, help="Write each round's report.html (slower).")
@click.option("--certify", "then_certify", is_flag=True, help="Certify each round's tube (as `visreach certify`).")
@click.option("--epsilon", type=_EPS, default=0.01, show_default=True, help="--certify: the failure probability bounded.")
@click.option("--confidence", type=_EPS, default=0.999, show_default=True, help="--certify: confidence 1 - beta.")
@click.option("--tube-samples", type=click.IntRange(0, 1_000_000), default=200, show_default=True,
              help="--certify: rollouts from the tube.")
@click.option("--band-samples", type=click.IntRange(0, 1_000_000), default=200, show_default=True,
              help="--certify: rollouts from the band at the tube's boundary.")
@set_option
@quiet_option
def improve(spec, run, rounds, out, variant, mode, labels, samples, sampling, exclude_band, held_out, epochs, repeat,
            original, safe_labels, focus, aggregate, regressions, until_clean, max_false_fire, seed, workers, write_report, then_certify, epsilon, confidence,
            tube_samples, band_samples, overrides, quiet):
    """Round after round: a data set from the run's tube, retraining (and/or a monitor), the round's spec
    re-verified on the run's grid, and what changed against round 0 (OUT/improve.json)."""
    from ..core.errors import UserError
    from ..core.lock import RunLock
    from ..core.signals import sigterm_as_interrupt
    from .. import api
    from ..mitigation.improve import Options, check, improve as run_improve, table

    if rounds < 1:  # before the run is read
        raise UserError(f"--rounds: at least 1 (got {rounds})")
    run_dir = Path(run)
    loaded = load_for_run(spec, run_dir, overrides)  # refuses a run of another spec, before anything runs
    out_dir = Path(out) if out else run_dir / "improve"
    options = Options(variant=variant, mode=mode, labels=labels, samples=samples, sampling=sampling,
                      exclude_band=exclude_band, held_out=held_out, epochs=epochs, repeat=repeat,
                      original=str(Path(original).resolve()) if original else "", safe_labels=safe_labels,
                      focus=focus, aggregate=aggregate, regressions=regressions, max_false_fire=max_false_fire,
                      seed=seed)
    certify = None
    if then_certify:
        from ..analysis.certify import Options as CertifyOptions

        certify = CertifyOptions(epsilon=epsilon, confidence=confidence, seed=seed, tube_samples=tube_samples,
                                 band_samples=band_samples)
    checked = check(loaded, run_dir, rounds, options)  # refused before the lock makes the folder
    started = time.perf_counter()
    with RunLock(out_dir), sigterm_as_interrupt():
        try:
            summary = run_improve(loaded, run_dir, out_dir, rounds, options, certify=certify, workers=workers,
                                  verify=partial(api.verify, report=write_report), log=logger(quiet),
                                  reporter=reporter(quiet), checked=checked, until_clean=until_clean)
        except KeyboardInterrupt as exc:
            click.echo(f"\ninterrupted: finished rounds are kept in {out_dir} (and a round's finished steps); "
                       "run the same command again to resume", err=True)
            sys.exit(getattr(exc, "exit_code", 130))
    for line in table(summary["rounds"]):
        click.echo(line)
    click.echo(f"improve: {rounds} round(s) in {time.perf_counter() - started:.1f} s -> {out_dir}/improve.json "
               f"(figure improve.png; each round's spec, network and run in round-K/)")


COMMANDS = (improve,)

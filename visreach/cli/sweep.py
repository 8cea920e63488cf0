"""`visreach sweep-monitor`: a monitored variant's threshold measured in the closed loop, from a
finished run's fields, without new renders (mitigation.threshold_sweep)."""

from __future__ import annotations

from pathlib import Path

import click

from ..core.errors import UserError
from .options import load_for_run, logger, quiet_option, set_option


def _thresholds(text: str | None) -> list[float] | None:
    if text is None:
        return None
    try:
        return [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise UserError(f"--thresholds: {text!r} is not a comma-separated list of numbers, e.g. 0.99,0.995,0.999") from None


@click.command("sweep-monitor")
@click.argument("spec", type=click.Path(dir_okay=False))
@click.option("--run", "run", required=True, type=click.Path(file_okay=False),
              help="The finished verify run folder (uniform sampling), with its fields/.")
@click.option("--variant", default="nominal", show_default=True, help="The monitored variant whose threshold is swept.")
@click.option("--thresholds", default=None, metavar="T1,T2,...",
              help="Thresholds at or above the run's own (default: the run's and a ladder towards 1).")
@click.option("--max-false-fire", type=click.FloatRange(0, 1), default=0.02, show_default=True,
              help="False-fire budget on unmonitored-safe states for the recommended threshold.")
@quiet_option
@set_option
def sweep_monitor(spec, run, variant, thresholds, max_false_fire, quiet, overrides):
    """Tube, vision-induced cells removed and false fires per monitor threshold, from a finished run."""
    from ..mitigation.threshold_sweep import sweep
    from ..report.files import atomic_write
    from ..report.sections.monitor_sweep import curve_png, record_path

    run_dir = Path(run)
    loaded = load_for_run(spec, run_dir, overrides)
    out = record_path(run_dir, variant)
    result = sweep(loaded, run_dir, variant, _thresholds(thresholds), log=logger(quiet), out=out,
                   max_false_fire=max_false_fire)
    figure = out.with_suffix(".png")
    if result.reference is not None:
        atomic_write(figure, curve_png(result.record))
    click.echo(f"sweep-monitor: {len(result.points)} thresholds of {variant} (inner policy alone: {result.inner}; "
               f"reference: {result.reference or 'none'}) -> {out}" + (f", {figure}" if result.reference else ""))
    for p in result.record["points"]:
        ff = p["false_fires"]["all"]
        click.echo(f"  {p['threshold']:g}: tube {p['tube_volume_fraction']:.2%}"
                   + ("" if p.get("vision_removed") is None else f", removed {p['vision_removed_share']:.1%}")
                   + f", newly failing {p['newly_failing']} ({p['newly_failing_far']} far)"
                   + ("" if ff is None else f", false fires {ff:.2%}")
                   + f", horizon {p['horizon_check'].get('status', '?')}"
                   + (f", reproduces the run's tube: {p['reproduces_run_tube']}" if "reproduces_run_tube" in p else ""))
    best = result.record["recommended"]
    if result.reference is not None:
        click.echo(f"sweep-monitor: most vision-induced cells removed with at most {max_false_fire:.1%} false fires and "
                   "no newly failing cell > 1 cell from the boundary: "
                   + "; ".join(f"{k}: {'none' if t is None else f'{t:g}'}" for k, t in best.items() if k != "max_false_fire")
                   + f" (the run's threshold: {result.run_threshold:g})")


COMMANDS = (sweep_monitor,)

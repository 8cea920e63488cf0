"""The `visreach` command line."""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import click

from .. import __version__
from ..core.errors import UserError


def parse_state(text: str, names: tuple[str, ...], option: str = "--at") -> dict[str, float]:
    """'px=3,py=110,theta=-10' -> {'px': 3.0, ...}; every name in `names` must be given."""
    values: dict[str, float] = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        key, sep, value = part.partition("=")
        if not sep:
            raise UserError(f"{option} {text!r}: write NAME=VALUE pairs separated by commas, e.g. {names[0]}=1.5")
        key = key.strip()
        if key not in names:
            raise UserError(f"{option}: {key!r} is not one of {', '.join(names)}")
        try:
            values[key] = float(value)
        except ValueError:
            raise UserError(f"{option}: {key}={value!r} is not a number") from None
    missing = [n for n in names if n not in values]
    if missing:
        raise UserError(f"{option}: give a value for {', '.join(missing)} (e.g. {','.join(f'{n}=0' for n in names)})")
    return values


def _load(spec: str, overrides: tuple[str, ...]):
    from ..core.loader import load_spec

    return load_spec(Path(spec), overrides)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="visreach")
def cli() -> None:
    """Find the closed-loop failures of vision-based controllers with Hamilton-Jacobi reachability."""


set_option = click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
                          help="Override a spec value, e.g. --set system.states.px.points=21 (repeatable).")


@cli.command()
@click.argument("spec", type=click.Path(dir_okay=False))
@click.option("--out", type=click.Path(file_okay=False), help="Output folder (default: runs/NAME).")
@set_option
@click.option("--workers", type=click.IntRange(1, 256), help="Sampling worker processes (default: one per core).")
@click.option("--variant", "variants", multiple=True, help="Solve only these variants (repeatable).")
@click.option("--quiet", is_flag=True, help="No progress bars.")
@click.option("--executor", type=click.Choice(["local", "ray"]), default="local", show_default=True,
              help="Where sampling runs: a process pool here, or a Ray cluster.")
@click.option("--address", default=None, help="Ray cluster address (default: start a local Ray).")
@click.option("--gpus-per-worker", type=click.FloatRange(0), default=0.0, help="GPUs each Ray worker asks for.")
def verify(spec, out, overrides, workers, variants, quiet, executor, address, gpus_per_worker):
    """Sample the closed-loop field, solve the reachability problem and write the results."""
    from ..api import verify as run_verify
    from ..core.lock import RunLock
    from ..core.progress import Reporter
    from ..core.sampling import LocalExecutor, RayExecutor
    from ..core.signals import sigterm_as_interrupt

    loaded = _load(spec, overrides)
    unknown = [v for v in variants if v not in loaded.variants]
    if unknown:
        raise UserError(f"--variant: no variant named {', '.join(unknown)} (variants: {', '.join(loaded.variants)})")
    out_dir = Path(out) if out else Path("runs") / loaded.name
    reporter = Reporter(enabled=not quiet and sys.stderr.isatty())
    started = time.perf_counter()
    where = RayExecutor(workers, address, gpus_per_worker) if executor == "ray" else LocalExecutor(workers)
    with RunLock(out_dir), sigterm_as_interrupt():
        try:
            run_verify(loaded, out_dir, workers, list(variants) or None, reporter, log=click.echo, executor=where)
        except KeyboardInterrupt as exc:
            click.echo(f"\ninterrupted: finished batches are kept in {out_dir / 'fields'}; "
                       "run the same command again to resume", err=True)
            sys.exit(getattr(exc, "exit_code", 130))
    click.echo(f"done in {time.perf_counter() - started:.1f} s: results in {out_dir}/ "
               "(results.h5, summary.json, slices/)")


@cli.command()
@click.argument("spec", type=click.Path(dir_okay=False))
@set_option
def validate(spec, overrides):
    """Check a spec without running it."""
    loaded = _load(spec, overrides)
    base = loaded.base
    shape = " x ".join(map(str, base.grid.shape))
    click.echo(f"{spec}: valid. {loaded.name}: {base.spec.analysis.type} on a {shape} grid over "
               f"({', '.join(base.grid.names)}), horizon {base.spec.analysis.horizon:g}; "
               f"variants: {', '.join(loaded.variants)}")


@cli.command()
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output.")
def plugins(as_json):
    """List every registered plugin: kind, name, where it comes from, version."""
    from ..core.registry import SINGULAR, get_registry

    registry = get_registry()
    rows = [{"kind": SINGULAR[r.kind], "name": r.name, "source": r.source, "version": r.listed_version, "class": r.qualname}
            for r in registry]
    if as_json:
        click.echo(json.dumps({"plugins": rows, "broken": registry.broken}, indent=2))
        return
    from rich.console import Console
    from rich.table import Table

    table = Table("kind", "name", "source", "version")
    for row in rows:
        table.add_row(*(row[k] for k in ("kind", "name", "source", "version")))
    console = Console()
    console.print(table)
    for line in registry.broken:
        console.print(f"[yellow]warning:[/yellow] {line}")


@cli.command()
@click.option("--out", type=click.Path(dir_okay=False), help="Write to this file instead of standard output.")
def schema(out):
    """Print the JSON Schema of the spec, plugin configs included (for YAML editors)."""
    from ..core.schema import spec_schema

    text = json.dumps(spec_schema(), indent=2)
    if out:
        Path(out).write_text(text + "\n")
    else:
        click.echo(text)


@cli.command()
@click.argument("spec", type=click.Path(dir_okay=False))
@click.option("--at", "at", required=True, metavar="NAME=VALUE,...", help="The state, e.g. px=3,py=110,theta=-10.")
@click.option("--variant", default=None, help="Which variant's sensor (default: the spec's own).")
@click.option("--out", type=click.Path(dir_okay=False), help="Image file to write (default: render.png).")
@set_option
def render(spec, at, variant, out, overrides):
    """Write what the sensor observes at one state, to look before a long run."""
    import numpy as np

    loaded = _load(spec, overrides)
    v = loaded.variants.get(variant or "nominal")
    if v is None:
        raise UserError(f"--variant: no variant named {variant!r} (variants: {', '.join(loaded.variants)})")
    names = v.system.depends_on
    state = parse_state(at, names)
    sensor = v.sensor.create(v.system)
    try:
        obs = np.asarray(sensor.observe(np.array([[state[n] for n in names]])))[0]
    finally:
        sensor.close()
    path = Path(out or "render.png")
    if obs.ndim == 3 and obs.shape[-1] in (3, 4) or obs.ndim == 2:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        plt.imsave(path, obs if obs.dtype == np.uint8 else np.clip(obs, 0, 1), cmap="gray" if obs.ndim == 2 else None)
        click.echo(f"wrote {path} ({obs.shape[1]}x{obs.shape[0]} image seen at {at})")
    else:
        click.echo(f"the {v.sensor.name!r} sensor observes {obs.tolist()} at {at} (not an image)")


def _attach_commands() -> None:
    """Commands that live beside the modules they drive register themselves on the group."""
    import importlib

    for module in COMMAND_MODULES:
        try:
            importlib.import_module(module).register(cli)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise


COMMAND_MODULES = ("visreach.cli.analysis_commands", "visreach.cli.explain", "visreach.cli.mitigation")


def main(argv: list[str] | None = None) -> None:
    # Idle OpenMP threads that spin steal the cores that render workers are pinned to; this must be
    # set before numba or torch loads OpenMP.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    _attach_commands()
    debug = os.environ.get("VISREACH_DEBUG", "") not in ("", "0")
    try:
        cli.main(args=argv, prog_name="visreach", standalone_mode=False)
    except click.exceptions.Abort:
        click.echo("aborted", err=True)
        sys.exit(130)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except UserError as exc:
        if debug:
            raise
        click.echo(f"error: {exc}", err=True)
        sys.exit(1)
    except KeyboardInterrupt:
        click.echo("interrupted", err=True)
        sys.exit(130)


if __name__ == "__main__":
    main()

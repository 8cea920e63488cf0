"""The `visreach` command group and its entry point: every command is registered here, from the
modules named for what they hold; what the commands share (--set, --quiet, --out, loading the spec)
is in options.py."""

from __future__ import annotations

import os
import sys

import click

from .. import __version__
from ..core.errors import UserError
from . import (certify, explain, improve, inspect_commands, mitigation, result_commands, run_commands, spec_commands,
               sweep)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="visreach")
def cli() -> None:
    """Find the closed-loop failures of vision-based controllers with Hamilton-Jacobi reachability."""


for _module in (spec_commands, run_commands, inspect_commands, result_commands, certify, explain, mitigation,
                improve, sweep):
    for _command in _module.COMMANDS:
        cli.add_command(_command)


def main(argv: list[str] | None = None) -> None:
    # Idle OpenMP threads that spin steal the cores that render workers are pinned to; this must be
    # set before numba or torch loads OpenMP.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    debug = os.environ.get("VISREACH_DEBUG", "") not in ("", "0")
    try:
        cli.main(args=argv, prog_name="visreach", standalone_mode=False)
    except click.exceptions.Abort as exc:
        # click turns a KeyboardInterrupt in a command into Abort; a SIGTERM (signals.Terminated) that
        # stopped it keeps its own exit code, as in the commands that catch it themselves
        stopped = exc.__context__
        click.echo("interrupted" if isinstance(stopped, KeyboardInterrupt) else "aborted", err=True)
        sys.exit(getattr(stopped, "exit_code", 130))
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

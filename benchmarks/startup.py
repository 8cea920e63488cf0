"""Start-up time of the commands that should feel instant, next to a bare interpreter.

Each command runs as a fresh process (as a user runs it), several times; the median wall time is
printed with the bare `python -c pass` for reference, and the median CPU time (user + system) of
the process: start-up is single-threaded, so on a busy machine the CPU time is what the wall time
would be on a quiet one. The target is under 1.5 s on a quiet machine.

    .venv/bin/python benchmarks/startup.py [--repeat 7]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

COMMANDS = {
    "python -c pass": ["-c", "pass"],
    "visreach --help": ["-m", "visreach", "--help"],
    "visreach plugins": ["-m", "visreach", "plugins"],
    "visreach validate specs/taxinet-ideal.yaml": ["-m", "visreach", "validate", "specs/taxinet-ideal.yaml"],
    "visreach validate specs/taxinet.yaml": ["-m", "visreach", "validate", "specs/taxinet.yaml"],
    "visreach validate specs/waypoint-nav.yaml": ["-m", "visreach", "validate", "specs/waypoint-nav.yaml"],
}
HEAVY = ("torch", "sapien", "matplotlib")


def _cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def timed(args: list[str], env: dict) -> tuple[float, float]:
    """Wall and CPU seconds of one run."""
    start, cpu = time.perf_counter(), _cpu()
    subprocess.run([sys.executable, *args], cwd=ROOT, env=env, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start, _cpu() - cpu


def heavy_imports(args: list[str], env: dict) -> list[str]:
    """Which heavy packages the command imports (python -X importtime, top-level modules only)."""
    if args[0] != "-m":
        return []
    r = subprocess.run([sys.executable, "-X", "importtime", *args], cwd=ROOT, env=env, capture_output=True, text=True)
    found = {line.rsplit("|", 1)[-1].strip() for line in r.stderr.splitlines() if "|" in line}
    return [name for name in HEAVY if name in found]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=7, help="Runs per command; the median is printed.")
    args = parser.parse_args()
    env = dict(os.environ, PYTHONPATH=str(ROOT), VISREACH_PLUGINS="")
    print(f"load average {os.getloadavg()[0]:.2f}; {args.repeat} runs each, median wall time")
    for label, argv in COMMANDS.items():
        timed(argv, env)  # warm the file cache
        runs = [timed(argv, env) for _ in range(args.repeat)]
        wall, cpu = [w for w, _ in runs], [c for _, c in runs]
        heavy = heavy_imports(argv, env)
        note = f"   imports {', '.join(heavy)}" if heavy else ""
        print(f"{label:44s} wall {statistics.median(wall):5.2f} s (min {min(wall):.2f})  "
              f"cpu {statistics.median(cpu):5.2f} s{note}")


if __name__ == "__main__":
    main()

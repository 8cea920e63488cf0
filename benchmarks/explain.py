"""What `visreach explain` costs per failure mode: renders and seconds, on the TaxiNet spec.

With --run, explains that finished verify run (copied to a scratch folder first, so no stored
explanation is reused); without it, first solves a coarse TaxiNet run (--points per axis) there.
Run it under the heavy-job lock:

    flock /tmp/visreach-heavy.lock .venv/bin/python benchmarks/explain.py [--run DIR] [--points 21]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from visreach.analysis.data import from_h5  # noqa: E402
from visreach.analysis.explanation import Options, explain_mode  # noqa: E402
from visreach.analysis.failures import failure_sets, find_modes  # noqa: E402
from visreach.analysis.trajectories import open_loop  # noqa: E402
from visreach.core.loader import load_spec  # noqa: E402


def coarse(points: int) -> list[str]:
    return [f"{k}.{s}{'.points' if k == 'system.states' else ''}={points}"
            for k in ("system.states", "analysis.sample_points") for s in ("px", "py", "theta")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default=str(ROOT / "specs" / "taxinet.yaml"))
    ap.add_argument("--run", help="a finished verify run of --spec (default: solve a coarse one first)")
    ap.add_argument("--points", type=int, default=21, help="grid points per axis of the coarse run")
    ap.add_argument("--variant", default="nominal")
    ap.add_argument("--max-renders", type=int, default=3000)
    ap.add_argument("--keep", help="keep the coarse run and its explanations in this folder (default: discard)")
    args = ap.parse_args()
    scratch = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="explain-bench-"))
    scratch.mkdir(parents=True, exist_ok=True)
    try:
        if args.run:
            for name in ("results.h5", "summary.json"):
                if (Path(args.run) / name).exists():
                    shutil.copy(Path(args.run) / name, scratch / name)
            import json

            overrides = json.loads((scratch / "summary.json").read_text()).get("overrides") or []
            loaded = load_spec(Path(args.spec), overrides)
        else:
            from visreach.api import verify

            loaded = load_spec(Path(args.spec), coarse(args.points))
            t = time.perf_counter()
            verify(loaded, scratch, workers=1, report=bool(args.keep), log=lambda m: None)
            print(f"coarse verify ({args.points}^3 grid): {time.perf_counter() - t:.1f} s")
        datas = from_h5(scratch, loaded)
        sets, _ = failure_sets(datas, loaded.reference)
        todo = []
        for fs in sets:
            if fs.kind == "vision" and fs.actual == args.variant:
                find_modes(fs)
                todo += [(fs, m) for m in fs.modes]
        print(f"{len(todo)} vision-induced mode(s) of {args.variant}; budget {args.max_renders} renders per mode")
        loops = {}
        t = time.perf_counter()
        for fs, m in todo[:1]:
            for name in (fs.actual, fs.reference):
                loops[name] = open_loop(datas[name].variant)
                loop = loops[name][0]
                state = np.array([[m.representative[s] for s in loop.variant.system.states]])
                loop.sensor.inner.observe(state[:, loop.pose_index])  # a process's first picture costs seconds
        print(f"sensor and policy start-up, first picture included (once): {time.perf_counter() - t:.1f} s")
        print(f"{'mode':>5} {'renders':>8} {'seconds':>8} {'policy evals':>13}  verdict")
        total_r, total_s = 0, 0.0
        for fs, m in todo:
            j = explain_mode(fs, m, datas, scratch / "explain", Options(max_renders=args.max_renders),
                             log=lambda msg: None, loops=loops)
            total_r += j["renders"]
            total_s += j["seconds"]
            print(f"{'M' + str(m.id):>5} {j['renders']:>8} {j['seconds']:>8.1f} {j.get('policy_evaluations', 0):>13}  "
                  f"{j.get('verdict') or j['status']}")
        for loop, _ in loops.values():
            loop.close()
        if todo:
            print(f"total: {total_r} renders, {total_s:.1f} s for {len(todo)} mode(s)")
    finally:
        if not args.keep:
            shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()

"""Ablations of the TaxiNet case study: rollouts with the real sensor and network from given start
states, with runway elements covered by a pavement-coloured patch (a `cover`, drawn over the paint)
or removed, beside the unmodified morning, the night and the ideal controller.

    python scripts/taxinet_ablation.py [--spec specs/taxinet.yaml] [--json out.json] STATE ...

STATE is px,py,theta. Prints one line per state and setting: fails (when) or succeeds, and the end.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from visreach.analysis.trajectories import simulate
from visreach.core.loader import load_spec
from visreach.plugins.sensors.sapien_runway.furniture import AIRPORT_MARKINGS


def _cover(kind_note: str, pad: float = 0.4) -> list[dict]:
    out = []
    for m in AIRPORT_MARKINGS:
        if kind_note in m["note"]:
            out.append({**m, "kind": "cover", "color": None, "width": m["width"] + 2 * pad,
                        "py_start": m["py_start"] - pad, "py_end": m["py_end"] + pad, "note": "ablation cover"})
    assert out, kind_note
    return out


SETTINGS = {
    "morning": [],
    "morning, touchdown-zone bars at py 110 covered": ["sensor.config.runway.extra=" + json.dumps(_cover("150 m past"))],
    "morning, right exit lead-in lines covered": ["sensor.config.runway.extra=" + json.dumps(_cover("right exit lead-in"))],
    "morning, right exit taxiway removed": ["sensor.config.runway.markings=" + json.dumps(
        [m for m in AIRPORT_MARKINGS if "right exit" not in m["note"]])],
    "morning, left entrance taxiway removed": ["sensor.config.runway.markings=" + json.dumps(
        [m for m in AIRPORT_MARKINGS if "left entrance" not in m["note"]])],
    "night": ["sensor.config.time_of_day=21.0"],
}


def main(argv=None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("states", nargs="+")
    p.add_argument("--spec", type=Path, default=Path("specs/taxinet.yaml"))
    p.add_argument("--only", nargs="*", default=None, help="settings to run (default all)")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    x0 = np.array([[float(v) for v in s.split(",")] for s in args.states])
    results = {}
    settings = {k: v for k, v in SETTINGS.items() if args.only is None or k in args.only}
    ideal = load_spec(args.spec).variants["ideal"]
    for name, overrides in {**settings, "ideal": None}.items():
        variant = ideal if overrides is None else load_spec(args.spec, overrides).variants["nominal"]
        trajs = simulate(variant, x0)
        for s, t in zip(args.states, trajs):
            end = ", ".join(f"{k}={v:.1f}" for k, v in t.end.items())
            what = f"FAILS at {t.failure_time:.1f} s" if t.failed else "succeeds"
            print(f"{s:>22}  {name:<48} {what:<16} end {end}", flush=True)
            results.setdefault(s, {})[name] = {"failed": t.failed, "failure_time_s": t.failure_time, "end": t.end}
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

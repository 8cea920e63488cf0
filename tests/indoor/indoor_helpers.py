"""Constants and helpers shared by the indoor navigation tests."""

from __future__ import annotations

from pathlib import Path

from visreach.core.contracts import System

ROOT = Path(__file__).resolve().parents[2]
SPECS = ROOT / "specs"
LAYOUT = SPECS / "layouts" / "office.yaml"
WEIGHTS = SPECS / "models" / "waypoint_nav.pt"
STATES = ("x", "y", "theta", "v", "omega")


def make_system(depends_on=("x", "y", "theta"), states=STATES, controls=("a", "alpha")) -> System:
    return System(states=tuple(states), controls=tuple(controls), parameters={}, dynamics={}, spec_dir=SPECS,
                  depends_on=tuple(depends_on))

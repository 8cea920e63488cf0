"""Grids and helpers shared by the mitigation tests."""

from pathlib import Path

SPECS = Path(__file__).resolve().parents[2] / "specs"
IDEAL_GRID = ["system.states.px.points=21", "system.states.py.points=5", "system.states.theta.points=21",
              "analysis.sampling.mode=uniform"]
# The camera run: 7 x 3 x 7 = 147 renders for the field, a 21 x 5 x 21 solve.
CAMERA_GRID = IDEAL_GRID + ["analysis.sample_points.px=7", "analysis.sample_points.py=3",
                            "analysis.sample_points.theta=7"]


def quiet(_msg):
    pass

"""Small real runs shared by the report tests (state sensor: no renderer needed, seconds to solve)."""

from pathlib import Path

import pytest

from visreach.api import verify
from visreach.core.loader import load_spec

SPECS = Path(__file__).resolve().parents[2] / "specs"
OTHER_GRID = ["system.states.px.points=13", "system.states.py.points=5", "system.states.theta.points=13"]
COARSE = ["system.states.px.points=17", "system.states.py.points=5", "system.states.theta.points=17"]

WEAK_SPEC = (SPECS / "taxinet-ideal.yaml").read_text().replace(
    "name: taxinet-ideal", "name: taxinet-weak").replace('"-0.74 * px - 0.44 * theta"', '"-0.3 * px - 0.2 * theta"') + """
variants:
  ideal: {policy: {config: {law: {phi: "-0.74 * px - 0.44 * theta"}}}}
"""
assert "-0.3 * px" in WEAK_SPEC


def quiet(_msg):
    pass


@pytest.fixture(scope="session")
def weak_spec(tmp_path_factory) -> Path:
    """taxinet-ideal with a weaker control law as its own system and the paper's law as `ideal`:
    differences of the vision-vs-ideal kind without a renderer."""
    folder = tmp_path_factory.mktemp("spec")
    path = folder / "taxinet-weak.yaml"
    path.write_text(WEAK_SPEC)
    return path


@pytest.fixture(scope="session")
def weak_run(weak_spec, tmp_path_factory):
    """A finished verify of the weak spec, report included: (loaded, results, folder)."""
    out = tmp_path_factory.mktemp("weak-run")
    loaded = load_spec(weak_spec, COARSE)
    results = verify(loaded, out, workers=1, log=quiet)
    return loaded, results, out


@pytest.fixture(scope="session")
def ideal_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ideal-run")
    loaded = load_spec(SPECS / "taxinet-ideal.yaml", OTHER_GRID)
    results = verify(loaded, out, workers=1, log=quiet)
    return loaded, results, out

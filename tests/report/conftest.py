"""Small real runs shared by the report tests (state sensor: no renderer needed, seconds to solve)."""

from pathlib import Path

import pytest

from visreach.core.engine import verify
from visreach.core.loader import load_spec

SPECS = Path(__file__).resolve().parents[2] / "specs"
COARSE = ["system.states.px.points=17", "system.states.py.points=5", "system.states.theta.points=17"]

WEAK_SPEC = (SPECS / "taxinet-ideal.yaml").read_text().replace("name: taxinet-ideal", "name: taxinet-weak") + """
variants:
  ideal: {}
  weak: {policy: {config: {law: {phi: "-0.3 * px - 0.2 * theta"}}}}
"""


def quiet(_msg):
    pass


@pytest.fixture(scope="session")
def weak_spec(tmp_path_factory) -> Path:
    """taxinet-ideal with an `ideal` copy and a `weak` controller: vision-vs-ideal style differences."""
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
    loaded = load_spec(SPECS / "taxinet-ideal.yaml", COARSE)
    results = verify(loaded, out, workers=1, log=quiet, report=False)
    return loaded, results, out

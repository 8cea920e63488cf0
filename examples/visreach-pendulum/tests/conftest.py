"""Enable this package's entry point, and only it, whatever else is installed.

visreach's own test suite sets VISREACH_PLUGINS="" so that installed plugins (this one included)
stay out of it; a plugin's tests do the opposite and name their own entry point.
"""

import os

os.environ["VISREACH_PLUGINS"] = "pendulum"

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

from visreach.testing import make_system  # noqa: E402

# visreach's fixtures for plugin tests: visreach_registry, visreach_system, visreach_cli
pytest_plugins = ["visreach.testing.pytest_plugin"]

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "specs" / "pendulum.yaml"


@pytest.fixture
def system():
    """The pendulum's System as the spec loader builds it for specs/pendulum.yaml."""
    return make_system(states=("theta", "omega"), controls=("u",), depends_on=("theta",), spec_dir=ROOT / "specs")

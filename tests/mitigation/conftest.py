"""Small real runs for the mitigation tests: the state sensor (no renderer) and the runway camera."""

import pytest
from mitigation_helpers import CAMERA_GRID, IDEAL_GRID, SPECS, quiet

from visreach.core.engine import verify
from visreach.core.loader import load_spec
from visreach.mitigation.dataset import Options, export


@pytest.fixture(scope="session")
def ideal_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ideal-run")
    loaded = load_spec(SPECS / "taxinet-ideal.yaml", IDEAL_GRID)
    (result,) = verify(loaded, out, workers=1, log=quiet)
    return loaded, result, out


@pytest.fixture(scope="session")
def camera_run(tmp_path_factory):
    """specs/taxinet.yaml's morning system on a small grid, with a 160-record data set of its images."""
    out = tmp_path_factory.mktemp("camera-run")
    loaded = load_spec(SPECS / "taxinet.yaml", CAMERA_GRID)
    (result,) = verify(loaded, out, workers=1, variants=["nominal"], log=quiet)
    data = out / "data.h5"
    export(loaded, out, data, Options(variants=("nominal",), samples=160, exclude_band=0), log=quiet)
    return loaded, result, out, data

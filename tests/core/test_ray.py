"""The Ray executor gives the same field as the local one, on a real local Ray instance."""

from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip("ray", reason="Ray is the optional executor: pip install 'visreach[ray]'")

from visreach.core.engine import verify  # noqa: E402
from visreach.core.loader import load_spec  # noqa: E402
from visreach.core.sampling import RayExecutor  # noqa: E402

SPECS = Path(__file__).resolve().parents[2] / "specs"


def test_ray_field_is_identical_to_the_local_one(tmp_path):
    overrides = ["system.states.px.points=21", "system.states.py.points=6", "system.states.theta.points=21",
                 "analysis.batch_size=300"]
    loaded = load_spec(SPECS / "taxinet-ideal.yaml", overrides)
    logs = []
    (local,) = verify(loaded, tmp_path / "local", workers=1, log=logs.append)
    (remote,) = verify(loaded, tmp_path / "ray", log=logs.append,
                       executor=RayExecutor(workers=2))
    assert any("on Ray" in m for m in logs)
    np.testing.assert_array_equal(local.sampled["field"], remote.sampled["field"])
    np.testing.assert_array_equal(local.sampled["controls"], remote.sampled["controls"])
    np.testing.assert_array_equal(local.solution.value, remote.solution.value)

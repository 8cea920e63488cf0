"""The shipped networks retrained by `visreach improve --regressions` (specs/taxinet-recover.yaml's
`improved` and `night-improved`): from removed vision-induced cells, rolled out with the real camera and
the real networks, the original leaves the runway within seconds and the retrained one stays on it; and
each weights file's record names the round it was shipped from, the first with no newly failing cell."""

import json

import numpy as np
import pytest
from mitigation_helpers import SPECS

from visreach.core.loader import load_spec
from visreach.core.simulate import ClosedLoop

# removed cells at 5 m/s, from `taxinet_confirm_removed.py` on the rounds' runs (docs/mitigation.md):
# the original fails at 1.0-1.3 s, the retrained network stays on the runway for 40 s
CASES = [("improved", "unmonitored", [[8.80, 151.0, 18.0, 5.0], [-8.80, 116.5, -16.8, 5.0]]),
         ("night-improved", "night-unmonitored", [[-8.58, 118.0, -18.6, 5.0], [-8.58, 175.0, -19.2, 5.0]])]


@pytest.fixture(scope="module")
def recover():
    return load_spec(SPECS / "taxinet-recover.yaml")


@pytest.mark.parametrize("improved, original, starts", CASES, ids=[c[0] for c in CASES])
def test_the_retrained_network_stays_on_the_runway_where_the_original_leaves_it(recover, improved, original, starts):
    x0 = np.array(starts)
    outcome = {}
    for name in (improved, original):
        loop = ClosedLoop(recover.variants[name])
        try:
            outcome[name] = loop.rollout(x0, 6.0, 0.1, hold=True)
        finally:
            loop.close()
    assert outcome[original].failed.all() and (outcome[original].failure_time < 2.0).all()
    assert not outcome[improved].failed.any()
    assert (np.abs(outcome[improved].states[-1][:, 0]) < 10.0).all()  # still between the runway's edges


@pytest.mark.parametrize("weights, shipped", [("tiny_taxinet_improved", 3), ("tiny_taxinet_improved_night", 2)])
def test_each_record_names_the_first_round_with_no_new_failure(weights, shipped):
    record = json.loads((SPECS / "models" / f"{weights}.json").read_text())
    counts = [r["verified"]["newly_failing"] for r in record["rounds"]]
    assert record["shipped_round"] == shipped == len(record["rounds"])
    assert counts[-1] == 0 and all(c > 0 for c in counts[:-1])
    assert all(r["training"]["leakage"]["checked"] and r["training"]["leakage"]["shared_poses"] == 0
               for r in record["rounds"])
    assert record["rounds"][-1]["verified"]["vision_induced_removed"] >= 0.5 * record["rounds"][-1]["verified"]["vision_induced_round0"]

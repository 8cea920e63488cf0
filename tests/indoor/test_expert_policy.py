"""The ideal reference of the indoor case: the map expert's waypoint through the same planner."""

from pathlib import Path

import numpy as np

from visreach.core.contracts import System
from visreach.plugins.policies.waypoint_nav.expert_policy import ExpertWaypointConfig, ExpertWaypointPolicy

SPECS = Path(__file__).resolve().parents[2] / "specs"
SYSTEM = System(states=("x", "y", "theta", "v", "omega"), controls=("a", "alpha"), parameters={}, dynamics={},
                spec_dir=SPECS, depends_on=("x", "y", "theta"))


def test_the_expert_heads_for_the_goal_in_open_floor():
    config = ExpertWaypointConfig.model_validate({"layout": "layouts/office.yaml", "goal": [11.0, 9.5]},
                                                 context={"spec_dir": SPECS})
    policy = ExpertWaypointPolicy(config, SYSTEM)
    # 1.5 m west of the goal, at rest: facing it, facing away.
    states = np.array([[9.5, 9.5, 0.0, 0.0, 0.0], [9.5, 9.5, np.pi, 0.0, 0.0]])
    features = policy.encode(states[:, :3])
    action = policy.act(features, states)
    ahead, behind = features
    assert ahead[0] > 0.5 and abs(ahead[1]) < 0.3  # the waypoint is straight ahead
    assert action.controls[0, 0] > 0  # and the robot speeds up towards it
    assert abs(behind[1]) > 0.1 or behind[0] < 0  # facing away, the waypoint is not ahead
    assert action.diagnostics["feasible"].shape == (2,)

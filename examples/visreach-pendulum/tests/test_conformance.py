"""The three plugins against visreach's conformance kit, and their registration."""

import numpy as np
import pytest

from visreach.testing import check_dynamics, check_policy, check_registered, check_sensor, grid_states, make_system
from visreach_pendulum import MomentsPolicy, PendulumCamera, PendulumDynamics

ANGLES = np.array([[-1.2], [-0.4], [0.0], [0.25], [0.9]])
STATES = grid_states({"theta": (-1.2, 1.2), "omega": (-3.0, 3.0)}, points=3)


@pytest.mark.parametrize("cls", [PendulumCamera, MomentsPolicy, PendulumDynamics])
def test_registered_through_the_entry_point(cls):
    check_registered(cls, entry_point="pendulum")


@pytest.mark.parametrize("config", [{}, {"size": 24, "glare": {"x": 0.8, "y": 0.15}}])
def test_camera_conforms(system, config):
    check_sensor(PendulumCamera, config, system, ANGLES, invalid=[{"size": 4}, {"angle": "omega"}])


def test_policy_conforms(system):
    camera = PendulumCamera(PendulumCamera.Config(), system)
    try:
        images = camera.observe(STATES[:, :1])
    finally:
        camera.close()
    check_policy(MomentsPolicy, {"gains": {"angle": 20, "rate": 5}}, system, STATES, images,
                 invalid=[{"rate": "nope"}, {"angle": "nope"}, {"threshold": 300}, {"gains": {"angle": 1, "rat": 2}}])


def test_dynamics_conforms(system):
    controls = np.linspace(-6, 6, len(STATES))[:, None]
    check_dynamics(PendulumDynamics, {"damping": 0.2}, system, STATES, controls,
                   invalid=[{"angle": "phi"}, {"torque": "theta"}, {"mass": 0}])


def test_dynamics_refuses_a_system_that_is_not_a_pendulum():
    three = make_system(states=("theta", "omega", "x"), controls=("u",))
    with pytest.raises(AssertionError, match="'check' check.*two states"):
        check_dynamics(PendulumDynamics, {}, three, np.zeros((2, 3)), spawn=False)

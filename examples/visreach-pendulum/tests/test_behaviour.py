"""What the plugins compute: the picture, the estimate read from it, the law and the physics."""

import numpy as np
import pytest

from visreach_pendulum import MomentsPolicy, PendulumCamera, PendulumDynamics


def camera(system, **config):
    return PendulumCamera(PendulumCamera.Config.model_validate(config), system)


def estimate(system, images):
    return MomentsPolicy(MomentsPolicy.Config(), system).encode(images)[:, 0]


def test_the_rod_points_up_at_zero_and_right_for_positive_angles(system):
    img = camera(system).observe(np.array([[0.0], [np.pi / 2]]))
    assert img.shape == (2, 32, 32) and img.dtype == np.uint8
    up, right = img[0].astype(int), img[1].astype(int)
    assert up[:16, 15:17].mean() > 200 and up[17:, :].max() == 20       # rod above the pivot only
    assert right[15:17, 16:].mean() > 200 and right[:, :15].max() == 20  # rod to the right only


def test_moments_recover_the_angle(system):
    theta = np.linspace(-3.0, 3.0, 61)[:, None]
    err = estimate(system, camera(system).observe(theta)) - theta[:, 0]
    assert np.abs(err).max() < 0.01


def test_glare_biases_the_estimate_towards_the_spot(system):
    theta = np.linspace(-1.0, 0.5, 7)[:, None]
    err = estimate(system, camera(system, glare={}).observe(theta)) - theta[:, 0]
    assert (err > 0.02).all()   # the spot sits up and to the right: estimates lean right


def test_the_law_saturates(system):
    policy = MomentsPolicy(MomentsPolicy.Config(max_torque=6.0), system)
    features = np.array([[0.0], [0.1], [1.0]])
    states = np.array([[0.0, 0.0], [0.1, 0.2], [1.0, 0.0]])
    action = policy.act(features, states)
    np.testing.assert_allclose(action.controls[:, 0], [0.0, -3.0, -6.0])
    np.testing.assert_array_equal(action.diagnostics["theta_est"], features[:, 0])


def test_inverted_pendulum_physics(system):
    dyn = PendulumDynamics(PendulumDynamics.Config(damping=0.5, mass=2.0, length=0.5), system)
    states = np.array([[0.0, 1.0], [np.pi / 2, 0.0]])
    d = dyn.f(states, np.array([[1.0], [0.0]]))
    inertia = 2.0 * 0.5**2
    np.testing.assert_allclose(d[0], [1.0, -0.5 / inertia + 1.0 / inertia])
    np.testing.assert_allclose(d[1], [0.0, 9.81 / 0.5])


@pytest.mark.parametrize("size", [8, 64])
def test_other_image_sizes(system, size):
    theta = np.array([[0.3], [-0.7]])
    err = estimate(system, camera(system, size=size).observe(theta)) - theta[:, 0]
    assert np.abs(err).max() < (0.05 if size == 8 else 0.01)

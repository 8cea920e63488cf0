"""visreach-pendulum: an example visreach plugin package.

Registers, through the `visreach` entry point `pendulum` (see pyproject.toml):
- dynamics `pendulum`: an inverted pendulum on a cart-less pivot, theta'' = g/l sin(theta) - ...;
- sensor `pendulum-camera`: a grayscale picture of the rod drawn with numpy;
- policy `pendulum-moments`: reads the angle from the picture by image moments, then a saturated
  PD law on the estimated angle and the true rate.
"""

from visreach.core.hookspecs import hookimpl

from .camera import PendulumCamera
from .dynamics import PendulumDynamics
from .policy import MomentsPolicy

__version__ = "0.1.0"


@hookimpl
def register_dynamics(register):
    register(PendulumDynamics)


@hookimpl
def register_sensors(register):
    register(PendulumCamera)


@hookimpl
def register_policies(register):
    register(MomentsPolicy)


__all__ = ["MomentsPolicy", "PendulumCamera", "PendulumDynamics"]

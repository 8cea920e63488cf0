"""Built-in plugins, registered through the same hooks as third-party ones.

Each module listed here defines hookimpls from `visreach.core.hookspecs`.
"""

BUILTINS = (
    "visreach.plugins.dynamics.casadi",
    "visreach.plugins.sensors.state",
    "visreach.plugins.policies.state_feedback",
    "visreach.plugins.solvers.levelset",
)

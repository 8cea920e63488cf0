"""Built-in plugins, registered through the same hooks as third-party ones.

Each module listed here defines hookimpls from `visreach.core.hookspecs`.
"""

BUILTINS = (
    "visreach.plugins.dynamics.casadi",
    "visreach.plugins.sensors.state",
    "visreach.plugins.sensors.sapien_runway",
    "visreach.plugins.sensors.sapien_indoor",
    "visreach.plugins.policies.state_feedback",
    "visreach.plugins.policies",
    "visreach.plugins.policies.tiny_taxinet",
    "visreach.plugins.policies.waypoint_nav",
    "visreach.plugins.policies.monitored",
    "visreach.plugins.solvers.levelset",
    "visreach.plugins.solvers.semilagrangian",
    "visreach.plugins.sets.layout",
)

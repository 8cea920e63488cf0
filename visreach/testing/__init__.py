"""A conformance kit for visreach plugins: run it in your plugin's own tests.

    from visreach.testing import check_sensor, make_system

    def test_my_sensor_conforms():
        system = make_system(states=("theta", "omega"), controls=("u",), depends_on=("theta",))
        check_sensor(MySensor, {"size": 32}, system, states=[[0.0], [0.3], [-0.5]])

Each `check_*` raises `ConformanceError` (an AssertionError) naming the failed check, and returns
a `Report` of what passed. The checks are listed in `CHECKS`; docs/plugins.md explains each one.
Fixtures for pytest: `pytest_plugins = ["visreach.testing.pytest_plugin"]` in your conftest.py.
"""

from .conformance import (
    CHECKS,
    UNKNOWN_KEY,
    ConformanceError,
    Report,
    check_dynamics,
    check_plugin,
    check_policy,
    check_registered,
    check_sensor,
    check_set_source,
    check_solver,
    grid_states,
    make_problem,
    make_system,
    run_plugin,
)

__all__ = [
    "CHECKS",
    "ConformanceError",
    "Report",
    "UNKNOWN_KEY",
    "check_dynamics",
    "check_plugin",
    "check_policy",
    "check_registered",
    "check_sensor",
    "check_set_source",
    "check_solver",
    "grid_states",
    "make_problem",
    "make_system",
    "run_plugin",
]

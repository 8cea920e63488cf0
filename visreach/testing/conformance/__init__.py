"""The conformance checks behind `visreach.testing`: one function per plugin kind.

Each `check_*` function runs the same sequence of named checks (see `CHECKS`) on one plugin class,
one config and one `System`, and raises `ConformanceError` (an AssertionError) at the first check
that fails, with a message that names the check, the plugin and what to change. It returns a
`Report` of the checks that passed.

`runner.py` holds the sequence; `sensors.py`, `policies.py`, `dynamics.py`, `solvers.py` and
`set_sources.py` what is particular to each kind; `kinds.py` the dispatch on a class's kind and `check_registered`.
"""

from .dynamics import check_dynamics
from .inputs import grid_states, make_problem, make_system
from .kinds import BASES, check_plugin, check_registered, run_plugin
from .policies import check_policy, declared_diagnostics
from .report import CHECKS, UNKNOWN_KEY, ConformanceError, Report
from .sensors import check_sensor
from .set_sources import check_set_source
from .solvers import check_solver

__all__ = [
    "BASES", "CHECKS", "ConformanceError", "Report", "UNKNOWN_KEY", "check_dynamics", "check_plugin", "check_policy",
    "check_registered", "check_sensor", "check_set_source", "check_solver", "declared_diagnostics", "grid_states", "make_problem",
    "make_system", "run_plugin",
]

"""The hooks a visreach plugin implements; each is handed a `register` callback that takes a class."""

import pluggy

hookspec = pluggy.HookspecMarker("visreach")
hookimpl = pluggy.HookimplMarker("visreach")


@hookspec
def register_dynamics(register):
    """Register Dynamics subclasses: register(cls)."""


@hookspec
def register_sensors(register):
    """Register Sensor subclasses: register(cls)."""


@hookspec
def register_policies(register):
    """Register Policy subclasses: register(cls)."""


@hookspec
def register_solvers(register):
    """Register Solver subclasses: register(cls)."""


@hookspec
def register_set_sources(register):
    """Register SetSource subclasses (sets from map files and the like): register(cls)."""

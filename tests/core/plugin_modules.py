"""A third party's plugins as the registry sees them: a module implementing the hooks, registered beside
the built-ins, without installing a distribution (tests/plugins covers entry points)."""

from __future__ import annotations

import sys
import types

from visreach.core.hookspecs import hookimpl
from visreach.core.registry import build_registry
from visreach.plugins import BUILTINS


def registry_with(monkeypatch, name: str, **classes):
    """A registry of the built-ins and a module `name` whose hook register_KIND registers `classes[KIND]`
    (a class, e.g. solvers=Peer); the module lives in sys.modules for the test only."""
    module = types.ModuleType(name)
    for kind, cls in classes.items():
        def impl(register, cls=cls):
            register(cls)

        impl.__name__ = f"register_{kind}"
        setattr(module, impl.__name__, hookimpl(impl))
    monkeypatch.setitem(sys.modules, name, module)
    return build_registry(entry_points=False, builtins=BUILTINS + (name,))

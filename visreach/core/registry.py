"""Finds plugins: the built-ins and every installed distribution with a `visreach` entry point.

Built-ins go through the same hooks as third-party plugins. VISREACH_PLUGINS (comma-separated
entry-point names; empty for none) limits which third-party plugins load, and
VISREACH_DISABLE_PLUGINS names ones to skip; the test suite sets VISREACH_PLUGINS so that whatever
is installed on a machine does not leak into it.
"""

from __future__ import annotations

import importlib
import importlib.metadata as metadata
import inspect
import os
from dataclasses import dataclass, field
from functools import lru_cache

import pluggy

from .. import __version__
from ..plugins import BUILTINS
from . import hookspecs
from .contracts import KINDS, Plugin
from .errors import UserError

ENTRY_POINT_GROUP = "visreach"
HOOKS = {kind: f"register_{kind}" for kind in KINDS}
SINGULAR = {"dynamics": "dynamics", "sensors": "sensor", "policies": "policy", "solvers": "solver"}


@dataclass(frozen=True)
class Registration:
    kind: str
    name: str
    cls: type[Plugin]
    source: str
    version: str

    @property
    def qualname(self) -> str:
        return f"{self.cls.__module__}.{self.cls.__qualname__}"


@dataclass
class Registry:
    plugins: dict[tuple[str, str], Registration] = field(default_factory=dict)
    broken: list[str] = field(default_factory=list)

    def get(self, kind: str, name: str) -> Registration:
        try:
            return self.plugins[(kind, name)]
        except KeyError:
            known = ", ".join(self.names(kind)) or "none"
            raise UserError(f"no {SINGULAR[kind]} plugin named {name!r} (registered: {known})") from None

    def names(self, kind: str) -> list[str]:
        return sorted(n for k, n in self.plugins if k == kind)

    def __iter__(self):
        return iter(sorted(self.plugins.values(), key=lambda r: (r.kind, r.name)))

    def add(self, kind: str, cls: object, source: str, version: str) -> None:
        base = KINDS[kind]
        if not (inspect.isclass(cls) and issubclass(cls, base)):
            raise TypeError(f"register_{kind} must be given subclasses of {base.__name__}, got {cls!r}")
        name = getattr(cls, "name", None)
        if not isinstance(name, str) or not name:
            raise TypeError(f"{cls.__qualname__} has no `name`")
        key = (kind, name)
        if key in self.plugins:
            first = self.plugins[key]
            raise UserError(
                f"two {kind} plugins are named {name!r}: {first.qualname} (from {first.source}) and "
                f"{cls.__module__}.{cls.__qualname__} (from {source}); uninstall or disable one "
                "(VISREACH_DISABLE_PLUGINS=NAME)"
            )
        self.plugins[key] = Registration(kind, name, cls, source, getattr(cls, "version", None) or version)


def _wanted(entry_point_name: str) -> bool:
    allow = os.environ.get("VISREACH_PLUGINS")
    if allow is not None and entry_point_name not in {s.strip() for s in allow.split(",") if s.strip()}:
        return False
    deny = {s.strip() for s in os.environ.get("VISREACH_DISABLE_PLUGINS", "").split(",") if s.strip()}
    return entry_point_name not in deny


def build_registry(entry_points: bool = True, builtins: tuple[str, ...] = BUILTINS) -> Registry:
    pm = pluggy.PluginManager("visreach")
    pm.add_hookspecs(hookspecs)
    sources: dict[str, tuple[str, str]] = {}
    registry = Registry()
    for module_name in builtins:
        pm.register(importlib.import_module(module_name), name=module_name)
        sources[module_name] = ("visreach (built-in)", __version__)
    if entry_points:
        for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
            if not _wanted(ep.name):
                continue
            dist = ep.dist.name if ep.dist else ep.value
            version = ep.dist.version if ep.dist else "?"
            try:
                pm.register(ep.load(), name=f"ep:{ep.name}")
            except Exception as exc:  # a broken plugin must not take the others down
                registry.broken.append(f"plugin {ep.name!r} from package {dist} failed to load: {exc!r}")
                continue
            sources[f"ep:{ep.name}"] = (f"{dist} (entry point {ep.name})", version)
    for kind, hook in HOOKS.items():
        for impl in getattr(pm.hook, hook).get_hookimpls():
            source, version = sources.get(impl.plugin_name, (impl.plugin_name, "?"))
            pending: list[object] = []
            try:
                impl.function(register=pending.append)
                for cls in pending:
                    registry.add(kind, cls, source, version)
            except UserError:
                raise
            except Exception as exc:
                registry.broken.append(f"{source}: {hook} failed: {exc}")
    return registry


@lru_cache(maxsize=None)
def get_registry() -> Registry:
    return build_registry()

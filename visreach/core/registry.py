"""Finds plugins: the built-ins and every installed distribution with a `visreach` entry point.

Built-ins go through the same hooks as third-party plugins. VISREACH_PLUGINS (comma-separated
entry-point names; empty for none) limits which third-party plugins load, and
VISREACH_DISABLE_PLUGINS names ones to skip; the test suite sets VISREACH_PLUGINS so that whatever
is installed on a machine does not leak into it.

A hook may register a `Deferred` ("name", "module:Class") instead of a class, so that listing
plugins and validating a spec do not import a plugin's heavy dependencies (torch, SAPIEN): its
module is imported the first time the class is needed.
"""

from __future__ import annotations

import importlib
import importlib.metadata as metadata
import inspect
import os
from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import pluggy

from .. import __version__
from ..plugins import BUILTINS
from . import hookspecs
from .contracts import KINDS, Plugin
from .errors import UserError

ENTRY_POINT_GROUP = "visreach"
HOOKS = {kind: f"register_{kind}" for kind in KINDS}
SINGULAR = {"dynamics": "dynamics", "sensors": "sensor", "policies": "policy", "solvers": "solver",
            "set_sources": "set source"}


# What a missing import means for the user: the extra that installs it.
EXTRAS = {"sapien": "pip install 'visreach[render]'", "onnxruntime": "pip install 'visreach[onnx]'",
          "torch": "pip install torch"}


@dataclass(frozen=True)
class Deferred:
    """A plugin registered by name and import path ("package.module:Class"), imported when first used."""

    name: str
    target: str

    def load(self) -> type:
        module, _, attr = self.target.partition(":")
        return getattr(importlib.import_module(module), attr)


@dataclass(frozen=True)
class Registration:
    kind: str
    name: str
    target: type[Plugin] | Deferred
    source: str
    package_version: str

    @cached_property
    def version(self) -> str:
        """The plugin's own version where it declares one, else its package's (part of a field's identity)."""
        return getattr(self.cls, "version", None) or self.package_version

    @property
    def listed_version(self) -> str:
        """The version without importing a deferred plugin (its package's until it is loaded)."""
        if isinstance(self.target, Deferred) and "cls" not in self.__dict__:
            return self.package_version
        return self.version

    @cached_property
    def cls(self) -> type[Plugin]:
        if not isinstance(self.target, Deferred):
            return self.target
        try:
            cls = self.target.load()
        except ModuleNotFoundError as exc:
            hint = EXTRAS.get((exc.name or "").split(".")[0], f"pip install {exc.name}")
            raise UserError(f"the {SINGULAR[self.kind]} plugin {self.name!r} needs the Python package "
                            f"{exc.name!r}, which is not installed ({hint})") from None
        _check_class(self.kind, cls)
        if cls.name != self.name:
            raise UserError(f"the {SINGULAR[self.kind]} plugin {self.name!r} (from {self.source}) points at "
                            f"{self.target.target}, whose name is {cls.name!r}")
        return cls

    @property
    def qualname(self) -> str:
        if isinstance(self.target, Deferred):
            return self.target.target.replace(":", ".")
        return f"{self.target.__module__}.{self.target.__qualname__}"


def _check_class(kind: str, cls: object) -> None:
    base = KINDS[kind]
    if not (inspect.isclass(cls) and issubclass(cls, base)):
        raise TypeError(f"register_{kind} must be given subclasses of {base.__name__}, got {cls!r}")


@dataclass
class Registry:
    plugins: dict[tuple[str, str], Registration] = field(default_factory=dict)
    broken: list[str] = field(default_factory=list)

    def get(self, kind: str, name: str) -> Registration:
        try:
            return self.plugins[(kind, name)]
        except KeyError:
            known = ", ".join(self.names(kind)) or "none"
            notes = "".join(f"; {b}" for b in self.broken)
            raise UserError(f"no {SINGULAR[kind]} plugin named {name!r} (registered: {known}){notes}") from None

    def names(self, kind: str) -> list[str]:
        return sorted(n for k, n in self.plugins if k == kind)

    def __iter__(self):
        return iter(sorted(self.plugins.values(), key=lambda r: (r.kind, r.name)))

    def add(self, kind: str, cls: object, source: str, version: str) -> None:
        if not isinstance(cls, Deferred):
            _check_class(kind, cls)
        name = getattr(cls, "name", None)
        if not isinstance(name, str) or not name:
            raise TypeError(f"{getattr(cls, '__qualname__', cls)!r} has no `name`")
        key = (kind, name)
        registration = Registration(kind, name, cls, source, version)
        if key in self.plugins:
            first = self.plugins[key]
            raise UserError(
                f"two {kind} plugins are named {name!r}: {first.qualname} (from {first.source}) and "
                f"{registration.qualname} (from {source}); uninstall or disable one "
                "(VISREACH_DISABLE_PLUGINS=NAME)"
            )
        self.plugins[key] = registration


def _names(variable: str) -> set[str] | None:
    value = os.environ.get(variable)
    return None if value is None else {s.strip() for s in value.split(",") if s.strip()}


def _wanted(entry_point_name: str) -> bool:
    allow = _names("VISREACH_PLUGINS")
    if allow is not None and entry_point_name not in allow:
        return False
    return entry_point_name not in (_names("VISREACH_DISABLE_PLUGINS") or set())


def _unknown_entries(installed: set[str]) -> list[str]:
    """A typo or a package name in VISREACH_PLUGINS / VISREACH_DISABLE_PLUGINS would otherwise load nothing silently."""
    notes = []
    for variable in ("VISREACH_PLUGINS", "VISREACH_DISABLE_PLUGINS"):
        for name in sorted((_names(variable) or set()) - installed):
            notes.append(f"{variable} names {name!r}, which is no installed plugin entry point "
                         f"(installed: {', '.join(sorted(installed)) or 'none'})")
    return notes


def build_registry(entry_points: bool = True, builtins: tuple[str, ...] = BUILTINS) -> Registry:
    pm = pluggy.PluginManager("visreach")
    pm.add_hookspecs(hookspecs)
    sources: dict[str, tuple[str, str]] = {}
    registry = Registry()
    for module_name in builtins:
        pm.register(importlib.import_module(module_name), name=module_name)
        sources[module_name] = ("visreach (built-in)", __version__)
    if entry_points:
        found = list(metadata.entry_points(group=ENTRY_POINT_GROUP))
        registry.broken.extend(_unknown_entries({ep.name for ep in found}))
        for ep in found:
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

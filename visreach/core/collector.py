"""The loader's list of problems, and where each belongs: a place in the spec (the variant's own text
or the main spec's), a line in its file, a message in the user's words rather than pydantic's."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

from pydantic import ValidationError

from .errors import Issue
from .source import Located, dotted


@dataclass
class Collector:
    located: Located
    overridden: set[tuple] = field(default_factory=set)
    issues: list[Issue] = field(default_factory=list)
    seen: set[tuple[str, str]] = field(default_factory=set)
    variant: tuple = ()  # ("variants", NAME) while a variant is checked
    cache: dict = field(default_factory=dict)  # set evaluations on a grid, shared by the variants

    def add(self, path: tuple, message: str, value: Any = None, has_value: bool = False) -> None:
        key = (dotted(path), message)
        if key in self.seen:
            return
        self.seen.add(key)
        if self.variant and tuple(path[: len(self.variant)]) != self.variant:
            # The main spec's text, wrong only once merged with this variant: say which one.
            message += f" (in variant {self.variant[1]!r}, merged over the main spec)"
        if any(path[: len(o)] == o for o in self.overridden):
            self.issues.append(Issue(dotted(path), message + " (set with --set)", value, None, None, has_value))
            return
        self.issues.append(Issue(dotted(path), message, value, self.located.file, self.located.line(path), has_value))


def envelope_issues(exc: ValidationError, prefix: tuple, override: Mapping, out: Collector) -> None:
    for err in exc.errors(include_url=False):
        loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and p in _UNION_TAGS))
        msg = message_of(err)
        out.add(variant_place(loc, prefix, override), msg, err.get("input"), err["type"] not in ("missing",))


# Pydantic names the branch of a union in its error locations; users never wrote those names.
_UNION_TAGS = {"str", "float", "int", "PluginRef", "SetSourceRef", "dict[str,union[str,float]]", "function-after[_ordered(), tuple[float, float]]"}


def message_of(err: dict) -> str:
    kind = err["type"]
    if kind == "missing":
        return "this key is required"
    if kind == "extra_forbidden":
        return "unknown key (check its spelling; `visreach schema` lists every key)"
    if kind == "dict_type":
        return "this must be a mapping (key: value pairs)"
    if kind in ("list_type", "tuple_type"):
        return "this must be a list, e.g. [a, b]"
    msg = err["msg"]
    return msg[len("Value error, "):] if msg.startswith("Value error, ") else msg[0].lower() + msg[1:]


def variant_place(loc: tuple, prefix: tuple, override: Mapping) -> tuple:
    """Point at the variant's own text when it wrote the offending value, else at the main spec."""
    if not prefix:
        return loc
    node: Any = override
    for part in loc:
        if isinstance(node, dict) and part in node:
            node = node[part]
        elif isinstance(node, list) and isinstance(part, int) and part < len(node):
            node = node[part]
        else:
            return loc if node is override else prefix + loc
    return prefix + loc


def check_place(message: str, config_path: tuple, config_cls) -> tuple[tuple, str]:
    """Where a plugin's `check` error belongs: 'FIELD[.SUB]: ...' is a key of its config,
    'sensor.config.KEY: ...' a place in the spec it named itself, anything else the config."""
    head, sep, rest = message.partition(": ")
    if not (sep and head.replace(".", "").replace("_", "").isalnum()):
        return config_path, message
    parts = tuple(int(p) if p.isdigit() else p for p in head.split("."))
    if parts[0] in getattr(config_cls, "model_fields", {}):
        return config_path + parts, rest
    if len(parts) > 1:
        return parts, rest
    return config_path, message

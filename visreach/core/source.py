"""YAML that remembers where each value came from, so every spec error can name its line."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .errors import Issue, SpecError, UserError

Path_ = tuple[str | int, ...]

# YAML aliases share one node; expanding them can make a few lines of text into billions of values
# (an "alias bomb"). A spec is small: bound the values after expansion, the aliases and the depth.
MAX_VALUES = 200_000
MAX_ALIASES = 1_000
MAX_DEPTH = 64


PLAIN_TAGS = ("tag:yaml.org,2002:map", "tag:yaml.org,2002:seq")


class _TooLarge(Exception):
    pass


@dataclass
class _Budget:
    values: int = 0
    aliases: int = 0
    seen: set[int] = field(default_factory=set)

    def take(self, node: yaml.Node, depth: int) -> None:
        self.values += 1
        if id(node) in self.seen and isinstance(node, (yaml.MappingNode, yaml.SequenceNode)):
            self.aliases += 1
        self.seen.add(id(node))
        if self.aliases > MAX_ALIASES:
            raise _TooLarge(f"too many YAML aliases (over {MAX_ALIASES:,} *alias uses of an &anchored mapping or list)")
        if self.values > MAX_VALUES:
            raise _TooLarge(f"the spec is too large: over {MAX_VALUES:,} values once its YAML aliases are expanded")
        if depth > MAX_DEPTH:
            raise _TooLarge(f"the spec is nested too deeply (over {MAX_DEPTH} levels)")


@dataclass
class Located:
    """Plain data (dicts, lists, scalars) and the line of every node, keyed by its path."""

    data: Any
    file: Path | None
    lines: dict[Path_, int] = field(default_factory=dict)

    def line(self, path: Path_) -> int | None:
        """The line of the deepest node on `path` that exists in the file."""
        path = tuple(path)
        while path:
            if path in self.lines:
                return self.lines[path]
            path = path[:-1]
        return self.lines.get((), None)


def dotted(path: Path_) -> str:
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def load_text(text: str, file: Path | None = None) -> Located:
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except RecursionError:
        raise SpecError([Issue("", f"the spec is nested too deeply (over {MAX_DEPTH} levels)", file=file)]) from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark else None
        problem = exc.problem or exc.context or "invalid YAML"
        raise SpecError([Issue("", f"YAML syntax error: {problem}", file=file, line=line)]) from None
    except yaml.YAMLError as exc:
        raise SpecError([Issue("", f"YAML error: {exc}", file=file)]) from None
    located = Located(None, file)
    issues: list[Issue] = []
    try:
        located.data = _convert(root, (), located, issues, _Budget()) if root is not None else None
    except _TooLarge as exc:
        raise SpecError([Issue("", str(exc), file=file)]) from None
    if issues:
        raise SpecError(issues)
    return located


def load_file(path: Path) -> Located:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise UserError(f"{path}: no such spec file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: cannot read the spec ({exc})") from None
    return load_text(text, path)


def _convert(node: yaml.Node, path: Path_, located: Located, issues: list[Issue], budget: _Budget) -> Any:
    budget.take(node, len(path))
    located.lines[path] = node.start_mark.line + 1
    if isinstance(node, (yaml.MappingNode, yaml.SequenceNode)) and node.tag not in PLAIN_TAGS:
        # A tag asks for an object to be built (!!python/object/apply: ...); a spec holds plain data only.
        issues.append(Issue(dotted(path), f"the YAML tag {node.tag!r} is not allowed: a spec holds plain data only",
                            file=located.file, line=node.start_mark.line + 1))
        return None
    if isinstance(node, yaml.MappingNode):
        out: dict[Any, Any] = {}
        for key_node, value_node in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                issues.append(Issue(dotted(path), "YAML merge keys (<<) are not supported",
                                    file=located.file, line=key_node.start_mark.line + 1))
                continue
            key = yaml.SafeLoader.construct_object(yaml.SafeLoader(""), key_node) if isinstance(
                key_node, yaml.ScalarNode) else None
            if not isinstance(key, (str, int, float)) or isinstance(key, bool):
                issues.append(Issue(dotted(path), "mapping keys must be plain names",
                                    value=key_node.value, has_value=True,
                                    file=located.file, line=key_node.start_mark.line + 1))
                continue
            key = str(key)
            if key in out:
                issues.append(Issue(dotted(path + (key,)), "this key appears twice",
                                    file=located.file, line=key_node.start_mark.line + 1))
                continue
            out[key] = _convert(value_node, path + (key,), located, issues, budget)
            located.lines[path + (key,)] = key_node.start_mark.line + 1
        return out
    if isinstance(node, yaml.SequenceNode):
        return [_convert(item, path + (i,), located, issues, budget) for i, item in enumerate(node.value)]
    loader = yaml.SafeLoader("")
    try:
        return loader.construct_object(node, deep=True)
    except yaml.YAMLError as exc:
        issues.append(Issue(dotted(path), f"cannot read this value: {exc}", file=located.file,
                            line=node.start_mark.line + 1))
        return None

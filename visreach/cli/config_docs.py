"""docs/plugin-configs.md, generated from the registered plugins' Config models, so that every
built-in plugin's options are documented from the code itself (`visreach schema --out docs`)."""

from __future__ import annotations

import typing

from pydantic import BaseModel
from pydantic_core import PydanticUndefined

TITLE = "# Plugin configs"
INTRO = """\
Every built-in plugin's `config` keys, generated from the code by `visreach schema --out docs` (or
`make schema`); tests/core/test_cli.py checks that this page is current. `visreach schema` gives the
same as a JSON Schema. A key without a default is required.
"""
KIND_TITLES = {"dynamics": "Dynamics", "sensors": "Sensors", "policies": "Policies", "solvers": "Solvers",
               "set_sources": "Set sources"}


def _type(annotation) -> str:
    if isinstance(annotation, type):
        return annotation.__name__
    text = str(annotation).replace("typing.", "")
    for prefix in ("typing_extensions.",):
        text = text.replace(prefix, "")
    return text


def _default(info) -> str:
    if info.default is PydanticUndefined and info.default_factory is None:
        return "required"
    value = info.default_factory() if info.default_factory is not None else info.default
    return f"`{value!r}`" if not isinstance(value, BaseModel) else "see below"


def _models(annotation) -> list[type[BaseModel]]:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [m for a in typing.get_args(annotation) for m in _models(a)]


def _rows(model: type[BaseModel], prefix: str = "", depth: int = 0) -> list[str]:
    rows = []
    for name, info in model.model_fields.items():
        key = f"{prefix}{name}"
        description = " ".join((info.description or "").split()).replace("|", "\\|")
        kind = _type(info.annotation).replace("|", "or")
        rows.append(f"| `{key}` | `{kind}` | {_default(info)} | {description} |")
        if depth < 2:
            for nested in _models(info.annotation):
                rows += _rows(nested, key + ".", depth + 1)
    return rows


def plugin_configs_markdown(registry) -> str:
    lines = [TITLE, "", INTRO]
    for kind, title in KIND_TITLES.items():
        names = registry.names(kind) if hasattr(registry, "names") else []
        if not names:
            continue
        lines += [f"## {title}", ""]
        for name in names:
            reg = registry.get(kind, name)
            doc = (reg.cls.__doc__ or "").strip().split("\n\n")[0]
            lines += [f"### `{name}`", ""] + ([" ".join(doc.split()), ""] if doc else [])
            rows = _rows(reg.cls.Config)
            if rows:
                lines += ["| key | type | default | meaning |", "| --- | --- | --- | --- |", *rows, ""]
            else:
                lines += ["No config keys.", ""]
    return "\n".join(lines).rstrip() + "\n"

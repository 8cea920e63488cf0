"""The spec of one improvement round: the spec a run was made from, with its --set values written in,
its file paths made to point from the round's folder, and the policy's network (or monitor) replaced.

A user re-runs a round with plain `visreach verify RUN/improve/round-K/spec.yaml`, on the same grid as
the run the loop started from, because the --set values are part of the file rather than of a command
line that could be forgotten.
"""

from __future__ import annotations

import copy
import os
from pathlib import Path

import yaml

from ..core.errors import UserError
from ..core.loader import BASE_VARIANT, LoadedSpec

FILE = "spec.yaml"


def raw(loaded: LoadedSpec) -> dict:
    """The spec file's own data, with the --set values `loaded` was made with applied (as the loader
    applies them), so that loading it with no --set gives the same variants."""
    from ..core.collector import Collector
    from ..core.overrides import apply_override
    from ..core.source import load_file

    if loaded.file is None:
        raise UserError("improve: the spec must be a file (it is copied into each round)")
    located = load_file(Path(loaded.file))
    data = copy.deepcopy(located.data)
    sink = Collector(located)
    for item in loaded.overrides:
        apply_override(data, item, sink)
    return data


def repoint(data, spec_dir: Path, folder: Path):
    """Every string naming a file beside the spec (a model, a layout) made relative to `folder`, where
    the round's spec is written; other strings (expressions, names) are left as they are."""
    if isinstance(data, dict):
        return {k: repoint(v, spec_dir, folder) for k, v in data.items()}
    if isinstance(data, list):
        return [repoint(v, spec_dir, folder) for v in data]
    if isinstance(data, str) and data and len(data) < 4096 and "\n" not in data:
        p = Path(data).expanduser()
        p = p if p.is_absolute() else Path(spec_dir) / p
        try:
            if p.is_file():
                return os.path.relpath(p.resolve(), Path(folder).resolve())
        except (OSError, ValueError):
            return data
    return data


def policy_of(data: dict, variant: str) -> dict:
    """The policy mapping of `variant` in the spec data, to edit in place. A variant's policy is written
    out whole (the main spec's merged with its own, as the loader merges them), so that changing it
    changes no other variant; the main spec's policy is the spec's own system's, which the variants that
    do not declare a policy share."""
    from ..core.overrides import merge

    if variant == BASE_VARIANT:
        return data["policy"]
    entry = data.setdefault("variants", {}).setdefault(variant, {})
    base = {"policy": copy.deepcopy(data.get("policy") or {})}
    entry["policy"] = merge(base, {"policy": entry["policy"]})["policy"] if "policy" in entry else base["policy"]
    return entry["policy"]


def weights_holder(policy: dict, where: str) -> dict:
    """The config that names the network's weights: the policy's own, or a monitored policy's inner one."""
    config = policy.get("config") or {}
    if policy.get("type") == "monitored":
        config = (config.get("inner") or {}).get("config") or {}
    if "weights" not in config:
        raise UserError(f"{where}: policy {policy.get('type')!r} names no `weights` file (a state_dict) to "
                        "replace; improve retrains networks loaded from `weights`, as tiny-taxinet's are")
    return config


def write(data: dict, folder: Path, name: str, description: str) -> Path:
    """The round's spec file; written whole or not at all."""
    data = dict(data)
    data["name"] = name
    data["description"] = description
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / FILE
    tmp = folder / f".{FILE}.tmp"
    text = "# Written by `visreach improve`: a round's spec, re-run with `visreach verify` as it is.\n"
    tmp.write_text(text + yaml.safe_dump(data, sort_keys=False, width=110))
    tmp.replace(path)
    return path

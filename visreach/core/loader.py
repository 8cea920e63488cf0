"""Spec file -> validated, resolved variants, or every problem in it at once.

Order matters for the messages: the version key first (a spec from another format would give
nonsense errors), then the envelope, then each plugin's own config once the plugin is known,
then what only makes sense once everything is typed (expressions, set definitions, grid size).
"""

from __future__ import annotations

import copy
import keyword
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml
from pydantic import BaseModel, ValidationError

from .contracts import System
from .errors import Issue, SpecError, UserError
from .expr import CONSTANTS, FUNCTIONS, ExpressionError
from .grid import Axis, Grid
from .registry import Registration, Registry, get_registry
from .sampling.adaptive import config_issues as adaptive_issues
from . import checks
from .source import Located, dotted, load_file, load_text
from .sets import obstacle_items
from .spec import SPEC_VERSION, PluginRef, SensorRef, SetSourceRef, Spec, SystemSpec

BASE_VARIANT = "nominal"
DEFAULT_REFERENCE = "ideal"  # the reference variant when the spec names none in report.reference
# Bytes per solve-grid node while solving: value, field, level sets and scratch, in float64.
BYTES_PER_NODE = 8 * 24
# Bytes per sampled state: the field and its controls as stored, the batch's states and scratch.
BYTES_PER_SAMPLE = 8 * 16
VARIANT_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
# What a variant takes from the main spec when it changes the analysis type: only the sets the new
# type reads (a brat variant of a brt spec drops `failure` unless it writes one itself).
TYPE_SETS = {"brt": ("failure",), "brs": ("failure",), "brat": ("goal", "obstacles")}


@dataclass(frozen=True)
class PluginChoice:
    kind: str
    registration: Registration
    config: BaseModel

    @property
    def name(self) -> str:
        return self.registration.name

    def create(self, system: System):
        return self.registration.cls(self.config, system)


@dataclass(frozen=True)
class Variant:
    name: str
    spec: Spec
    system: System
    grid: Grid
    sample_grid: Grid
    dynamics: PluginChoice
    sensor: PluginChoice
    policy: PluginChoice
    solver: PluginChoice
    set_sources: tuple[PluginChoice, ...] = ()  # one per obstacle set given by a set source, in order
    notes: tuple[str, ...] = ()  # what validate could not check, said once the spec is valid

    @property
    def plugins(self) -> dict[str, PluginChoice]:
        return {"dynamics": self.dynamics, "sensor": self.sensor, "policy": self.policy, "solver": self.solver}


@dataclass(frozen=True)
class LoadedSpec:
    file: Path | None
    spec_dir: Path
    variants: dict[str, Variant]
    overrides: tuple[str, ...] = ()

    @property
    def base(self) -> Variant:
        return self.variants[BASE_VARIANT]

    @property
    def name(self) -> str:
        return self.base.spec.name

    @property
    def reference(self) -> str | None:
        """The reference variant: report.reference, else the variant named ideal; None if neither."""
        named = self.base.spec.report.reference
        if named is not None:
            return named
        return DEFAULT_REFERENCE if DEFAULT_REFERENCE in self.variants else None

    @property
    def reference_note(self) -> str | None:
        """Why there is no reference variant, for the report and the log; None when there is one."""
        if self.reference is not None:
            return None
        return (f"No reference variant: the spec sets no report.reference and has no variant named "
                f"{DEFAULT_REFERENCE!r}, so vision-induced failures (a variant's tube minus the reference's) are "
                "not computed. Add a variant with the true state (a state sensor) and name it in report.reference.")


@dataclass
class _Collector:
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


def load_spec(path: Path | str, overrides: list[str] | tuple[str, ...] = (), registry: Registry | None = None) -> LoadedSpec:
    path = Path(path)
    return resolve(load_file(path), overrides, registry)


def load_spec_text(text: str, spec_dir: Path, overrides=(), registry: Registry | None = None) -> LoadedSpec:
    located = load_text(text, None)
    return resolve(located, overrides, registry, spec_dir=spec_dir)


def resolve(located: Located, overrides=(), registry: Registry | None = None, spec_dir: Path | None = None) -> LoadedSpec:
    registry = registry or get_registry()
    spec_dir = spec_dir or (located.file.parent.resolve() if located.file else Path.cwd())
    out = _Collector(located)
    data = located.data
    if not isinstance(data, dict):
        out.add((), "a spec must be a mapping of keys (visreach, name, system, ...)", data, True)
        raise SpecError(out.issues)
    _check_version(data, out)
    data = copy.deepcopy(data)
    for item in overrides:
        _apply_override(data, item, out)
    if out.issues:
        raise SpecError(out.issues)

    base_data = {k: v for k, v in data.items() if k != "variants"}
    raw_variants = data.get("variants") or {}
    if not isinstance(raw_variants, dict):
        out.add(("variants",), "variants must be a mapping of name -> partial spec", raw_variants, True)
        raw_variants = {}
    variants: dict[str, Variant] = {}
    base = _variant(BASE_VARIANT, data, (), {}, spec_dir, registry, out)
    if base is not None:
        variants[BASE_VARIANT] = base
        for name, override in raw_variants.items():
            prefix = ("variants", name)
            if name == BASE_VARIANT:
                out.add(prefix, f"{BASE_VARIANT!r} is the name of the spec's own system; pick another name")
                continue
            if not VARIANT_NAME.fullmatch(str(name)):
                out.add(prefix, "a variant name may hold only letters, digits, '-', '_' and '.', and start with a "
                        "letter or digit (it names the variant's folder and HDF5 group)", name, True)
                continue
            if not isinstance(override, dict):
                out.add(prefix, "a variant must be a mapping (a partial spec merged over the main one)", override, True)
                continue
            bad = [k for k in override if k in ("visreach", "name", "variants")]
            for k in bad:
                out.add(prefix + (k,), f"a variant cannot change {k!r}")
            if bad:
                continue
            merged = merge(base_data, override)
            variant = _variant(name, merged, prefix, override, spec_dir, registry, out)
            if variant is not None:
                variants[name] = variant
    if base is not None:
        _check_reference(base.spec.report.reference, [BASE_VARIANT, *raw_variants], out)
    if out.issues:
        raise SpecError(out.issues)
    return LoadedSpec(located.file, spec_dir, variants, tuple(overrides))


def _check_reference(reference: str | None, names: list[str], out: _Collector) -> None:
    if reference is not None and reference not in names:
        out.add(("report", "reference"), f"no variant named {reference!r} (variants: {', '.join(map(str, names))})",
                reference, True)


def merge(base: Mapping[str, Any], override: Mapping[str, Any], top: bool = True) -> dict[str, Any]:
    """Deep-merge a variant's `override` over the main spec.

    A plugin whose `type` changes takes only its own config, but a sensor keeps the main spec's
    `depends_on` (which states the world's observation depends on) unless the variant sets it.
    An analysis type change keeps only the sets the new type reads (TYPE_SETS).
    """
    out = copy.deepcopy(dict(base))
    for key, value in override.items():
        current = out.get(key)
        if isinstance(value, dict) and isinstance(current, dict):
            if "type" in value and value.get("type") != current.get("type") and key != "analysis":
                out[key] = copy.deepcopy(value)
                if top and key == "sensor" and "depends_on" in current and "depends_on" not in value:
                    out[key]["depends_on"] = copy.deepcopy(current["depends_on"])
            else:
                out[key] = merge(current, value, top=False)
        else:
            out[key] = copy.deepcopy(value)
    if top:
        old = base.get("analysis", {}).get("type") if isinstance(base.get("analysis"), dict) else None
        new = out.get("analysis", {}).get("type") if isinstance(out.get("analysis"), dict) else None
        if old != new and new in TYPE_SETS:
            for name in {n for names in TYPE_SETS.values() for n in names} - set(TYPE_SETS[new]):
                if name not in override:
                    out.pop(name, None)
    return out


def _check_version(data: dict, out: _Collector) -> None:
    if "visreach" not in data:
        out.add((), f"the spec has no version key; add 'visreach: {SPEC_VERSION}' as its first line")
        raise SpecError(out.issues)
    version = data["visreach"]
    if version != SPEC_VERSION or isinstance(version, bool):
        out.add(("visreach",), f"this visreach reads spec format {SPEC_VERSION}; this spec says another", version, True)
        raise SpecError(out.issues)


def _apply_override(data: dict, item: str, out: _Collector) -> None:
    if "=" not in item:
        raise UserError(f"--set {item!r}: write it as KEY=VALUE, e.g. --set system.states.px.points=21")
    key, _, text = item.partition("=")
    parts = [p for p in key.strip().split(".")]
    if not all(parts):
        raise UserError(f"--set {item!r}: the key must be a dotted path such as analysis.horizon")
    try:
        value = yaml.safe_load(text) if text.strip() else ""
    except yaml.YAMLError:
        value = text
    node = data
    for part in parts[:-1]:
        child = node.get(part) if isinstance(node, dict) else None
        if child is None:
            child = node[part] = {}
        if not isinstance(child, dict):
            raise UserError(f"--set {item!r}: {part!r} is not a mapping in this spec")
        node = child
    node[parts[-1]] = value
    out.overridden.add(tuple(parts))


def _envelope_issues(exc: ValidationError, prefix: tuple, override: Mapping, out: _Collector) -> None:
    for err in exc.errors(include_url=False):
        loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and p in _UNION_TAGS))
        msg = _message(err)
        out.add(_where(loc, prefix, override), msg, err.get("input"), err["type"] not in ("missing",))


# Pydantic names the branch of a union in its error locations; users never wrote those names.
_UNION_TAGS = {"str", "float", "int", "PluginRef", "SetSourceRef", "dict[str,union[str,float]]", "function-after[_ordered(), tuple[float, float]]"}


def _message(err: dict) -> str:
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


def _where(loc: tuple, prefix: tuple, override: Mapping) -> tuple:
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


def _variant(name, data, prefix, override, spec_dir, registry, out: _Collector) -> Variant | None:
    out.variant = prefix
    try:
        return _check_variant(name, data, prefix, override, spec_dir, registry, out)
    finally:
        out.variant = ()


def _check_variant(name, data, prefix, override, spec_dir, registry, out: _Collector) -> Variant | None:
    before = len(out.issues)
    where = lambda loc: _where(loc, prefix, override)  # noqa: E731
    try:
        spec = Spec.model_validate(data)
    except ValidationError as exc:
        _envelope_issues(exc, prefix, override, out)
        spec = None
    # Keep checking what did validate, so that one run shows every problem.
    sysspec = spec.system if spec else _part(SystemSpec, data.get("system"))
    if sysspec is None:
        # The system itself is wrong (a misspelt key, say); the names it declares still let the
        # expressions, the sets and the plugins' own checks run, so one run shows every problem.
        raw = data.get("system") if isinstance(data.get("system"), dict) else {}
        states, dynamics = raw.get("states"), raw.get("dynamics")
        expressions = isinstance(states, dict) and isinstance(dynamics, dict) and "type" not in dynamics
        if expressions:
            _check_dynamics_keys(tuple(map(str, states)), dynamics, where, out)
        system = checks.provisional_system(raw, spec_dir)
        for kind, (ref, path) in _plugin_refs(spec, data, PluginRef(type="casadi")).items():
            if kind == "dynamics" and not (expressions and system and set(system.dynamics) == set(system.states)):
                continue
            if ref is not None:
                _plugin(kind, ref, path, where, spec_dir, system, registry, out)
        if system is not None:
            checks.check_set_texts(checks.raw_sets(data), system, where, out)
        return None
    system, grid, sample_grid, dyn_ref = _system(sysspec, spec, data, where, spec_dir, out)
    refs = _plugin_refs(spec, data, dyn_ref)
    choices = {}
    if dyn_ref.type == "casadi" and set(system.dynamics) != set(system.states):
        refs["dynamics"] = (None, None)  # already reported, state by state
    for kind, (ref, path) in refs.items():
        choices[kind] = _plugin(kind, ref, path, where, spec_dir, system, registry, out) if ref is not None else None
    if spec is None:
        checks.check_set_texts(checks.raw_sets(data), system, where, out)
        return None
    sources = _check_sets(spec, data, system, grid, where, spec_dir, registry, out)
    checks.check_analysis(spec, sample_grid, BYTES_PER_SAMPLE, where, out)
    for path, message in adaptive_issues(spec.analysis.sampling, grid, system.depends_on):
        out.add(where(path), message)
    checks.check_slices(spec, grid, where, out)
    if len(out.issues) > before or None in choices.values() or None in sources:
        return None
    note = _check_observation(choices["sensors"], choices["policies"], system, where, out)
    if len(out.issues) > before:
        return None
    return Variant(name, spec, system, grid, sample_grid, choices["dynamics"], choices["sensors"],
                   choices["policies"], choices["solvers"], tuple(sources), notes=(note,) if note else ())


def _check_observation(sensor: PluginChoice, policy: PluginChoice, system: System, where, out: _Collector) -> str | None:
    """One dummy observation of the sensor's declared shape through the policy (where the policy can
    do that without running untrusted code); a mismatch is an issue at policy.config."""
    declared = sensor.registration.cls.observation_shape(sensor.config, system)
    if declared is None:
        return None
    try:
        return policy.registration.cls.check_observation(policy.config, system, *declared)
    except UserError as exc:
        loc, message = _check_place(str(exc), ("policy", "config"), policy.registration.cls.Config)
        out.add(where(loc), message)
        return None


def _plugin_refs(spec: Spec | None, data: dict, dyn_ref: PluginRef) -> dict:
    analysis = data.get("analysis") if isinstance(data.get("analysis"), dict) else {}
    return {
        "dynamics": (dyn_ref, ("system", "dynamics")),
        "sensors": (spec.sensor if spec else _part(SensorRef, data.get("sensor", {"type": "state"})), ("sensor",)),
        "policies": (spec.policy if spec else _part(PluginRef, data.get("policy")), ("policy",)),
        "solvers": (spec.analysis.solver if spec else _part(PluginRef, analysis.get("solver", {"type": "levelset"})),
                    ("analysis", "solver")),
    }


def _part(model: type[BaseModel], raw: Any):
    try:
        return model.model_validate(raw)
    except ValidationError:
        return None


def _system(sysspec: SystemSpec, spec: Spec | None, data, where, spec_dir, out: _Collector):
    states, controls = tuple(sysspec.states), tuple(sysspec.controls)
    _check_names(sysspec, where, out)
    if isinstance(sysspec.dynamics, PluginRef):
        dyn_ref, expressions = sysspec.dynamics, {}
    else:
        dyn_ref, expressions = PluginRef(type="casadi"), {k: str(v) for k, v in sysspec.dynamics.items()}
        _check_dynamics_keys(states, expressions, where, out)
    sensor = spec.sensor if spec else _part(SensorRef, data.get("sensor", {"type": "state"}))
    depends = tuple(sensor.depends_on) if sensor and sensor.depends_on is not None else states
    if sensor and sensor.depends_on is not None and not sensor.depends_on:
        out.add(where(("sensor", "depends_on")), "name at least one state, or leave depends_on out for all of them",
                [], True)
        depends = states
    for i, s in enumerate(depends):
        if s not in states:
            out.add(where(("sensor", "depends_on", i)), f"{s!r} is not a state (states: {', '.join(states)})")
    if len(set(depends)) != len(depends):
        out.add(where(("sensor", "depends_on")), "a state is listed twice")
    depends = tuple(sorted(set(depends) & set(states), key=states.index))

    axes = tuple(Axis(n, s.range[0], s.range[1], s.points, s.periodic, s.unit, s.label) for n, s in sysspec.states.items())
    grid = Grid(axes)
    sample_points = spec.analysis.sample_points if spec else {}
    for n, p in sample_points.items():
        if n not in states:
            out.add(where(("analysis", "sample_points", n)), f"{n!r} is not a state")
        elif p < 2:
            out.add(where(("analysis", "sample_points", n)), "need at least 2 points", p, True)
    sample_grid = Grid(tuple(a.with_points(max(int(sample_points.get(a.name, a.points)), 2)) for a in axes))
    try:
        grid.check_fits(BYTES_PER_NODE)
    except UserError as exc:
        out.add(where(("system", "states")), str(exc))
    system = System(
        states=states,
        controls=controls,
        parameters=dict(sysspec.parameters),
        dynamics=expressions,
        spec_dir=spec_dir,
        units={n: s.unit for n, s in sysspec.states.items()},
        depends_on=depends,
    )
    return system, grid, sample_grid, dyn_ref


def _check_dynamics_keys(states: tuple[str, ...], expressions: Mapping, where, out: _Collector) -> None:
    for s in states:
        if s not in expressions:
            out.add(where(("system", "dynamics")), f"no dynamics for state {s!r} (write {s}: <expression>)")
    for s in expressions:
        if s not in states:
            out.add(where(("system", "dynamics", s)), f"{s!r} is not a state (states: {', '.join(states)})")


def _check_names(sysspec, where, out: _Collector) -> None:
    seen: dict[str, str] = {}
    for group in ("states", "controls", "parameters"):
        for n in getattr(sysspec, group):
            path = where(("system", group, n))
            if not n.isidentifier() or keyword.iskeyword(n):
                out.add(path, "names must be identifiers (letters, digits, _; not starting with a digit)", n, True)
            elif n in FUNCTIONS or n in CONSTANTS:
                out.add(path, f"{n!r} is the name of a built-in function or constant; pick another name")
            elif n in seen:
                out.add(path, f"{n!r} is already declared under system.{seen[n]}")
            seen.setdefault(n, group)


def _check_sets(spec: Spec, data: dict, system: System, grid: Grid, where, spec_dir, registry, out: _Collector) -> list:
    """Check every set; return the set-source choices of the obstacles, in order (None where one failed)."""
    kind = spec.analysis.type
    if kind in ("brt", "brs") and spec.failure is None:
        out.add(where(("failure",)), f"analysis type {kind} needs a failure set, e.g. failure: abs(px) >= 10")
    if kind == "brat" and spec.goal is None:
        out.add(where(("goal",)), "analysis type brat needs a goal set, e.g. goal: (x-1)**2 + (y-2)**2 <= 0.3**2")
    if kind != "brat" and (spec.goal is not None or spec.obstacles is not None):
        out.add(where(("goal",) if spec.goal is not None else ("obstacles",)),
                f"goal and obstacles are for analysis type brat, not {kind} (write goal: null or obstacles: null "
                "in a variant to drop the main spec's)")
    if kind == "brat" and spec.failure is not None:
        out.add(where(("failure",)), "analysis type brat takes goal and obstacles, not failure (write failure: null "
                "in a variant to drop the main spec's)")
    sources = []
    definitions = set_definitions(spec)
    before = len(out.issues)
    checks.check_set_texts(definitions, system, where, out)
    if len(out.issues) == before:
        checks.check_sets_on_grid(spec, definitions, system, grid, where, out)
    for key, item in definitions.items():
        if isinstance(item, SetSourceRef):
            raw = _at(data, key)
            config_path = key if SetSourceRef.is_shorthand(raw) else key + ("config",)
            sources.append(_plugin("set_sources", item, key, where, spec_dir, system, registry, out, config_path))
    return sources


def set_definitions(spec: Spec) -> dict[tuple, str | SetSourceRef]:
    """Every set in the spec (conditions, and set sources), keyed by its path, obstacles in order."""
    found: dict[tuple, str | SetSourceRef] = {}
    for name in ("failure", "goal"):
        if getattr(spec, name) is not None:
            found[(name,)] = getattr(spec, name)
    items = obstacle_items(spec.obstacles)
    for i, item in enumerate(items):
        found[("obstacles", i) if isinstance(spec.obstacles, list) else ("obstacles",)] = item
    return found


def _at(data: Any, path: tuple) -> Any:
    for part in path:
        data = data[part]
    return data


def _plugin(kind, ref: PluginRef, path, where, spec_dir, system, registry: Registry, out: _Collector,
            config_path: tuple | None = None):
    config_path = path + ("config",) if config_path is None else config_path
    try:
        registration = registry.get(kind, ref.type)
    except UserError as exc:
        out.add(where(path + ("type",)), str(exc), ref.type, True)
        return None
    try:
        config = registration.cls.Config.model_validate(ref.config, context={"spec_dir": spec_dir})
    except ValidationError as exc:
        for err in exc.errors(include_url=False):
            out.add(where(config_path + tuple(err["loc"])), _message(err), err.get("input"), err["type"] != "missing")
        return None
    if system is None:
        return None
    try:
        registration.cls.check(config, system)
    except ExpressionError as exc:
        loc = tuple(exc.where.split(".")) if exc.where else config_path
        out.add(where(loc), exc.problem, exc.text, True)
        return None
    except UserError as exc:
        loc, message = _check_place(str(exc), config_path, registration.cls.Config)
        out.add(where(loc), message)
        return None
    return PluginChoice(kind, registration, config)


def _check_place(message: str, config_path: tuple, config_cls) -> tuple[tuple, str]:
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

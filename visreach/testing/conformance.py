"""The conformance checks behind `visreach.testing`: one function per plugin kind.

Each `check_*` function runs the same sequence of named checks (see `CHECKS`) on one plugin class,
one config and one `System`, and raises `ConformanceError` (an AssertionError) at the first check
that fails, with a message that names the check, the plugin and what to change. It returns a
`Report` of the checks that passed.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import pickle
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np
from pydantic import BaseModel, ValidationError

from visreach.core.contracts import Action, Dynamics, Plugin, Policy, Sensor, Solver, System
from visreach.core.errors import UserError
from visreach.core.grid import Axis, Grid
from visreach.core.problem import Problem, Solution

UNKNOWN_KEY = "visreach_conformance_unknown_key"

CHECKS: dict[str, str] = {
    "class": "the class subclasses the kind's base class (Dynamics, Sensor, Policy, Solver), has a non-empty "
             "`name` and a pydantic `Config`; a policy's diagnostics_for(config) gives distinct names",
    "config": "the valid config is accepted; a config with an unknown key is refused (extra='forbid'); the "
              "validated config dumps to JSON; its JSON Schema builds; every field has a description",
    "check": "`check(config, system)` accepts the valid config, and every config in `invalid` is refused "
             "with a ValidationError or a UserError",
    "pickling": "the class, its validated config and the System survive pickle (workers are spawned and "
                "import the class by its module path)",
    "create": "the plugin is created from (config, system)",
    "shapes": "outputs have the batched shapes of the contract ([B, ...] for B inputs)",
    "dtypes": "outputs are numeric arrays (controls, derivatives and values floating point)",
    "finite": "controls, derivatives and values contain no NaN or infinity",
    "determinism": "the same input twice gives bit-identical output",
    "batching": "a batch cut in two gives the rows of the whole batch (within rtol/atol)",
    "empty batch": "a batch of zero states gives outputs of shape [0, ...] and does not raise",
    "spawn": "created in a freshly spawned worker process, the plugin gives bit-identical output, and "
             "close() runs there",
    "close": "close() runs, and a second close() does not raise",
    "registration": "check_registered only: the registry finds the class under its kind and name through "
                    "the given entry point, which loaded without errors",
    "semantics": "solver only: the solution has the grid's shape, a time within the horizon, a known stop "
                 "reason, the requested snapshots, progress within [0, horizon], and (brt) a tube that "
                 "contains the failure set",
}


class ConformanceError(AssertionError):
    """A plugin failed one of the conformance checks; `check` names which one."""

    def __init__(self, check: str, plugin: str, detail: str):
        self.check = check
        self.plugin = plugin
        self.detail = detail
        super().__init__(f"{plugin} failed the {check!r} check: {detail}")


@dataclass
class Report:
    """What a `check_*` call verified."""

    plugin: str
    kind: str
    passed: list[str] = field(default_factory=list)
    skipped: dict[str, str] = field(default_factory=dict)

    def __str__(self) -> str:
        text = f"{self.plugin}: passed {', '.join(self.passed)}"
        if self.skipped:
            text += "; skipped " + ", ".join(f"{k} ({v})" for k, v in self.skipped.items())
        return text


# --- helpers for building inputs -------------------------------------------------------------


def make_system(
    states: Sequence[str] = ("x",),
    controls: Sequence[str] = ("u",),
    parameters: Mapping[str, float] | None = None,
    dynamics: Mapping[str, str] | None = None,
    spec_dir: str | Path | None = None,
    units: Mapping[str, str] | None = None,
    depends_on: Sequence[str] | None = None,
) -> System:
    """A `System` as the spec loader builds it. `depends_on` defaults to every state; `spec_dir`
    (where a config's relative paths resolve) to the current folder."""
    states = tuple(states)
    depends = tuple(depends_on) if depends_on is not None else states
    unknown = [d for d in depends if d not in states]
    if unknown:
        raise ValueError(f"depends_on names {unknown}, which are not states {list(states)}")
    return System(
        states=states,
        controls=tuple(controls),
        parameters=dict(parameters or {}),
        dynamics=dict(dynamics or {}),
        spec_dir=Path(spec_dir if spec_dir is not None else Path.cwd()).resolve(),
        units=dict(units or {}),
        depends_on=tuple(sorted(set(depends), key=states.index)),
    )


def grid_states(ranges: Mapping[str, tuple[float, float]], points: int | Mapping[str, int] = 3) -> np.ndarray:
    """Every node of a small grid over `ranges` (in their order), as float64 [B, len(ranges)]."""
    axes = []
    for name, (lo, hi) in ranges.items():
        n = points if isinstance(points, int) else points[name]
        axes.append(Axis(name, float(lo), float(hi), int(n)))
    return Grid(tuple(axes)).states()


def make_problem(mode: str = "brt", points: int = 31, horizon: float = 0.5,
                 output_times: Sequence[float] = (0.25,)) -> Problem:
    """A small 2-D problem over states (x, y) in [-1, 1]^2: rotation f = (-y, x) plus a drift in x.

    brt/brs: the failure set is the disc of radius 0.25 around (0.5, 0); brat: that disc is the
    goal and a disc of radius 0.2 around (-0.5, 0) the obstacle. Solve it with the System of
    `make_system(states=("x", "y"), controls=())`.
    """
    axis = lambda n: Axis(n, -1.0, 1.0, points)  # noqa: E731
    grid = Grid((axis("x"), axis("y")))
    x, y = np.meshgrid(*grid.coordinates, indexing="ij")
    f = np.stack([-y + 0.3, x], axis=-1)
    disc = np.hypot(x - 0.5, y) - 0.25
    obstacle = np.hypot(x + 0.5, y) - 0.2 if mode == "brat" else None
    return Problem(grid=grid, field=f, mode=mode, target=disc, horizon=float(horizon), obstacle=obstacle,
                   output_times=tuple(float(t) for t in output_times))


# --- the checks --------------------------------------------------------------------------------


def check_sensor(cls: type, config: Mapping | None, system: System, states: Any, *,
                 invalid: Iterable[Mapping] = (), instance: Sensor | None = None, spawn: bool = True,
                 descriptions: bool = True, rtol: float = 1e-5, atol: float = 1e-8,
                 timeout: float = 600.0) -> Report:
    """Check a Sensor class. `states`: sample states [B, k] (B >= 2) over `system.depends_on`.

    `instance`: an already-created sensor built from the same config, used instead of creating one
    (for slow plugins); the kit then leaves closing it to you, and checks close() in the spawned
    worker only.
    """
    states = _states(states, len(system.depends_on or system.states), "states", "system.depends_on")
    return _Run("sensors", cls, config, system, {"states": states}, invalid, instance, spawn, descriptions,
                rtol, atol, timeout).go()


def check_policy(cls: type, config: Mapping | None, system: System, states: Any, observations: Any = None, *,
                 invalid: Iterable[Mapping] = (), instance: Policy | None = None, spawn: bool = True,
                 descriptions: bool = True, rtol: float = 1e-5, atol: float = 1e-8,
                 timeout: float = 600.0) -> Report:
    """Check a Policy class. `states`: true states [B, n] (B >= 2); `observations`: what the sensor
    gives at them, [B, ...] (default: the `depends_on` columns of `states`, as the `state` sensor
    observes them)."""
    states = _states(states, len(system.states), "states", "system.states")
    if observations is None:
        cols = [system.states.index(s) for s in (system.depends_on or system.states)]
        observations = states[:, cols].copy()
    observations = np.asarray(observations)
    if observations.ndim < 1 or observations.shape[0] != states.shape[0]:
        raise ValueError(f"observations must be [B, ...] with B = {states.shape[0]} (one per state), "
                         f"got shape {observations.shape}")
    return _Run("policies", cls, config, system, {"observations": observations, "states": states}, invalid,
                instance, spawn, descriptions, rtol, atol, timeout).go()


def check_dynamics(cls: type, config: Mapping | None, system: System, states: Any, controls: Any = None, *,
                   invalid: Iterable[Mapping] = (), instance: Dynamics | None = None, spawn: bool = True,
                   descriptions: bool = True, rtol: float = 1e-5, atol: float = 1e-8,
                   timeout: float = 600.0) -> Report:
    """Check a Dynamics class. `states`: [B, n] (B >= 2); `controls`: [B, m] (default zeros)."""
    states = _states(states, len(system.states), "states", "system.states")
    if controls is None:
        controls = np.zeros((states.shape[0], len(system.controls)))
    controls = _states(controls, len(system.controls), "controls", "system.controls", rows=states.shape[0])
    return _Run("dynamics", cls, config, system, {"states": states, "controls": controls}, invalid, instance,
                spawn, descriptions, rtol, atol, timeout).go()


def check_solver(cls: type, config: Mapping | None, system: System | None = None, problem: Problem | None = None, *,
                 invalid: Iterable[Mapping] = (), instance: Solver | None = None, spawn: bool = True,
                 descriptions: bool = True, timeout: float = 600.0) -> Report:
    """Check a Solver class on `problem` (default `make_problem()`, whose System is the default here)."""
    problem = problem if problem is not None else make_problem()
    system = system if system is not None else make_system(states=problem.grid.names, controls=())
    return _Run("solvers", cls, config, system, {"problem": problem}, invalid, instance, spawn, descriptions,
                0.0, 0.0, timeout).go()


def check_plugin(cls: type, config: Mapping | None, system: System | None = None, *args, **kwargs) -> Report:
    """Dispatch on the class's kind to check_sensor / check_policy / check_dynamics / check_solver."""
    for base, fn in ((Sensor, check_sensor), (Policy, check_policy), (Dynamics, check_dynamics), (Solver, check_solver)):
        if isinstance(cls, type) and issubclass(cls, base):
            return fn(cls, config, system, *args, **kwargs)
    raise ConformanceError("class", repr(cls), "not a subclass of Dynamics, Sensor, Policy or Solver")


def check_registered(cls: type, entry_point: str | None = None) -> None:
    """The class is what the registry finds under its kind and name, with only the entry point
    `entry_point` enabled (None: the built-ins only), and that entry point loaded without errors."""
    from visreach.core.registry import build_registry

    kind = _kind_of(cls)
    label = _label(cls)
    saved = os.environ.get("VISREACH_PLUGINS")
    os.environ["VISREACH_PLUGINS"] = entry_point or ""
    try:
        registry = build_registry()
    finally:
        if saved is None:
            os.environ.pop("VISREACH_PLUGINS", None)
        else:
            os.environ["VISREACH_PLUGINS"] = saved
    broken = [b for b in registry.broken if entry_point and repr(entry_point) in b]
    if broken:
        raise ConformanceError("registration", label, "; ".join(broken))
    try:
        reg = registry.get(kind, cls.name)
    except UserError as exc:
        where = f"the entry point {entry_point!r}" if entry_point else "the built-ins"
        raise ConformanceError("registration", label, f"not registered through {where}: {exc}. Is the "
                               "package installed (pip install -e .) with [project.entry-points.visreach] in "
                               "its pyproject.toml, and does its hookimpl call register(cls)?") from None
    if reg.cls is not cls:
        raise ConformanceError("registration", label, f"the registry's {kind} {cls.name!r} is {reg.qualname}, "
                               f"not {cls.__module__}.{cls.__qualname__}")


# --- the engine of the checks ---------------------------------------------------------------------

BASES = {"sensors": Sensor, "policies": Policy, "dynamics": Dynamics, "solvers": Solver}


def _kind_of(cls) -> str:
    for kind, base in BASES.items():
        if isinstance(cls, type) and issubclass(cls, base):
            return kind
    raise ConformanceError("class", repr(cls), "not a subclass of Dynamics, Sensor, Policy or Solver")


def _label(cls) -> str:
    name = getattr(cls, "name", None)
    qual = f"{getattr(cls, '__module__', '?')}.{getattr(cls, '__qualname__', repr(cls))}"
    return f"{qual} ({name!r})" if isinstance(name, str) else qual


def _states(values, columns: int, what: str, named: str, rows: int | None = None) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != columns:
        raise ValueError(f"{what} must be [B, {columns}] (one column per entry of {named}), got shape {arr.shape}")
    if rows is None and arr.shape[0] < 2:
        raise ValueError(f"give at least 2 sample {what} (the batching check cuts the batch in two)")
    if rows is not None and arr.shape[0] != rows:
        raise ValueError(f"{what} must have {rows} rows, one per state; got {arr.shape[0]}")
    return arr


class _Run:
    def __init__(self, kind, cls, config, system, inputs, invalid, instance, spawn, descriptions, rtol, atol, timeout):
        self.kind, self.cls, self.system, self.inputs = kind, cls, system, inputs
        self.raw = dict(config or {})
        self.invalid = list(invalid)
        self.instance, self.spawn, self.descriptions = instance, spawn, descriptions
        self.rtol, self.atol, self.timeout = rtol, atol, timeout
        self.label = _label(cls)
        self.report = Report(self.label, kind)

    def fail(self, check: str, detail: str):
        raise ConformanceError(check, self.label, detail)

    def ok(self, check: str) -> None:
        if check not in self.report.passed:
            self.report.passed.append(check)

    def go(self) -> Report:
        self.check_class()
        model = self.check_config()
        if self.kind == "policies":
            self.check_diagnostics_for(model)
        self.check_check(model)
        self.check_pickling(model)
        plugin, own = self.create(model)
        try:
            first = self.call(plugin, self.inputs, "shapes")
            self.check_outputs(first, plugin)
            again = self.call(plugin, self.inputs, "determinism")
            self.same("determinism", first, again, "the same input gave different output on the second call")
            self.ok("determinism")
            if self.kind != "solvers":
                self.check_batching(plugin, first)
                self.check_empty(plugin, first)
            else:
                self.report.skipped["batching"] = self.report.skipped["empty batch"] = "not batched"
            if self.spawn:
                self.check_spawn(model, first)
            else:
                self.report.skipped["spawn"] = "spawn=False"
        finally:
            if own:
                self.check_close(plugin)
        if "close" not in self.report.passed:
            self.report.skipped["close"] = "instance given: close it yourself"
        return self.report

    # -- class and config -------------------------------------------------------------------

    def check_class(self) -> None:
        base = BASES[self.kind]
        if not (isinstance(self.cls, type) and issubclass(self.cls, base)):
            self.fail("class", f"not a subclass of visreach.core.contracts.{base.__name__}")
        name = getattr(self.cls, "name", None)
        if not isinstance(name, str) or not name:
            self.fail("class", "no `name`: set a class attribute name = 'my-plugin' (the spec's `type`)")
        config_cls = getattr(self.cls, "Config", None)
        if not (isinstance(config_cls, type) and issubclass(config_cls, BaseModel)):
            self.fail("class", "`Config` must be a pydantic BaseModel subclass")
        if self.kind == "policies":
            diag = getattr(self.cls, "diagnostics", ())
            if not (isinstance(diag, tuple) and all(isinstance(d, str) and d for d in diag)):
                self.fail("class", f"`diagnostics` must be a tuple of names, got {diag!r}")
        self.ok("class")

    def check_diagnostics_for(self, model: BaseModel) -> None:
        try:
            names = declared_diagnostics(self.cls, model)
        except Exception as exc:  # noqa: BLE001
            self.fail("class", f"diagnostics_for(config) raised {type(exc).__name__}: {exc}")
        if not all(isinstance(d, str) and d for d in names) or len(set(names)) != len(names):
            self.fail("class", f"diagnostics_for(config) must give distinct non-empty names, got {names!r}")

    def validate(self, raw: Mapping) -> BaseModel:
        return self.cls.Config.model_validate(raw, context={"spec_dir": self.system.spec_dir})

    def check_config(self) -> BaseModel:
        try:
            model = self.validate(self.raw)
        except ValidationError as exc:
            self.fail("config", f"the valid config {self.raw!r} was refused:\n{exc}")
        try:
            self.validate({**self.raw, UNKNOWN_KEY: 1})
        except ValidationError as exc:
            if not any(e["type"] == "extra_forbidden" for e in exc.errors()):
                self.fail("config", f"an unknown key was refused, but not as an unknown key: {exc}")
        else:
            self.fail("config", f"a config with the unknown key {UNKNOWN_KEY!r} was accepted; give the Config "
                      "model_config = ConfigDict(extra='forbid') so that a misspelt key in a spec is an error")
        try:
            json.dumps(model.model_dump(mode="json"))
        except Exception as exc:  # noqa: BLE001
            self.fail("config", f"the validated config does not dump to JSON ({exc}); the field store hashes "
                      "config.model_dump(mode='json') to key the sampled field")
        try:
            self.cls.Config.model_json_schema()
        except Exception as exc:  # noqa: BLE001
            self.fail("config", f"Config.model_json_schema() failed ({exc}); `visreach schema` needs it")
        if self.descriptions:
            bare = [n for n, f in self.cls.Config.model_fields.items() if not f.description]
            if bare:
                self.fail("config", f"fields without a description: {', '.join(bare)}; write "
                          "Field(default, description='...'): descriptions are the documentation of the "
                          "key in `visreach schema` and editors")
        self.ok("config")
        return model

    def check_check(self, model: BaseModel) -> None:
        try:
            self.cls.check(model, self.system)
        except Exception as exc:  # noqa: BLE001
            self.fail("check", f"check(config, system) refused the valid config: {type(exc).__name__}: {exc}")
        for raw in self.invalid:
            try:
                bad = self.validate(raw)
            except ValidationError:
                continue
            except Exception as exc:  # noqa: BLE001
                self.fail("check", f"validating the invalid config {raw!r} raised {type(exc).__name__}: {exc} "
                          "instead of a ValidationError (raise ValueError inside validators)")
            try:
                self.cls.check(bad, self.system)
            except UserError:
                continue
            except Exception as exc:  # noqa: BLE001
                self.fail("check", f"check() refused the invalid config {raw!r} with {type(exc).__name__}: {exc}; "
                          "raise visreach.core.errors.UserError so that `visreach validate` shows it as a "
                          "problem of the spec, with its place")
            self.fail("check", f"the invalid config {raw!r} was accepted by both Config and check()")
        self.ok("check")

    def check_pickling(self, model: BaseModel) -> None:
        what = "the class"
        try:
            if pickle.loads(pickle.dumps(self.cls)) is not self.cls:
                self.fail("pickling", "the class does not unpickle to itself")
            what = "the validated config"
            again = pickle.loads(pickle.dumps(model))
            if again != model:
                self.fail("pickling", "the validated config unpickles to a different value")
            what = "the System"
            pickle.loads(pickle.dumps(self.system))
            what = "the sample inputs"
            pickle.dumps(self.inputs)
        except ConformanceError:
            raise
        except Exception as exc:  # noqa: BLE001
            self.fail("pickling", f"{what} cannot be pickled ({type(exc).__name__}: {exc}); sampling workers are "
                      "started with 'spawn' and import plugin classes by module path, so define the class "
                      "(and any type its config holds) at the top level of an importable module")
        self.ok("pickling")

    def create(self, model: BaseModel):
        if self.instance is not None:
            if not isinstance(self.instance, self.cls):
                raise ValueError(f"instance is a {type(self.instance).__name__}, not a {self.cls.__name__}")
            self.ok("create")
            return self.instance, False
        try:
            plugin = self.cls(model, self.system)
        except Exception as exc:  # noqa: BLE001
            self.fail("create", f"{self.cls.__name__}(config, system) raised {type(exc).__name__}: {exc}")
        self.ok("create")
        return plugin, True

    # -- running ------------------------------------------------------------------------------

    def call(self, plugin, inputs, check: str) -> dict:
        try:
            if self.kind == "solvers":
                return run_plugin(self.kind, plugin, inputs)
            with _one_torch_thread():
                return run_plugin(self.kind, plugin, inputs)
        except ConformanceError:
            raise
        except _ContractError as exc:
            self.fail("shapes", str(exc))
        except Exception as exc:  # noqa: BLE001
            self.fail(check, f"{_method(self.kind)} raised {type(exc).__name__}: {exc}")

    def check_outputs(self, out: dict, plugin) -> None:
        if self.kind == "solvers":
            return self.check_solution(out, plugin)
        n = _rows(self.inputs)
        for key, value in out.items():
            if not isinstance(value, np.ndarray):
                self.fail("dtypes", f"{key} is a {type(value).__name__}, not a numpy array")
            if value.ndim < 1 or value.shape[0] != n:
                self.fail("shapes", f"{key} has shape {value.shape} for a batch of {n}; expected [{n}, ...]")
            if value.dtype.kind not in "biuf":
                self.fail("dtypes", f"{key} has dtype {value.dtype}; give a numeric array")
        s = self.system
        expect = {}
        if self.kind == "policies":
            expect["controls"] = (n, len(s.controls))
            for name in declared_diagnostics(self.cls, plugin.config):
                expect[f"diagnostics/{name}"] = (n,)
        elif self.kind == "dynamics":
            expect["derivatives"] = (n, len(s.states))
        for key, shape in expect.items():
            if out[key].shape != shape:
                self.fail("shapes", f"{key} has shape {out[key].shape}; expected {list(shape)}")
        self.ok("shapes")
        for key in ("controls", "derivatives"):
            if key in out and out[key].dtype.kind != "f":
                self.fail("dtypes", f"{key} has dtype {out[key].dtype}; give floating point (float64)")
        self.ok("dtypes")
        for key in ("controls", "derivatives"):
            if key in out and not np.isfinite(out[key]).all():
                bad = np.flatnonzero(~np.isfinite(out[key]).all(axis=-1))
                self.fail("finite", f"{key} has NaN or infinity at sample row(s) {bad[:5].tolist()}; the engine "
                          "stops a run at the first such state")
        self.ok("finite")

    def check_solution(self, out: dict, plugin) -> None:
        problem: Problem = self.inputs["problem"]
        value = out["value"]
        if value.shape != problem.grid.shape:
            self.fail("shapes", f"value has shape {value.shape}; expected the grid's {problem.grid.shape}")
        for t in problem.output_times:
            hit = [k for k in out if k.startswith("snapshots/") and math.isclose(float(k[10:]), t, abs_tol=1e-9)]
            if not hit:
                self.fail("semantics", f"no snapshot at output time {t} (snapshots: "
                          f"{sorted(k[10:] for k in out if k.startswith('snapshots/'))})")
            if out[hit[0]].shape != problem.grid.shape:
                self.fail("shapes", f"the snapshot at t={t} has shape {out[hit[0]].shape}")
        self.ok("shapes")
        if value.dtype.kind != "f":
            self.fail("dtypes", f"value has dtype {value.dtype}; give floating point")
        self.ok("dtypes")
        if not np.isfinite(value).all():
            self.fail("finite", f"value has {int((~np.isfinite(value)).sum())} non-finite node(s)")
        self.ok("finite")
        time, steps, reason = float(out["time"]), int(out["steps"]), str(out["stop_reason"])
        h = problem.horizon
        if reason not in ("horizon", "converged"):
            self.fail("semantics", f"stop_reason is {reason!r}; expected 'horizon' or 'converged'")
        if not 0 <= time <= h * (1 + 1e-9) + 1e-12:
            self.fail("semantics", f"time reached {time} lies outside [0, horizon={h}]")
        if reason == "horizon" and not math.isclose(time, h, rel_tol=1e-6, abs_tol=1e-9):
            self.fail("semantics", f"stop_reason 'horizon' but time reached is {time}, not {h}")
        if steps < 0:
            self.fail("semantics", f"steps is {steps}")
        progress = out["progress"]
        if progress.size and (np.any(np.diff(progress) < -1e-12) or progress.min() < -1e-12 or progress.max() > h * (1 + 1e-9)):
            self.fail("semantics", f"progress(t) was called with {progress.tolist()[:8]}...; t must grow "
                      f"within [0, {h}]")
        if problem.mode in ("brt",):
            failing = out["failing"].astype(bool)
            inside = problem.target <= 0
            if not failing[inside].all():
                self.fail("semantics", f"the tube misses {int((inside & ~failing).sum())} node(s) of the failure "
                          "set itself; a brt's value must stay <= the target level function")
        self.ok("semantics")

    def same(self, check: str, a: dict, b: dict, what: str) -> None:
        for key in a:
            if key == "progress":
                continue
            if key not in b:
                self.fail(check, f"{what}: {key} is missing")
            diff = _difference(a[key], b[key])
            if diff:
                self.fail(check, f"{what}: {key} {diff}")
        extra = set(b) - set(a)
        if extra:
            self.fail(check, f"{what}: extra outputs {sorted(extra)}")

    def check_batching(self, plugin, whole: dict) -> None:
        n = _rows(self.inputs)
        h = n // 2
        parts = [self.call(plugin, _slice(self.inputs, sl), "batching") for sl in (slice(0, h), slice(h, n))]
        for key, value in whole.items():
            try:
                joined = np.concatenate([p[key] for p in parts], axis=0)
            except (KeyError, ValueError) as exc:
                self.fail("batching", f"{key} from two half batches cannot be joined ({exc})")
            if joined.shape != value.shape:
                self.fail("batching", f"{key}: half batches give shape {joined.shape} joined, the whole {value.shape}")
            if value.dtype.kind in "biu" and joined.dtype.kind in "biu":
                bad = joined != value
            else:
                bad = ~np.isclose(joined.astype(np.float64), value.astype(np.float64), rtol=self.rtol,
                                  atol=self.atol, equal_nan=True)
            if bad.any():
                row = int(np.argwhere(bad)[0][0])
                self.fail("batching", f"{key}: row {row} differs when the batch of {n} is cut into {h} + {n - h}; "
                          "each row must depend on its own input only (the engine cuts the grid into batches "
                          "of any size)")
        self.ok("batching")

    def check_empty(self, plugin, whole: dict) -> None:
        out = self.call(plugin, _slice(self.inputs, slice(0, 0)), "empty batch")
        for key, value in whole.items():
            got = out.get(key)
            if got is None:
                self.fail("empty batch", f"{key} is missing for an empty batch")
            if got.shape != (0,) + value.shape[1:]:
                self.fail("empty batch", f"{key} has shape {got.shape} for an empty batch; expected "
                          f"{(0,) + value.shape[1:]}")
        self.ok("empty batch")

    def check_spawn(self, model: BaseModel, first: dict) -> None:
        ctx = mp.get_context("spawn")
        try:
            with ProcessPoolExecutor(1, mp_context=ctx) as pool:
                future = pool.submit(_spawned, self.kind, self.cls, model, self.system, self.inputs)
                out, close_error = future.result(timeout=self.timeout)
        except ConformanceError:
            raise
        except Exception as exc:  # noqa: BLE001
            self.fail("spawn", f"in a spawned worker process: {type(exc).__name__}: {exc} (workers import the "
                      "class by its module path and build it from the pickled config and System; anything the "
                      "plugin needs must come from those, not from state set up in the main process)")
        self.same("spawn", first, out, "a spawned worker gave other output than this process")
        self.ok("spawn")
        if close_error:
            self.fail("close", close_error)
        self.ok("close")

    def check_close(self, plugin) -> None:
        for attempt in ("close()", "a second close()"):
            try:
                plugin.close()
            except Exception as exc:  # noqa: BLE001
                self.fail("close", f"{attempt} raised {type(exc).__name__}: {exc}")
        self.ok("close")


class _one_torch_thread:
    """Run as the engine's sampling does: torch (when imported) on one thread."""

    def __enter__(self):
        import sys

        self.torch = sys.modules.get("torch")
        self.before = self.torch.get_num_threads() if self.torch else None
        if self.torch:
            self.torch.set_num_threads(1)

    def __exit__(self, *exc):
        if self.torch and self.before:
            self.torch.set_num_threads(self.before)


class _ContractError(Exception):
    """An output of the wrong type or shape, found while running the plugin."""


def _method(kind: str) -> str:
    return {"sensors": "observe()", "policies": "encode()/act()", "dynamics": "f()", "solvers": "solve()"}[kind]


def _rows(inputs: dict) -> int:
    return int(inputs["states"].shape[0])


def _slice(inputs: dict, sl: slice) -> dict:
    return {k: v[sl] for k, v in inputs.items()}


def _difference(a: Any, b: Any) -> str:
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape:
        return f"has shape {a.shape}, then {b.shape}"
    if a.dtype != b.dtype:
        return f"has dtype {a.dtype}, then {b.dtype}"
    if np.ascontiguousarray(a).tobytes() == np.ascontiguousarray(b).tobytes():
        return ""
    if a.dtype.kind in "biuf":
        d = np.abs(a.astype(np.float64) - b.astype(np.float64))
        d = np.where(np.isnan(d), np.inf, d)
        idx = np.unravel_index(int(np.argmax(d)), d.shape) if d.ndim else ()
        return f"is not bit-identical (largest difference {float(d.max()):.3g} at index {tuple(map(int, idx))})"
    return "is not identical"


def run_plugin(kind: str, plugin: Plugin, inputs: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """Run a plugin as the engine does and return its outputs as named arrays."""
    if kind == "sensors":
        return {"observations": _array(plugin.observe(inputs["states"]), "observe() returned")}
    if kind == "policies":
        features = plugin.encode(inputs["observations"])
        features = _array(features, "encode() returned")
        action = plugin.act(features, inputs["states"])
        if not isinstance(action, Action):
            raise _ContractError(f"act() returned a {type(action).__name__}; return "
                                 "visreach.core.contracts.Action(controls, diagnostics)")
        out = {"features": features, "controls": _array(action.controls, "act() returned controls that are")}
        declared = declared_diagnostics(type(plugin), plugin.config)
        if set(action.diagnostics) != set(declared):
            raise _ContractError(f"act() returned diagnostics {sorted(action.diagnostics)}, but the class declares "
                                 f"{declared} for this config (diagnostics_for(config), by default the class "
                                 "attribute `diagnostics`); the engine sizes its store from that before any "
                                 "policy exists, so they must match exactly")
        for name, value in action.diagnostics.items():
            out[f"diagnostics/{name}"] = _array(value, f"the diagnostic {name!r} is")
        return out
    if kind == "dynamics":
        return {"derivatives": _array(plugin.f(inputs["states"], inputs["controls"]), "f() returned")}
    if kind == "solvers":
        problem: Problem = inputs["problem"]
        seen: list[float] = []
        solution = plugin.solve(problem, seen.append) if inputs.get("progress", True) else plugin.solve(problem)
        if not isinstance(solution, Solution):
            raise _ContractError(f"solve() returned a {type(solution).__name__}, not a visreach.core.problem.Solution")
        out = {"value": _array(solution.value, "the solution's value is"),
               "failing": np.asarray(solution.failing(problem.mode)),
               "time": np.asarray(float(solution.time)), "steps": np.asarray(int(solution.steps)),
               "stop_reason": np.asarray(str(solution.stop_reason)),
               "progress": np.asarray(seen, dtype=np.float64)}
        for t, snap in solution.snapshots.items():
            out[f"snapshots/{float(t)!r}"] = _array(snap, f"the snapshot at t={t} is")
        return out
    raise ValueError(kind)


def declared_diagnostics(cls: type, config: BaseModel) -> tuple[str, ...]:
    """The diagnostics a policy class declares for a config, as the engine reads them."""
    fn = getattr(cls, "diagnostics_for", None)
    return tuple(fn(config)) if fn is not None else tuple(getattr(cls, "diagnostics", ()))


def _array(value: Any, what: str) -> np.ndarray:
    if not isinstance(value, np.ndarray):
        raise _ContractError(f"{what} a {type(value).__name__}; give a numpy array")
    return value


def _spawned(kind: str, cls: type, config: BaseModel, system: System, inputs: dict) -> tuple[dict, str]:
    """In a fresh worker process, set up as the engine's sampling workers are (one OpenMP and torch
    thread; solvers keep their threads, as they run in the main process): build the plugin, run it
    once, close it twice. Returns the outputs and what went wrong closing it ('' when nothing did)."""
    import sys

    if kind != "solvers":
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        if "torch" in sys.modules:
            sys.modules["torch"].set_num_threads(1)
    plugin = cls(config, system)
    try:
        out = run_plugin(kind, plugin, inputs)
    except BaseException:
        plugin.close()
        raise
    for attempt in ("close()", "a second close()"):
        try:
            plugin.close()
        except Exception as exc:  # noqa: BLE001
            return out, f"{attempt} in the spawned worker raised {type(exc).__name__}: {exc}"
    return out, ""


__all__ = [
    "CHECKS", "ConformanceError", "Report", "UNKNOWN_KEY", "check_dynamics", "check_plugin", "check_policy",
    "check_registered", "check_sensor", "check_solver", "grid_states", "make_problem", "make_system", "run_plugin",
]

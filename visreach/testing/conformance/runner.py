"""The engine of the conformance checks: the sequence every plugin kind runs (class, config,
check, pickling, create, shapes, determinism, batching, empty batch, spawn, close), with what is
particular to a kind (how to run it, what its outputs must look like) in a `Kind`."""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import pickle
from concurrent.futures import ProcessPoolExecutor
from typing import Any, Iterable, Mapping

import numpy as np
from pydantic import BaseModel, ValidationError

from visreach.core.contracts import KINDS, Plugin, System
from visreach.core.errors import UserError

from .report import UNKNOWN_KEY, ConformanceError, Report


class ContractError(Exception):
    """An output of the wrong type or shape, found while running the plugin."""


def as_array(value: Any, what: str) -> np.ndarray:
    if not isinstance(value, np.ndarray):
        raise ContractError(f"{what} a {type(value).__name__}; give a numpy array")
    return value


class Kind:
    """What the checks need to know about one plugin kind (a key of `contracts.KINDS`)."""

    name: str = ""
    method: str = ""  # the call that runs it, named in errors
    batched = True  # whether its inputs are batches of states, cut in two by the batching check
    floating: tuple[str, ...] = ()  # outputs that must be finite floating point

    @property
    def base(self) -> type[Plugin]:
        return KINDS[self.name]

    def run(self, plugin, inputs: Mapping[str, Any]) -> dict[str, np.ndarray]:
        """Run the plugin as the engine does; its outputs as named arrays."""
        raise NotImplementedError

    def expected(self, cls, plugin, system: System, n: int) -> dict[str, tuple[int, ...]]:
        """The exact shapes some outputs must have for a batch of n."""
        return {}

    def check_class(self, run: "Run") -> None:
        """Checks of the class particular to this kind."""

    def check_config(self, run: "Run", model: BaseModel) -> None:
        """Checks of the validated config particular to this kind."""

    def check_outputs(self, run: "Run", out: dict, plugin) -> None:
        n = rows(run.inputs)
        for key, value in out.items():
            if not isinstance(value, np.ndarray):
                run.fail("dtypes", f"{key} is a {type(value).__name__}, not a numpy array")
            if value.ndim < 1 or value.shape[0] != n:
                run.fail("shapes", f"{key} has shape {value.shape} for a batch of {n}; expected [{n}, ...]")
            if value.dtype.kind not in "biuf":
                run.fail("dtypes", f"{key} has dtype {value.dtype}; give a numeric array")
        for key, shape in self.expected(run.cls, plugin, run.system, n).items():
            if out[key].shape != shape:
                run.fail("shapes", f"{key} has shape {out[key].shape}; expected {list(shape)}")
        run.ok("shapes")
        for key in self.floating:
            if key in out and out[key].dtype.kind != "f":
                run.fail("dtypes", f"{key} has dtype {out[key].dtype}; give floating point (float64)")
        run.ok("dtypes")
        for key in self.floating:
            if key in out and not np.isfinite(out[key]).all():
                bad = np.flatnonzero(~np.isfinite(out[key]).all(axis=-1))
                run.fail("finite", f"{key} has NaN or infinity at sample row(s) {bad[:5].tolist()}; the engine "
                         "stops a run at the first such state")
        run.ok("finite")


def label(cls) -> str:
    name = getattr(cls, "name", None)
    qual = f"{getattr(cls, '__module__', '?')}.{getattr(cls, '__qualname__', repr(cls))}"
    return f"{qual} ({name!r})" if isinstance(name, str) else qual


def rows(inputs: dict) -> int:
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


def _differ(a: np.ndarray, b: np.ndarray, rtol: float, atol: float) -> np.ndarray:
    """Where `a` and `b` differ by more than rounding: atol + rtol times the largest magnitude of
    that output (that column) in the batch. A float32 network run on batches of other sizes may take
    other kernels, which round differently; the error is relative to the magnitude of the terms it
    sums, not to its result, which can cancel to near zero (an output near 0 of weights times
    states near 100 differs by 1e-6 where it differs at all). A row that depends on other rows differs
    by a fraction of the output's scale."""
    scale = np.nanmax(np.abs(np.where(np.isfinite(b), b, np.nan)), axis=0, keepdims=True, initial=0.0) if len(b) else 0.0
    same_nan = np.isnan(a) & np.isnan(b)
    with np.errstate(invalid="ignore"):
        close = np.abs(a - b) <= atol + rtol * scale
    return ~(close | same_nan | (a == b))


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


class Run:
    """One conformance run: a plugin class of `kind`, a config, a System and sample inputs."""

    def __init__(self, kind: Kind, cls, config: Mapping | None, system: System, inputs: dict,
                 invalid: Iterable[Mapping], instance, spawn: bool, descriptions: bool, rtol: float, atol: float,
                 timeout: float):
        self.kind, self.cls, self.system, self.inputs = kind, cls, system, inputs
        self.raw = dict(config or {})
        self.invalid = list(invalid)
        self.instance, self.spawn, self.descriptions = instance, spawn, descriptions
        self.rtol, self.atol, self.timeout = rtol, atol, timeout
        self.label = label(cls)
        self.report = Report(self.label, kind.name)

    def fail(self, check: str, detail: str):
        raise ConformanceError(check, self.label, detail)

    def ok(self, check: str) -> None:
        if check not in self.report.passed:
            self.report.passed.append(check)

    def go(self) -> Report:
        self.check_class()
        model = self.check_config()
        self.kind.check_config(self, model)
        self.check_check(model)
        self.check_pickling(model)
        plugin, own = self.create(model)
        try:
            first = self.call(plugin, self.inputs, "shapes")
            self.kind.check_outputs(self, first, plugin)
            again = self.call(plugin, self.inputs, "determinism")
            self.same("determinism", first, again, "the same input gave different output on the second call")
            self.ok("determinism")
            if self.kind.batched:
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
        base = self.kind.base
        if not (isinstance(self.cls, type) and issubclass(self.cls, base)):
            self.fail("class", f"not a subclass of visreach.core.contracts.{base.__name__}")
        name = getattr(self.cls, "name", None)
        if not isinstance(name, str) or not name:
            self.fail("class", "no `name`: set a class attribute name = 'my-plugin' (the spec's `type`)")
        config_cls = getattr(self.cls, "Config", None)
        if not (isinstance(config_cls, type) and issubclass(config_cls, BaseModel)):
            self.fail("class", "`Config` must be a pydantic BaseModel subclass")
        self.kind.check_class(self)
        self.ok("class")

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
            if not self.kind.batched:  # solvers run in the main process, with their threads
                return self.kind.run(plugin, inputs)
            with _one_torch_thread():
                return self.kind.run(plugin, inputs)
        except ConformanceError:
            raise
        except ContractError as exc:
            self.fail("shapes", str(exc))
        except Exception as exc:  # noqa: BLE001
            self.fail(check, f"{self.kind.method} raised {type(exc).__name__}: {exc}")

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
        n = rows(self.inputs)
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
                bad = _differ(joined.astype(np.float64), value.astype(np.float64), self.rtol, self.atol)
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


def _spawned(kind: Kind, cls: type, config: BaseModel, system: System, inputs: dict) -> tuple[dict, str]:
    """In a fresh worker process, set up as the engine's sampling workers are (one OpenMP and torch
    thread; solvers keep their threads, as they run in the main process): build the plugin, run it
    once, close it twice. Returns the outputs and what went wrong closing it ('' when nothing did)."""
    import sys

    if kind.batched:
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        if "torch" in sys.modules:
            sys.modules["torch"].set_num_threads(1)
    plugin = cls(config, system)
    try:
        out = kind.run(plugin, inputs)
    except BaseException:
        plugin.close()
        raise
    for attempt in ("close()", "a second close()"):
        try:
            plugin.close()
        except Exception as exc:  # noqa: BLE001
            return out, f"{attempt} in the spawned worker raised {type(exc).__name__}: {exc}"
    return out, ""

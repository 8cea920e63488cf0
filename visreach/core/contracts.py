"""The contract of each plugin kind: base classes that built-in and third-party plugins subclass.

Every array is batched: B states at once, float64 unless a plugin documents otherwise. Each plugin
is created once per worker process from its validated `Config` and a `System`, and closed at the end.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Callable, ClassVar, Collection, Mapping

import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, ValidationInfo

from .problem import Problem, Solution


def _resolve_spec_path(value: Path, info: ValidationInfo) -> Path:
    base = (info.context or {}).get("spec_dir")
    value = Path(value).expanduser()
    return value if value.is_absolute() or base is None else Path(base) / value


SpecPath = Annotated[Path, AfterValidator(_resolve_spec_path)]
"""A path in a plugin config: relative paths resolve against the spec's folder."""


class NoConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")


@dataclass(frozen=True)
class System:
    """What every plugin may know about the system being verified."""

    states: tuple[str, ...]
    controls: tuple[str, ...]
    parameters: Mapping[str, float]
    dynamics: Mapping[str, str]
    spec_dir: Path
    units: Mapping[str, str] = field(default_factory=dict)
    depends_on: tuple[str, ...] = ()


class Plugin:
    name: ClassVar[str]
    Config: ClassVar[type[BaseModel]] = NoConfig
    version: ClassVar[str | None] = None

    def __init__(self, config: BaseModel, system: System):
        self.config = config
        self.system = system

    @classmethod
    def check(cls, config: BaseModel, system: System) -> None:
        """Raise UserError if a valid config does not fit this system (called by `visreach validate`)."""

    @classmethod
    def files_read(cls, config: BaseModel, system: System) -> tuple[Path, ...]:
        """Files read beyond those the config names (a model's external data): part of a field's identity."""
        return ()

    def close(self) -> None:
        """Release what the plugin holds (renderers, files)."""


class Dynamics(Plugin):
    def f(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        """states [B, n], controls [B, m] -> state derivatives [B, n]."""
        raise NotImplementedError


class Sensor(Plugin):
    # True for a sensor that starts a renderer: its first observation may take seconds (shaders).
    renders: ClassVar[bool] = False

    @classmethod
    def pose_states(cls, config: BaseModel) -> tuple[str, ...]:
        """The states that place the camera with this config, (x, y, heading) on the ground plane,
        or () when the observation has no such pose (the default); the report draws rollouts on x-y."""
        return ()

    @classmethod
    def state_units(cls, config: BaseModel) -> Mapping[str, str]:
        """{state: unit} for the states this config reads in a set unit (a heading in deg or rad), so
        that `validate` can warn where the spec declares another; default: none."""
        return {}

    @classmethod
    def observation_shape(cls, config: BaseModel, system: "System") -> tuple[tuple[int, ...], str] | None:
        """(shape of one observation, its numpy dtype) with this config, for `validate`'s dummy
        observation; default: None, not declared."""
        return None

    def observe(self, states: np.ndarray) -> np.ndarray:
        """states [B, k] over `system.depends_on` -> observations [B, ...]; deterministic."""
        raise NotImplementedError

    def scene_parts(self) -> "SceneParts | None":
        """Optional: this sensor's scene in named parts (see SceneParts), so that `visreach explain`
        can name a cause in the scene's own words; default: None, the sensor has none."""
        return None


class SceneParts:
    """An image sensor's scene as named parts (centreline, grass, sky...): which part each pixel shows,
    and the same pose rendered with parts taken out of the scene. Returned by `Sensor.scene_parts()`;
    the analysis reaches parts only through it. Both calls are deterministic, like `observe`."""

    names: tuple[str, ...] = ()  # every part; label k of `segment` is names[k]
    removable: tuple[str, ...] = ()  # the parts `observe_without` can take out (the sky may not be one)

    def segment(self, states: np.ndarray) -> np.ndarray:
        """states [B, k] over `system.depends_on` -> int32 labels [B, H, W]: the part each pixel of
        `observe(states)` shows, an index into `names`."""
        raise NotImplementedError

    def observe_without(self, states: np.ndarray, removed: Collection[str]) -> np.ndarray:
        """observations as `observe(states)` gives them, with the `removed` parts taken out of the scene
        (what lies behind them shows through); `removed` empty gives `observe(states)` exactly."""
        raise NotImplementedError


@dataclass(frozen=True)
class Action:
    controls: np.ndarray
    diagnostics: Mapping[str, np.ndarray] = field(default_factory=dict)


@dataclass(frozen=True)
class TrainingData:
    """What a policy's network was trained on, returned by `Policy.training_data()`, so that
    `visreach explain` can say whether a failure lies outside it: the training states by name
    ({"px": [N], ...}, in the system's units), how they were obtained (stored, or reproduced from the
    recorded recipe and seed), and optionally the sensor conditions of the samples (sensor config
    overrides such as {"time_of_day": 21.0}, and each sample's index into them).

    A network trained in other scenes than the variant's (another building) declares no states, whose
    values would mean places elsewhere, but `observations`: a function giving a sample of its training
    images [M, ...] as the sensor gives them, rendered where they were taken. Coverage is then measured
    in the network's features alone."""

    states: Mapping[str, np.ndarray]
    source: str
    conditions: tuple[Mapping[str, object], ...] = ()
    condition: np.ndarray | None = None  # [N] int, index into `conditions`
    periods: Mapping[str, float] = field(default_factory=dict)  # state -> period, for angles that wrap
    observations: Callable[[], np.ndarray] | None = None

    def __len__(self) -> int:
        return len(next(iter(self.states.values()))) if self.states else 0


class Policy(Plugin):
    diagnostics: ClassVar[tuple[str, ...]] = ()

    @classmethod
    def diagnostics_for(cls, config: BaseModel) -> tuple[str, ...]:
        """Names of the diagnostics `act` returns with this config; default: the class's `diagnostics`."""
        return tuple(cls.diagnostics)

    @classmethod
    def state_estimates(cls, config: BaseModel) -> Mapping[str, str]:
        """{diagnostic: state} for the diagnostics that estimate a state with this config (the
        report maps their error); default: none."""
        return {}

    @classmethod
    def check_observation(cls, config: BaseModel, system: "System", shape: tuple[int, ...], dtype: str) -> str | None:
        """Run one dummy observation of the sensor's `shape` and `dtype` through the policy, where that
        runs no untrusted code; UserError on a mismatch, or a note saying why it cannot; default: None."""
        return None

    def encode(self, observations: np.ndarray) -> np.ndarray:
        """observations [B, ...] -> features [B, ...], computed once per rendered image; default: as is.

        When the sensor depends on fewer states than the system has, each image serves many states,
        and only the features are repeated for them.
        """
        return observations

    def act(self, features: np.ndarray, states: np.ndarray) -> Action:
        """features [B, ...] (from `encode`) and true states [B, n] -> controls [B, m] and diagnostics [B]."""
        raise NotImplementedError

    def training_data(self) -> TrainingData | None:
        """Optional: the states the network was trained at (see TrainingData), for `explain`'s
        training coverage; default: None, not declared."""
        return None

    def feature_map(self, observations: np.ndarray) -> np.ndarray | None:
        """Optional: observations [B, ...] -> the network's penultimate features [B, d], for distances
        between images in the network's own terms; default: None, not declared."""
        return None


Progress = Callable[[float], None]


class Solver(Plugin):
    def solve(self, problem: Problem, progress: Progress | None = None) -> Solution:
        """Solve on the problem's grid; call progress(t) with the time reached so far."""
        raise NotImplementedError


class SetSource(Plugin):
    """A set given by something other than a condition (a map file, say), as a level function.

    The spec names it where a set may stand, `obstacles: {type: NAME, config: {...}}`; `check`
    reports a bad config, or a file it cannot read, before anything is solved.
    """

    def level(self, states: np.ndarray) -> np.ndarray:
        """states [B, n] over `system.states` -> level [B]: <= 0 inside the set, > 0 outside."""
        raise NotImplementedError

    def parts(self, states: np.ndarray) -> list[str] | None:
        """Optional: the name of the part of the set nearest each state ("chair at (12.6, 10.2)"), so that
        a report can say what a failing rollout hit; None where the set has no named parts."""
        return None


KINDS: dict[str, type[Plugin]] = {
    "dynamics": Dynamics,
    "sensors": Sensor,
    "policies": Policy,
    "solvers": Solver,
    "set_sources": SetSource,
}



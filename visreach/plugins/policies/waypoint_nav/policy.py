"""The `waypoint-nav` policy: CNN waypoint + third-order spline planner -> (a, alpha).

    policy:
      type: waypoint-nav
      config: {weights: models/waypoint_nav.pt, goal: [11.0, 9.5]}

`encode` runs the CNN's image encoder once per rendered image; `act` turns the goal into the
robot's frame, runs the head on (features, goal, v, omega) to get the waypoint (x, y, theta) in the
robot frame, plans the spline to it and returns the plan's first-step accelerations (see
`spline.py`). Diagnostics: the waypoint (wp_x, wp_y, wp_theta, robot frame), the plan's duration
(plan_T) and whether the plan met the limits (feasible, 1/0).
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from visreach.core.contracts import Action, Policy, SpecPath, System, TrainingData
from visreach.core.errors import UserError
from visreach.plugins.policies.estimator import load_state_dict
from visreach.plugins.policies.estimator.weights import check_weights

from .architecture import FEATURES, OUTPUTS, state_shapes
from .spline import Limits, first_controls


class StateNames(BaseModel):
    model_config = ConfigDict(extra="forbid")

    x: str = Field("x", description="state holding x (m)")
    y: str = Field("y", description="state holding y (m)")
    theta: str = Field("theta", description="state holding the heading (rad, counter-clockwise from +x)")
    v: str = Field("v", description="state holding the speed (m/s)")
    omega: str = Field("omega", description="state holding the turn rate (rad/s)")


class WaypointNavConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    weights: SpecPath = Field(..., description="state_dict of the WaypointNet (torch.save), relative to the spec's folder")
    goal: tuple[float, float] = Field(..., description="goal position (x, y) in the world frame (m)")
    states: StateNames = Field(default_factory=StateNames, description="names of the states the policy reads")
    limits: Limits = Field(default_factory=Limits, description="speed, turn-rate and acceleration limits of the planner")


WEIGHTS = "policy.config.weights: the weights file"


def load_network(path):
    from .network import WaypointNet

    return load_state_dict(path, WaypointNet(), what=WEIGHTS)


class WaypointNavPolicy(Policy):
    """A CNN predicts a waypoint from the camera image, the goal (robot frame), v and omega; a cubic
    spline to it gives the accelerations (a, alpha)."""

    name = "waypoint-nav"
    Config = WaypointNavConfig
    diagnostics = OUTPUTS + ("plan_T", "feasible")

    @classmethod
    def check(cls, config: WaypointNavConfig, system: System) -> None:
        names = config.states.model_dump()
        missing = [f"{k}={v!r}" for k, v in names.items() if v not in system.states]
        if missing:
            raise UserError(
                f"policy.config.states: the system has no states {', '.join(missing)} "
                f"(states: {', '.join(system.states)})"
            )
        if len(system.controls) != 2:
            raise UserError(
                f"waypoint-nav controls the linear and angular accelerations (a, alpha), two controls; "
                f"the system has {len(system.controls)} ({', '.join(system.controls) or 'none'})"
            )
        # read without torch (validate stays fast); a file only torch can read is loaded by it
        if not check_weights(Path(config.weights), state_shapes(), "WaypointNet", WEIGHTS):
            load_network(config.weights)

    def __init__(self, config: WaypointNavConfig, system: System):
        super().__init__(config, system)
        self.check(config, system)
        self.net = load_network(config.weights)
        self.image_hw = tuple(int(v) for v in self.net.image_hw.tolist())
        s = config.states
        self._cols = [system.states.index(n) for n in (s.x, s.y, s.theta, s.v, s.omega)]

    def encode(self, observations: np.ndarray) -> np.ndarray:
        import torch

        obs = np.asarray(observations)
        if obs.ndim != 4 or obs.shape[-1] != 3:
            raise UserError(f"waypoint-nav needs RGB images [B, H, W, 3], got an array of shape {obs.shape}")
        if tuple(obs.shape[1:3]) != self.image_hw:
            raise UserError(
                f"waypoint-nav: the weights {self.config.weights} were trained on {self.image_hw[1]}x{self.image_hw[0]} "
                f"images but the sensor gives {obs.shape[2]}x{obs.shape[1]}; set sensor.config.camera.width/height "
                "to match, or retrain"
            )
        with torch.inference_mode():
            return self.net.encode(torch.from_numpy(np.ascontiguousarray(obs))).numpy().astype(np.float32)

    def training_data(self) -> TrainingData | None:
        """The training poses (x, y, theta) of the weights, reproduced from the arguments and seed in the
        JSON record beside them, in the layout it names (looked for in the spec's layouts/ folder and
        beside the weights' folder, checked by its fingerprint); None where that cannot be done."""
        record_path = Path(self.config.weights).with_suffix(".json")
        try:
            record = json.loads(record_path.read_text())
            places = [self.system.spec_dir / "layouts", record_path.parent.parent / "layouts"]
            if isinstance(record["layout"], list):
                return self._elsewhere(record_path, record, places)
            layout = next(p / record["layout"] for p in places if (p / record["layout"]).is_file())
            poses = _poses(str(record_path), record_path.stat().st_mtime_ns, str(layout))
        except (OSError, ValueError, KeyError, TypeError, StopIteration):
            return None
        s = self.config.states
        return TrainingData(states={s.x: poses[:, 0], s.y: poses[:, 1], s.theta: poses[:, 2]},
                            source=(f"{len(poses)} training poses reproduced from the arguments and seed "
                                    f"{record['args']['seed']} in {record_path.name} (the poses were not stored), "
                                    f"in the training rooms ({', '.join(record.get('train_rooms', []))})"),
                            periods={s.theta: 2 * np.pi})

    def _elsewhere(self, record_path: Path, record: dict, places: list[Path]) -> TrainingData | None:
        """Weights trained in several buildings: their poses mean places in those buildings, not in the
        spec's, so the training data is the record's sample of training images, rendered in their own
        buildings (found as the single-building case finds its layout, checked by fingerprint)."""
        sample = record.get("coverage_sample")
        if not sample or not sample["poses"] or len(sample["buildings"]) != len(record["layout"]):
            return None
        layouts = []
        for file in record["layout"]:  # the files trained on, in the order the sample numbers its buildings
            path = next((p / file for p in places if (p / file).is_file()), None)
            layouts.append(None if path is None else str(path))
        poses = np.asarray(sample["poses"], np.float64)
        if poses.ndim != 2 or poses.shape[1] != 4:  # rows of (building, x, y, theta)
            return None
        used = sorted({int(b) for b in poses[:, 0]})
        if not set(used) <= set(range(len(layouts))) or any(layouts[b] is None for b in used):
            return None
        from visreach.worlds.layout import load_layout

        prints = record.get("layout_fingerprint") or {}
        for b in used:  # another layout of the same name would give other images than those trained on
            name = sample["buildings"][b]
            if load_layout(layouts[b]).fingerprint != prints.get(name):
                return None
        key = (str(record_path), record_path.stat().st_mtime_ns, tuple(layouts), tuple(self.image_hw))

        def observations() -> np.ndarray:
            return _training_images(*key)

        return TrainingData(states={}, observations=observations,
                            source=(f"{len(poses)} of the training poses recorded in {record_path.name}, in "
                                    f"{', '.join(sample['buildings'][b] for b in used)}, rendered in their own "
                                    "buildings"))

    def feature_map(self, observations: np.ndarray) -> np.ndarray:
        """The image encoder's output [B, 64], the features the head reads with the goal and speeds."""
        return np.asarray(self.encode(observations), dtype=np.float64)

    def waypoints(self, features: np.ndarray, states: np.ndarray) -> np.ndarray:
        """Robot-frame waypoints [B, 3] for features [B, F] and full states [B, n]."""
        states = np.asarray(states, dtype=np.float64)
        x, y, th, v, om = (states[:, c] for c in self._cols)
        dx, dy = self.config.goal[0] - x, self.config.goal[1] - y
        c, s = np.cos(th), np.sin(th)
        goal = np.stack([c * dx + s * dy, -s * dx + c * dy], axis=1)
        import torch

        feats = np.asarray(features, dtype=np.float32).reshape(len(states), FEATURES)
        with torch.inference_mode():
            wp = self.net.waypoint(torch.from_numpy(feats), torch.from_numpy(goal.astype(np.float32)),
                                   torch.from_numpy(v.astype(np.float32)), torch.from_numpy(om.astype(np.float32)))
        return wp.numpy().astype(np.float64)

    def act(self, features: np.ndarray, states: np.ndarray) -> Action:
        states = np.asarray(states, dtype=np.float64)
        wp = self.waypoints(features, states)
        v, om = states[:, self._cols[3]], states[:, self._cols[4]]
        a, alpha, T, feasible = first_controls(v, om, wp, self.config.limits)
        return Action(np.stack([a, alpha], axis=1), {
            "wp_x": wp[:, 0], "wp_y": wp[:, 1], "wp_theta": wp[:, 2], "plan_T": T, "feasible": feasible.astype(np.float64),
        })


@lru_cache(maxsize=2)
def _poses(record_path: str, _mtime: int, layout: str) -> np.ndarray:
    from .train import training_poses

    return training_poses(json.loads(Path(record_path).read_text()), Path(layout))


@lru_cache(maxsize=2)
def _training_images(record_path: str, _mtime: int, layouts: tuple, image_hw: tuple) -> np.ndarray:
    """The record's coverage sample rendered, building by building, with the training camera."""
    from .train import render

    poses = np.asarray(json.loads(Path(record_path).read_text())["coverage_sample"]["poses"], np.float64)
    out = np.empty((len(poses), image_hw[0], image_hw[1], 3), np.uint8)
    for b in sorted({int(v) for v in poses[:, 0]}):
        rows = poses[:, 0] == b
        out[rows] = render(Path(layouts[b]), poses[rows, 1:], image_hw[1], image_hw[0])
    return out

"""A synthetic camera and policy whose failure has a known cause, registered through the plugin hooks.

`stripe-camera` draws the runway centreline as a bright vertical stripe whose column follows the
cross-track error px, and, while py is inside `distractor_py`, a bright square at the fixed pixel
box `distractor` (the analogue of the paper's side-strip marking). `centroid-policy` estimates px
from the brightness-weighted centroid of the columns, so the square drags its estimate towards it.

`stripe-scene` is the same camera with the scene-parts contract: its parts are the ground, the
centreline stripe, the distractor square and five dark markers of the square's size (darker than the
ground, so the policy ignores them: the control parts); the stripe is out of view beyond `view_m`
metres of cross-track error, where the policy, seeing no stripe, estimates px far to the left and
steers right (a failure caused by a missing part).
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict

from visreach.core.contracts import Action, Policy, SceneParts, Sensor, TrainingData
from visreach.core.hookspecs import hookimpl

H, W = 32, 64
PIXELS_PER_M = 2.5
BACKGROUND, STRIPE = 40, 200


class CameraConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")
    distractor: tuple[int, int, int, int] = (44, 4, 54, 14)  # x0, y0, x1, y1
    distractor_py: tuple[float, float] = (100.0, 135.0)
    brightness: int = 255


class StripeCamera(Sensor):
    name = "stripe-camera"
    Config = CameraConfig

    def observe(self, states: np.ndarray) -> np.ndarray:
        px, py = states[:, 0], states[:, 1]
        img = np.full((len(states), H, W, 3), BACKGROUND, np.uint8)
        cols = np.arange(W)[None, :]
        centre = W / 2 + PIXELS_PER_M * px[:, None]
        stripe = np.abs(cols - centre) <= 1.5  # [B, W]
        img[stripe[:, None, :].repeat(H, 1)] = STRIPE
        x0, y0, x1, y1 = self.config.distractor
        lo, hi = self.config.distractor_py
        seen = (py >= lo) & (py <= hi)
        img[seen, y0:y1, x0:x1] = self.config.brightness
        return img


class PolicyConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")
    cte_gain: float = -0.74
    he_gain: float = -0.44


class CentroidPolicy(Policy):
    name = "centroid-policy"
    Config = PolicyConfig
    diagnostics = ("cte",)

    @classmethod
    def state_estimates(cls, config):
        return {"cte": "px"}

    def encode(self, observations: np.ndarray) -> np.ndarray:
        gray = np.asarray(observations, np.float64).mean(axis=-1)
        weight = np.clip(gray - BACKGROUND, 0, None).sum(axis=1)  # [B, W]
        centroid = (weight * np.arange(W)).sum(axis=1) / np.maximum(weight.sum(axis=1), 1e-9)
        return ((centroid - W / 2) / PIXELS_PER_M)[:, None]

    def act(self, features: np.ndarray, states: np.ndarray) -> Action:
        cte = features[:, 0]
        phi = self.config.cte_gain * cte + self.config.he_gain * states[:, 2]
        return Action(phi[:, None], {"cte": cte.copy()})


PART_NAMES = ("ground", "centreline stripe", "distractor square", *(f"marker {k}" for k in range(1, 6)))
MARKERS = [(2 + 12 * k, 18, 12 + 12 * k, 28) for k in range(5)]  # x0, y0, x1, y1: the square's size
DARK = 20


class SceneConfig(CameraConfig):
    view_m: float = 100.0  # the stripe is drawn while |px| <= view_m
    view_from_py: float = -1e9  # and view_m applies from this py on (before it, the stripe is always drawn)


class StripeScene(StripeCamera):
    name = "stripe-scene"
    Config = SceneConfig

    def draw(self, states: np.ndarray, removed=()) -> tuple[np.ndarray, np.ndarray]:
        """(images, labels): each part drawn in turn, later over earlier, unless removed."""
        px, py = states[:, 0], states[:, 1]
        n = len(states)
        img = np.zeros((n, H, W, 3), np.uint8)
        lab = np.full((n, H, W), -1, np.int32)

        def put(where, value, part):  # where: [n, H, W] bool
            if PART_NAMES[part] in removed:
                return
            img[where] = value
            lab[where] = part

        put(np.ones((n, H, W), bool), BACKGROUND, 0)
        for k, (x0, y0, x1, y1) in enumerate(MARKERS):
            m = np.zeros((n, H, W), bool)
            m[:, y0:y1, x0:x1] = True
            put(m, DARK, 3 + k)
        cols = np.arange(W)[None, :]
        stripe = (np.abs(cols - (W / 2 + PIXELS_PER_M * px[:, None])) <= 1.5) & ((np.abs(px[:, None]) <= self.config.view_m)
                                                                           | (py[:, None] < self.config.view_from_py))
        put(np.repeat(stripe[:, None, :], H, 1), STRIPE, 1)
        x0, y0, x1, y1 = self.config.distractor
        lo, hi = self.config.distractor_py
        sq = np.zeros((n, H, W), bool)
        sq[(py >= lo) & (py <= hi), y0:y1, x0:x1] = True
        put(sq, self.config.brightness, 2)
        return img, np.maximum(lab, 0)  # a removed ground shows black, still labelled ground

    def observe(self, states: np.ndarray) -> np.ndarray:
        return self.draw(states)[0]

    def scene_parts(self):
        return StripeParts(self)


class StripeParts(SceneParts):
    names = PART_NAMES
    removable = PART_NAMES

    def __init__(self, camera: StripeScene):
        self.camera = camera

    def segment(self, states):
        return self.camera.draw(states)[1]

    def observe_without(self, states, removed):
        return self.camera.draw(states, tuple(removed))[0]


class OffByOne(StripeScene):
    """A broken contract for the conformance kit: labels one past the index of each part."""

    name = "stripe-scene-off-by-one"

    def scene_parts(self):
        parts = StripeParts(self)
        parts.segment = lambda states: self.draw(states)[1] + 1
        return parts


BOX = {"px": (-11.0, 11.0), "py": (100.0, 250.0), "theta": (-30.0, 30.0)}


class CoveredConfig(PolicyConfig):
    trained: dict[str, tuple[float, float]] = {}  # state -> (lo, hi): the declared training box, default the spec's
    elsewhere: bool = False  # declare the training images only, as a network trained in another scene does


class CoveredCentroid(CentroidPolicy):
    """`centroid-policy` declaring a training distribution: a dense grid (45 x 31 x 25) over a box,
    and as its feature map the brightness profile over the image's columns (what the centroid reads)."""

    name = "covered-centroid-policy"
    Config = CoveredConfig

    def training_data(self):
        box = {**BOX, **self.config.trained}
        axes = [np.linspace(lo, hi, n) for (lo, hi), n in zip(box.values(), (45, 31, 25))]
        grid = np.meshgrid(*axes, indexing="ij")
        states = {k: g.ravel() for k, g in zip(box, grid)}
        if self.config.elsewhere:  # the same stripes, drawn by a scene of its own: no poses to compare with
            scene = StripeScene(SceneConfig(brightness=BACKGROUND), None)
            poses = np.stack([states["px"], states["py"], states["theta"]], axis=1)[::37]
            return TrainingData({}, source=f"{len(poses)} training images from another scene, over {box}",
                                observations=lambda: scene.observe(poses))
        return TrainingData(states, source=f"a declared grid over {box}")

    def feature_map(self, observations):
        gray = np.asarray(observations, np.float64).mean(axis=-1)
        return np.clip(gray - BACKGROUND, 0, None).sum(axis=1) / H  # [B, W]


@hookimpl
def register_sensors(register):
    register(StripeCamera)
    register(StripeScene)


@hookimpl
def register_policies(register):
    register(CentroidPolicy)
    register(CoveredCentroid)


def spec_text(nominal_policy: str = "{cte_gain: -0.74, he_gain: -0.44}", camera: str = "{}",
              sensor: str = "stripe-camera", policy: str = "centroid-policy", variants: str = "") -> str:
    return f"""visreach: 1
name: stripes
system:
  states:
    px:    {{range: [-11, 11],  points: 23, unit: m}}
    py:    {{range: [100, 250], points: 7, unit: m}}
    theta: {{range: [-30, 30],  points: 13, unit: deg}}
  controls:
    phi:   {{unit: deg}}
  parameters: {{v: 5.0, L: 5.0}}
  dynamics:
    px:    v * sin(radians(theta))
    py:    v * cos(radians(theta))
    theta: degrees(v / L * tan(radians(phi)))
sensor: {{type: {sensor}, depends_on: [px, py, theta], config: {camera}}}
policy: {{type: {policy}, config: {nominal_policy}}}
failure: abs(px) >= 10
analysis:
  type: brt
  horizon: 8.0
  solver: {{type: levelset, config: {{accuracy: low}}}}
variants:
  ideal:
    sensor: {{type: state}}
    policy: {{type: state-feedback, config: {{law: {{phi: "-0.74 * px - 0.44 * theta"}}}}}}
{variants}"""

"""Training coverage: does a failure mode lie where the policy's network was never trained? For a
policy that declares its training data (contracts.Policy.training_data), the poses the failing loop
passes through before its point of no return are compared with the nearest training pose, and so
are those of its nearest succeeding neighbours (grid states outside the tube whose rollouts succeed,
parts.neighbour_starts); where the policy also has a feature map (Policy.feature_map, the network's
penultimate features), the same in feature space, with training poses rendered by the variant's own
camera.

Distances in state space: each state's difference is divided by the width of the verification box
along it (the grid's range), so that all states weigh alike whatever their unit (on TaxiNet 1 m of
cross-track error weighs as much as 2.7 deg of heading, 22 m and 60 deg being the box's widths); a
periodic axis wraps. A loop's distance is the largest, over its frames, of the distance from the
frame's pose to the nearest training pose: how far from the training data the loop strays. The
failing loop's frames are those up to its point of no return, the last frame from which the reference
loop (the ideal controller) still succeeds: the frames after it are lost anyway, and every failure
ends far from any training pose. For a difference mode (fails with one camera variant, not with another:
morning and night) the reference is the other variant, and the point of no return is read from its
tube: the last frame before the state enters it for good, after which the other condition's images
would not save the loop either. The verdict says "outside the training data" only when the gap is
clear: the failing loop at least `ratio` times as far as the farthest safe neighbour and farther by
at least `margin` (in box widths); otherwise "inside the training data" where the failing loop comes
within `margin` of a training pose, else "no farther from the training data than its safe neighbours"
(both far from it, as in a room the network never saw). Feature distances are in
units of the median distance between a training image's features and its nearest other training
image's, with the same rule (the margin there: one such spacing).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .no_return import no_return_step

OUTSIDE = "outside the training data: nearest training pose {fail} away (safe neighbours {safe})"
OUTSIDE_FEATURES = ("outside the training data in the network's features: {fail:.2g} from the nearest training "
                    "image (safe neighbours {safe:.2g}, in units of the training images' spacing)")
INSIDE = "inside the training data: nearest training pose {fail} away (safe neighbours {safe})"
AS_FAR = ("no farther from the training data than its safe neighbours: nearest training pose {fail} away (safe "
          "neighbours {safe})")
INSIDE_FEATURES = ("inside the training data in the network's features: {fail:.2g} from the nearest training image "
                   "(safe neighbours {safe:.2g}, in units of the training images' spacing)")
INSIDE_FEATURES_ALONE = ("inside the training data in the network's features: {fail:.2g} from the nearest training "
                         "image, in units of the training images' spacing (no succeeding neighbour to compare with)")
FAR_FEATURES_ALONE = ("{fail:.2g} training-image spacings from the nearest training image in the network's features; no "
                      "succeeding neighbour to compare with, so whether that is why it fails is not established")
AS_FAR_FEATURES = ("no farther from the training data than its safe neighbours in the network's features: {fail:.2g} "
                   "from the nearest training image (safe neighbours {safe:.2g}, in units of the training images' "
                   "spacing)")


@dataclass(frozen=True)
class CoverageOptions:
    ratio: float = 2.0  # the failing loop must be this many times as far from the training data as its safe neighbours
    margin: float = 0.05  # and farther by at least this many box widths
    feature_margin: float = 1.0  # in feature space: by at least this many training-image spacings
    feature_samples: int = 200  # training poses rendered for the feature distances
    frames: int = 12  # frames per loop rendered for the feature distances (evenly spaced)
    neighbours: int = 3  # succeeding neighbours compared with
    neighbour_tries: int = 8  # nearest states outside the tube rolled out to find them

    def to_json(self) -> dict:
        return dict(self.__dict__)


class Nearest:
    """The nearest of a set of points [N, d] in a scaled metric (differences divided by `scale`,
    wrapped by `period` where it is finite); brute force in chunks, exact and deterministic."""

    def __init__(self, points: np.ndarray, scale: np.ndarray, period: np.ndarray | None = None):
        self.points = np.asarray(points, np.float64)
        self.scale = np.asarray(scale, np.float64)
        self.period = np.full(self.points.shape[1], np.inf) if period is None else np.asarray(period, np.float64)

    def diff(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        d = x - y
        wrap = np.isfinite(self.period)
        if wrap.any():
            p = self.period[wrap]
            d[..., wrap] = (d[..., wrap] + p / 2) % p - p / 2
        return d

    def query(self, x: np.ndarray, exclude_self: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """(scaled distance [M], index of the nearest point [M]) for the rows of x [M, d]."""
        x = np.atleast_2d(np.asarray(x, np.float64))
        dist, idx = np.empty(len(x)), np.empty(len(x), int)
        chunk = max(1, 2_000_000 // max(len(self.points), 1))
        for s in range(0, len(x), chunk):
            d = self.diff(x[s:s + chunk, None, :], self.points[None, :, :]) / self.scale
            d2 = (d ** 2).sum(axis=-1)
            if exclude_self:
                d2[np.arange(d2.shape[0]), np.arange(s, s + d2.shape[0])] = np.inf
            idx[s:s + chunk] = np.argmin(d2, axis=1)
            dist[s:s + chunk] = np.sqrt(d2[np.arange(d2.shape[0]), idx[s:s + chunk]])
        return dist, idx


def loop_distance(index: Nearest, states: np.ndarray, names: list[str]) -> dict:
    """How far a loop's frames [T, d] stray from the training poses: the largest distance to the
    nearest one, the frame where it is, and that frame's difference per state (absolute, in units)."""
    dist, idx = index.query(states)
    k = int(np.argmax(dist))
    diff = np.abs(index.diff(states[k].copy(), index.points[idx[k]].copy()))
    return {"distance": float(dist[k]), "frame": k, "state": {n: float(v) for n, v in zip(names, states[k])},
            "nearest": {n: float(v) for n, v in zip(names, index.points[idx[k]])},
            "per_state": {n: float(v) for n, v in zip(names, diff)},
            "mean_distance": float(np.mean(dist))}


def _per_state(per: dict, units: dict) -> str:
    return " / ".join(f"{n} {v:.2g} {units.get(n, '')}".rstrip() for n, v in per.items())


def clear_gap(fail: float, safe: float, options: CoverageOptions, margin: float | None = None) -> bool:
    return fail >= options.ratio * safe and fail - safe >= (options.margin if margin is None else margin)


def state_verdict(fail: dict, safe: list[dict], units: dict, options: CoverageOptions) -> tuple[str, bool]:
    """The verdict from the failing loop's distance and its safe neighbours' (the farthest of them)."""
    far = max(safe, key=lambda s: s["distance"])
    outside = clear_gap(fail["distance"], far["distance"], options)
    # not outside: inside where a training pose is near, else as far out as the loops that succeed
    form = OUTSIDE if outside else INSIDE if fail["distance"] < options.margin else AS_FAR
    return form.format(fail=_per_state(fail["per_state"], units), safe=_per_state(far["per_state"], units)), outside


def feature_verdict(feats: dict, options: CoverageOptions) -> str:
    """The verdict from feature distances alone (state_verdict's rule, in training-image spacings), where
    the training poses cannot be compared: the failing loop's distance and its safe neighbours' if any."""
    near = feats["failing"] <= options.feature_margin
    if feats["safe"] is None:
        return (INSIDE_FEATURES_ALONE if near else FAR_FEATURES_ALONE).format(fail=feats["failing"])
    form = OUTSIDE_FEATURES if feats["outside"] else INSIDE_FEATURES if near else AS_FAR_FEATURES
    return form.format(fail=feats["failing"], safe=feats["safe"])


def condition_samples(training, sensor_config: dict) -> tuple[np.ndarray, str]:
    """The training samples taken under the variant's own sensor condition, where the policy declares
    conditions and one of them is the variant's (else all), and what was chosen, in words."""
    n = len(training)
    if not training.conditions or training.condition is None:
        return np.ones(n, bool), "all training poses (the policy declares no conditions)"
    for i, c in enumerate(training.conditions):
        if all(sensor_config.get(k) == v for k, v in c.items()):
            said = ", ".join(f"{k} {v}" for k, v in c.items())
            return np.asarray(training.condition) == i, f"the training poses under this variant's condition ({said})"
    return np.ones(n, bool), "all training poses (none of the training conditions is this variant's)"


def _outcome_states(ro, b: int) -> np.ndarray:
    """The states of rollout b up to its failure (all of them when it succeeds)."""
    end = len(ro.times)
    if np.isfinite(ro.failure_time[b]):
        end = int(np.searchsorted(ro.times, ro.failure_time[b] - 1e-9))
    return ro.states[:max(end, 1), b]


def _even(n: int, k: int) -> np.ndarray:
    return np.unique(np.linspace(0, n - 1, max(1, min(k, n))).round().astype(int))


def explain_coverage(loop, ref_loop, budget, x0: np.ndarray, horizon: float, dt: float, neighbours: list[dict],
                     grid, options: CoverageOptions = CoverageOptions(), log=print, label: str = "",
                     no_return=None) -> dict | None:
    """The training-coverage explanation of the failure of `loop` from x0 [1, n] against `ref_loop`
    (the reference, to find the point of no return), or None when the policy declares no training
    data. `no_return` (a no_return.ReferenceTube), where given, finds the point of no return instead,
    from the reference's tube: a difference mode's reference is another camera variant, whose rollouts
    from every frame would cost a render per step, where its tube costs none (and is what the
    explanation's frames were chosen by). `budget.allows(renders)` bounds each rollout and render;
    what it skipped is in "notes"."""
    training = loop.policy.training_data()
    if training is None:
        return None
    variant = loop.variant
    system = variant.system
    out = {"source": training.source, "options": options.to_json(), "notes": [], "verdict": None, "outside": False}
    names = [s for s in system.states if s in training.states]
    # trained in other scenes: the training images are compared in the network's features, not by pose
    elsewhere = not training.states and training.observations is not None
    if not names and not elsewhere:
        out["notes"].append(f"the training states ({', '.join(training.states)}) are not states of this system")
        return out
    if elsewhere:
        out.update(states=[], training_poses=0, compared_with="training images rendered where they were taken")
        index = points = None
    else:
        cols = [system.states.index(n) for n in names]
        axes = {a.name: a for a in grid.axes}
        scale = np.array([(axes[n].hi - axes[n].lo) if n in axes else 1.0 for n in names])
        period = np.array([training.periods.get(n, (axes[n].hi - axes[n].lo) if n in axes and axes[n].periodic
                                                else np.inf) for n in names])
        units = {n: axes[n].unit for n in names if n in axes}
        config = variant.sensor.config.model_dump(mode="json")
        chosen, which = condition_samples(training, config)
        points = np.stack([np.asarray(training.states[n], np.float64) for n in names], axis=1)[chosen]
        out.update(states=names, scale={n: float(s) for n, s in zip(names, scale)}, training_poses=int(len(points)),
                   compared_with=which)
        index = Nearest(points, scale, period)
    steps = int(np.ceil(horizon / dt - 1e-9))

    # the failing loop, up to its point of no return
    if not budget.allows(steps):
        out["notes"].append("the render budget ran out before the failing rollout")
        return out
    ro = loop.rollout(x0, horizon, dt, hold=True)
    if not ro.failed[0]:
        out["notes"].append("the rollout from the start does not fail: nothing to compare")
        return out
    xs = _outcome_states(ro, 0)
    if no_return is not None:
        # the last frame before the state enters the reference's tube for good
        last = max(no_return_step(no_return(xs)) - 1, 0)
        by = f"the {no_return.name} tube"
    else:
        back = ref_loop.rollout(xs, horizon, dt, hold=True, live_only=True)
        saved = np.flatnonzero(~back.failed)
        last = int(saved[-1]) if len(saved) else 0
        by = f"rollouts of the {ref_loop.variant.name} loop"
    out["point_of_no_return"] = {"frame": last, "time_s": float(ro.times[last]), "frames_before_failure": len(xs),
                                 "by": by}
    failing = xs[:last + 1]

    # the nearest succeeding neighbours
    tries = neighbours[:options.neighbour_tries]
    safe_states = []
    if not tries or not budget.allows(steps * len(tries)):
        out["notes"].append("no succeeding neighbours to compare with (none given, or the render budget ran out)")
    else:
        xn = np.array([[s[n] for n in system.states] for s in tries])
        rn = loop.rollout(xn, horizon, dt, hold=True, live_only=True)
        ok = np.flatnonzero(~rn.failed)[:options.neighbours]
        out["neighbours_tried"] = len(tries)
        out["neighbours"] = [tries[i] for i in ok]
        if not len(ok):
            out["notes"].append(f"none of the {len(tries)} nearest states outside the tube succeeds")
        safe_states = [rn.states[:, b] for b in ok]

    if elsewhere:
        # with no neighbour to compare, the distance itself still says how far from the training images it strays
        feats = _features(loop, names, points, failing, safe_states, budget, options, out["notes"],
                          observations=training.observations)
        if feats is None:
            return out
        out["features"], out["outside"] = feats, feats["outside"]
        out["verdict"] = feature_verdict(feats, options)
        log(f"explain: {label}: coverage: {out['verdict']}")
        return out
    if not safe_states:
        return out

    fail = loop_distance(index, failing[:, cols], names)
    fail["time_s"] = float(ro.times[fail["frame"]])
    safe = [loop_distance(index, s[:, cols], names) for s in safe_states]
    out["failing"], out["safe"] = fail, safe
    text, outside = state_verdict(fail, safe, units, options)
    out["state_verdict"], out["outside"] = text, outside
    out["verdict"] = text
    log(f"explain: {label}: coverage: failing loop {fail['distance']:.3g} box widths from the nearest training "
        f"pose, safe neighbours at most {max(s['distance'] for s in safe):.3g}")

    feats = _features(loop, names, points, failing, safe_states, budget, options, out["notes"])
    if feats is not None:
        out["features"] = feats
        if feats["outside"] and not outside:
            out["verdict"] = OUTSIDE_FEATURES.format(fail=feats["failing"], safe=feats["safe"])
            out["outside"] = True
        elif feats["outside"]:
            out["verdict"] = text + (f"; in the network's features {feats['failing']:.2g} from the nearest training "
                                     f"image (safe neighbours {feats['safe']:.2g})")
    return out


def _features(loop, names: list[str], points: np.ndarray | None, failing: np.ndarray, safe_states: list[np.ndarray],
              budget, options: CoverageOptions, notes: list, observations=None) -> dict | None:
    """Feature distances: the failing loop's frames and the safe neighbours' against a sample of
    training poses rendered with the variant's camera, or against the training images `observations()`
    gives; None where the policy has no feature map."""
    dep = list(loop.variant.system.depends_on)
    if observations is None and not set(dep) <= set(names):
        notes.append(f"no feature distances: the camera sees {', '.join(dep)}, not all among the training states")
        return None
    n_train = options.feature_samples if observations is not None else min(options.feature_samples, len(points))
    fail_rows = failing[_even(len(failing), options.frames)]
    safe_rows = [s[_even(len(s), options.frames)] for s in safe_states]
    need = n_train + len(fail_rows) + sum(len(s) for s in safe_rows)
    if not budget.allows(need):
        notes.append("no feature distances: the render budget ran out")
        return None

    def fmap(dep_states: np.ndarray) -> np.ndarray | None:
        obs = np.asarray(loop.sensor.observe(dep_states))  # through the counter: counted renders
        f = loop.policy.feature_map(obs)
        return None if f is None else np.asarray(f, np.float64).reshape(len(dep_states), -1)

    fail_f = fmap(fail_rows[:, loop.pose_index])
    if fail_f is None:
        return None

    def sample(n: int) -> np.ndarray:  # at most feature_samples of the n, seeded, in order
        return np.sort(np.random.default_rng(0).choice(n, size=min(options.feature_samples, n), replace=False))

    if observations is not None:
        images = np.asarray(observations())
        images = images[sample(len(images))]
        train_f = np.asarray(loop.policy.feature_map(images), np.float64).reshape(len(images), -1)
    else:
        cols_of = {n: i for i, n in enumerate(names)}
        train_f = fmap(points[sample(len(points))][:, [cols_of[n] for n in dep]])
    own, _ = Nearest(train_f, np.ones(train_f.shape[1])).query(train_f, exclude_self=True)
    apart = own[own > 0]  # images identical to another (the same view from two poses) say nothing of spacing
    spacing = float(np.median(apart)) if len(apart) else 1.0
    fidx = Nearest(train_f, np.full(train_f.shape[1], spacing))
    fail_d = float(fidx.query(fail_f)[0].max())
    safe_d = [float(fidx.query(fmap(s[:, loop.pose_index]))[0].max()) for s in safe_rows]
    outside = bool(safe_d) and clear_gap(fail_d, max(safe_d), options, options.feature_margin)
    return {"training_images": int(len(train_f)), "spacing": spacing, "failing": fail_d,
            "safe": max(safe_d) if safe_d else None, "safe_each": safe_d, "outside": outside,
            "dims": int(train_f.shape[1])}


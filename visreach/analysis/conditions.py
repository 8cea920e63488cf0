"""Conditions: where two variants differ in one sensor setting (morning and night: the runway camera's
time_of_day), whether that condition causes a failure. From a start where the failing variant's loop
fails and the other variant's succeeds, the failing loop is re-run with every image blended with the
other variant's image of the same state (perturb.Blend over the whole image: (1 - w) * own + w * other),
the weight w found by bisection over 0, 0.1, ..., 1: the fraction of the other condition's image at
which the failure disappears. The rollout at that weight is the counterfactual: the same sensor pose,
the same policy, only the condition's share of the image changed.

The verdict names the condition ("caused by the night condition: with 30% of the nominal image blended
in the loop succeeds") when the failing loop with the other variant's images (w = 1) succeeds;
otherwise the condition does not explain it (something beyond the images differs).
"""

from __future__ import annotations

import json

import numpy as np

from .perturb import Blend, Rect

CAUSED = ("caused by the {name} condition ({setting} {a} rather than {b}): with {hi:.0%} of the {other} image "
          "blended in the loop succeeds; with {lo:.0%} it still fails")
NOT_CAUSED = ("not the {name} condition alone: with the {other} images ({setting} {b}) in every frame the {name} "
              "loop still fails")
STEPS = 10  # blend weights k / STEPS


def _flat(d, prefix=""):
    if isinstance(d, dict):
        for k, v in d.items():
            yield from _flat(v, f"{prefix}.{k}" if prefix else str(k))
    else:
        yield prefix, json.dumps(d, sort_keys=True, default=str)


def _setup(variant) -> dict[str, str]:
    """Every setting that decides the variant's closed loop, flattened to dotted paths: each plugin's
    name and validated config, and the spec's system, sets and analysis."""
    spec = variant.spec.model_dump(mode="json")
    out = {f"{k}": v for k, v in _flat({k: spec.get(k) for k in ("system", "failure", "goal", "obstacles")})}
    for kind, p in variant.plugins.items():
        out[f"{kind}.type"] = json.dumps(p.name)
        out.update(dict(_flat(p.config.model_dump(mode="json"), f"{kind}.config")))
    return out


def one_condition(a, b) -> tuple[str, object, object] | None:
    """The one sensor setting in which variants a and b differ, (dotted path, a's value, b's value),
    or None when they differ in none, in more than one, or in something other than the sensor's config."""
    sa, sb = _setup(a), _setup(b)
    diff = sorted(k for k in set(sa) | set(sb) if sa.get(k) != sb.get(k))
    if len(diff) != 1 or not diff[0].startswith("sensor.config."):
        return None
    key = diff[0]
    return key, json.loads(sa[key]) if key in sa else None, json.loads(sb[key]) if key in sb else None


def one_apart(fs, datas: dict) -> bool:
    """Whether a failure set is a difference set between two variants one sensor setting apart (the
    night-only set of morning and night): the sets whose modes a blend sweep can explain."""
    if fs.kind != "difference":
        return False
    a, b = datas[fs.actual].variant, datas[fs.reference].variant
    return a is not None and b is not None and one_condition(a, b) is not None


class WholeBlend:
    """modify(observations, states) for CountingSensor: every image blended with `other`'s image of
    the same states at `weight` (a perturb.Blend over the whole image)."""

    def __init__(self, other, blend: Blend):
        self.other, self.blend = other, blend

    def __call__(self, obs: np.ndarray, states: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs)
        w = self.blend.alpha
        if w == 0:
            return obs
        theirs = np.asarray(self.other.observe(states))
        ys, xs = self.blend.rect.clip(obs.shape[1], obs.shape[2])
        out = obs.astype(np.float64, copy=True)
        out[:, ys, xs] = (1 - w) * out[:, ys, xs] + w * theirs[:, ys, xs].astype(np.float64)
        return np.round(out).astype(obs.dtype) if obs.dtype == np.uint8 else out.astype(obs.dtype)


def _outcome(ro) -> dict:
    ft = float(ro.failure_time[0]) if np.isfinite(ro.failure_time[0]) else None
    return {"failed": bool(ro.failed[0]), "failure_time_s": ft}


def explain_conditions(loop, counter, other_loop, other_name: str, condition: tuple[str, object, object], budget,
                       x0: np.ndarray, horizon: float, dt: float, log=print, label: str = "") -> dict:
    """The blend sweep from the failing variant (`loop`, its CountingSensor `counter`) towards
    `other_name`'s images (`other_loop`), whose setting differs by `condition`. Rollouts are bounded by
    `budget.allows(renders)`; the other loop's rollout from x0 decides whether there is anything to explain."""
    name = loop.variant.name
    setting, a, b = condition
    short = setting.removeprefix("sensor.config.")
    steps = int(np.ceil(horizon / dt - 1e-9))
    out = {"other": other_name, "setting": setting, "values": [a, b], "verdict": None, "caused": False,
           "sweep": [], "notes": []}
    if not budget.allows(steps):
        out["notes"].append("the render budget ran out before the other variant's rollout")
        return out
    theirs = other_loop.rollout(x0, horizon, dt, hold=True)
    out["other_rollout"] = _outcome(theirs)
    if theirs.failed[0]:
        out["notes"].append(f"from this start {other_name} fails too: the condition does not set the two apart here")
        return out
    h, w = _image_size(loop, x0)

    def run(k: int) -> dict | None:
        if not budget.allows(2 * steps):
            return None
        counter.modify = WholeBlend(other_loop.sensor, Blend(Rect(0, 0, w, h), other_name, k / STEPS, "whole image"))
        try:
            ro = loop.rollout(x0, horizon, dt, hold=True)
        finally:
            counter.modify = None
        res = dict(_outcome(ro), weight=k / STEPS)
        out["sweep"].append(res)
        return res

    full = run(STEPS)
    if full is None:
        out["notes"].append("the render budget ran out before the blend sweep")
        return out
    if full["failed"]:
        out["verdict"] = NOT_CAUSED.format(name=name, other=other_name, setting=short, b=_v(b))
        return out
    lo, hi = 0, STEPS  # weight lo/STEPS fails (the failing rollout itself), hi/STEPS succeeds
    while hi - lo > 1:
        mid = (lo + hi) // 2
        res = run(mid)
        if res is None:
            out["notes"].append("the render budget ran out during the blend sweep: the bracket is wider")
            break
        if res["failed"]:
            lo = mid
        else:
            hi = mid
    out["sweep"].sort(key=lambda r: r["weight"])
    out.update(caused=True, fails_at=lo / STEPS, succeeds_at=hi / STEPS, counterfactual=next(
        r for r in out["sweep"] if r["weight"] == hi / STEPS))
    out["verdict"] = CAUSED.format(name=name, setting=short, a=_v(a), b=_v(b), other=other_name, hi=hi / STEPS,
                                   lo=lo / STEPS)
    log(f"explain: {label}: conditions: with {hi / STEPS:.0%} of the {other_name} image the loop succeeds, with "
        f"{lo / STEPS:.0%} it fails")
    return out


def _v(x) -> str:
    return f"{x:g}" if isinstance(x, (int, float)) else str(x)


def _image_size(loop, x0: np.ndarray) -> tuple[int, int]:
    shape = loop.variant.sensor.registration.cls.observation_shape(loop.variant.sensor.config, loop.variant.system)
    if shape is not None and len(shape[0]) >= 2:
        return int(shape[0][0]), int(shape[0][1])
    img = np.asarray(loop.sensor.observe(x0[:, loop.pose_index]))  # counted: one render
    return int(img.shape[1]), int(img.shape[2])


def condition_partner(variant, others: dict) -> list[tuple[str, tuple]]:
    """The other variants (name -> variant) that differ from `variant` by one sensor setting."""
    found = []
    for n, v in others.items():
        if v is None or n == variant.name:
            continue
        c = one_condition(variant, v)
        if c is not None:
            found.append((n, c))
    return found

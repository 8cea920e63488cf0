"""Train TinyTaxiNet on images rendered by the `sapien-runway` sensor, collected as TaxiNet's were.

    python -m visreach.plugins.policies.tiny_taxinet.train --out specs/models/tiny_taxinet.pt \
        [--samples N] [--times-of-day 9 14 18.5 21] [--epochs E] [--seed S] [--workers W] [--data cache.npz]

The training states lie along TaxiNet's 20 sinusoidal taxiing runs (see `recipe.py`), repeated under
each time of day; each image is labelled with its true cte = px (m) and he = theta (deg), reduced to
the 128 TinyTaxiNet features, and the 128-16-8-8-2 network is trained with Adam on the (per-output
normalised) mean squared error on the CPU. Validation: whole stretches of every run held out. Then
the network is evaluated off its training distribution, on states drawn uniformly over the
verification box under each time of day, region by region (see `evaluation.py`). The weights (a
state_dict, `torch.save`) and a JSON record (recipe, sensor, errors, timings, command) are written.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from . import evaluation, recipe as recipes
from .network import LAYERS, OUTPUTS, TinyTaxiNet
from .preprocess import tiny_taxinet_features

STATES = ("px", "py", "theta")
VERIFY_BOX = {"px": (-11.0, 11.0), "py": (100.0, 250.0), "theta": (-30.0, 30.0)}
DEFAULT_TIMES = (9.0, 14.0, 18.5, 21.0)  # morning, afternoon, dusk (sun just set), night


def _round(d: dict[str, float], digits: int = 4) -> dict[str, float]:
    return {k: round(float(v), digits) for k, v in d.items()}


# -- data ---------------------------------------------------------------------------------------


def box_states(n: int, seed: int, box: dict[str, tuple[float, float]] = VERIFY_BOX) -> np.ndarray:
    """n states [n, 3] (px m, py m, theta deg) drawn uniformly over the box."""
    rng = np.random.default_rng(seed)
    lo = np.array([box[s][0] for s in STATES])
    hi = np.array([box[s][1] for s in STATES])
    return lo + (hi - lo) * rng.random((n, len(STATES)))


def labels_of(states: np.ndarray) -> np.ndarray:
    """The network's targets: cte = px (m), he = theta (deg)."""
    return np.stack([states[:, 0], states[:, 2]], axis=1).astype(np.float32)


def make_system(spec_dir: Path | None = None):
    from visreach.core.contracts import System

    return System(
        states=STATES,
        controls=("phi",),
        parameters={"v": 5.0, "L": 5.0},
        dynamics={},
        spec_dir=spec_dir or Path.cwd(),
        depends_on=STATES,
    )


def make_sensor(sensor_config: dict):
    from visreach.plugins.sensors.sapien_runway import RunwaySensor

    return RunwaySensor(RunwaySensor.Config(**sensor_config), make_system())


def _render_part(args) -> np.ndarray:
    index, states, times, sensor_config, crop, chunk, pin = args
    if pin and hasattr(os, "sched_setaffinity"):
        cores = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cores[index % len(cores)]})
    torch.set_num_threads(1)
    out = np.empty((len(states), 128), dtype=np.float32)
    t0 = time.perf_counter()
    done = 0
    for tod in sorted(set(times.tolist())):
        where = np.flatnonzero(times == tod)
        sensor = make_sensor({**sensor_config, "time_of_day": float(tod)})
        try:
            for start in range(0, len(where), chunk):
                rows = where[start : start + chunk]
                out[rows] = tiny_taxinet_features(sensor.observe(states[rows]), crop).numpy()
                done += len(rows)
                if index == 0 and (done // chunk) % 10 == 0:
                    rate = done / max(time.perf_counter() - t0, 1e-9)
                    print(f"  worker 0: {done}/{len(states)} images ({rate:.0f}/s)", flush=True)
        finally:
            sensor.close()
    return out


def render_features(
    states: np.ndarray,
    times: np.ndarray,
    sensor_config: dict,
    crop=None,
    workers: int = 1,
    chunk: int = 256,
    pin: bool = True,
) -> np.ndarray:
    """Render each state at its time of day with the sapien-runway sensor (`sensor_config` gives the
    rest of its config) and reduce it to TinyTaxiNet features [n, 128]."""
    parts = np.array_split(np.arange(len(states)), max(1, workers))
    jobs = [(i, states[p], np.asarray(times)[p], sensor_config, crop, chunk, pin) for i, p in enumerate(parts) if len(p)]
    if len(jobs) == 1:
        return _render_part(jobs[0])
    import multiprocessing as mp

    with mp.get_context("spawn").Pool(len(jobs)) as pool:
        return np.concatenate(pool.map(_render_part, jobs), axis=0)


def cached_features(path: Path | None, key: str, meta: dict, states, times, render, log=print):
    """Features from the `--data` cache when it holds this part (`key`) with the same states, times
    and meta, else rendered and added to the cache. Returns (features, render seconds)."""
    stored = dict(np.load(path)) if path and path.exists() else {}
    if f"{key}_features" in stored:
        same = (
            stored[f"{key}_states"].shape == states.shape
            and np.allclose(stored[f"{key}_states"], states)
            and np.array_equal(stored[f"{key}_times"], times)
            and json.loads(str(stored[f"{key}_meta"])) == meta
        )
        if same:
            log(f"read {len(states)} rendered {key} samples from {path}")
            return stored[f"{key}_features"], float(stored[f"{key}_seconds"])
    t0 = time.perf_counter()
    features = render(states, times)
    seconds = time.perf_counter() - t0
    log(f"rendered {len(states)} {key} images in {seconds:.0f} s", flush=True)
    if path:
        path.parent.mkdir(parents=True, exist_ok=True)
        stored.update({f"{key}_states": states, f"{key}_times": times, f"{key}_features": features,
                       f"{key}_seconds": seconds, f"{key}_meta": json.dumps(meta)})
        tmp = path.with_name(path.name + ".part.npz")
        np.savez_compressed(tmp, **stored)
        os.replace(tmp, path)
    return features, seconds


# -- training -----------------------------------------------------------------------------------


@dataclass
class FitResult:
    model: TinyTaxiNet
    best_epoch: int
    history: list[tuple[int, float, float]]  # (epoch, train loss, val loss), normalised MSE


def rmse(model: torch.nn.Module, features: torch.Tensor, labels: torch.Tensor) -> dict[str, float]:
    """Root mean squared error of each output, in its unit (cte m, he deg)."""
    with torch.no_grad():
        err = model(features) - labels
    return {name: float(v) for name, v in zip(OUTPUTS, err.pow(2).mean(0).sqrt())}


def fit(
    train_x: torch.Tensor,
    train_y: torch.Tensor,
    val_x: torch.Tensor,
    val_y: torch.Tensor,
    epochs: int = 200,
    seed: int = 0,
    batch_size: int = 128,
    lr: float = 3e-3,
    weight_decay: float = 0.0,
    log_every: int = 20,
    log=print,
) -> FitResult:
    """Adam on the MSE of outputs normalised by the label spread; keeps the best-validation epoch.

    The last layer is initialised to output the label mean, scaled by the label spread, so both
    outputs (m and deg) start on an equal footing.
    """
    torch.manual_seed(seed)
    model = TinyTaxiNet()
    mean = train_y.mean(0)
    std = train_y.std(0).clamp_min(1e-6)
    last = model.net[-1]
    with torch.no_grad():
        last.weight.mul_(std[:, None])
        last.bias.copy_(mean)
    opt = torch.optim.Adam(model.parameters(), lr=lr, weight_decay=weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, epochs), eta_min=lr * 0.02)
    gen = torch.Generator().manual_seed(seed)
    n = len(train_x)

    def loss_of(x, y):
        return (((model(x) - y) / std) ** 2).mean()

    best = (math.inf, 0, None)
    history = []
    for epoch in range(1, epochs + 1):
        model.train()
        perm = torch.randperm(n, generator=gen)
        total = 0.0
        for start in range(0, n, batch_size):
            idx = perm[start : start + batch_size]
            loss = loss_of(train_x[idx], train_y[idx])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
        sched.step()
        model.eval()
        with torch.no_grad():
            val = float(loss_of(val_x, val_y)) if len(val_x) else total / n
        history.append((epoch, total / n, val))
        if val < best[0]:
            best = (val, epoch, {k: v.clone() for k, v in model.state_dict().items()})
        if log and (epoch == 1 or epoch % log_every == 0 or epoch == epochs):
            log(f"  epoch {epoch:4d}  train loss {total / n:.4f}  val loss {val:.4f}")
    model.load_state_dict(best[2])
    model.eval()
    return FitResult(model=model, best_epoch=best[1], history=history)


# -- command ------------------------------------------------------------------------------------


def _parse(argv: Sequence[str] | None):
    p = argparse.ArgumentParser(
        prog="python -m visreach.plugins.policies.tiny_taxinet.train",
        description="Render images along TaxiNet's sinusoidal taxiing runs and train TinyTaxiNet (128-16-8-8-2) on the CPU.",
    )
    p.add_argument("--out", required=True, type=Path, help="weights file to write (state_dict); its record goes to .json beside it")
    p.add_argument("--samples", type=int, default=20000, help="training images (train + validation), spread over the runs")
    p.add_argument("--times-of-day", type=float, nargs="+", default=list(DEFAULT_TIMES), metavar="HOURS",
                   help="sensor time_of_day of the conditions; every run is repeated under each (default 9 14 18.5 21)")
    p.add_argument("--py-range", type=float, nargs=2, default=[40.0, 330.0], metavar=("START", "END"),
                   help="downtrack stretch (m) each run taxis")
    p.add_argument("--speed-range", type=float, nargs=2, default=[3.0, 5.0], metavar=("LO", "HI"), help="taxi speeds (m/s)")
    p.add_argument("--weave-period", type=float, default=24.0, help="period of the heading weave (s)")
    p.add_argument("--centring", type=float, default=0.5, help="deg of heading command per metre off a run's centre")
    p.add_argument("--eval-samples", type=int, default=600,
                   help="states drawn uniformly over the verification box per time of day, to measure errors off the training runs (0: none)")
    p.add_argument("--epochs", type=int, default=150)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--crop", type=int, nargs=4, metavar=("LEFT", "TOP", "RIGHT", "BOTTOM"), default=None,
                   help="crop box of the sensor image (the policy's crop must then match); default: whole image")
    p.add_argument("--workers", type=int, default=1, help="render processes, each pinned to its own core")
    p.add_argument("--threads", type=int, default=1, help="torch threads for training")
    p.add_argument("--batch-size", type=int, default=128)
    p.add_argument("--lr", type=float, default=3e-3)
    p.add_argument("--data", type=Path, default=None,
                   help="cache of the rendered features (.npz): the parts that match are read, the others rendered and added")
    return p.parse_args(argv)


def _without_data(argv: list[str]) -> list[str]:
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a == "--data":
            skip = True
        elif not a.startswith("--data="):
            out.append(a)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    from visreach.core.errors import UserError

    try:
        return _main(argv)
    except UserError as exc:  # e.g. no Vulkan device for the sensor: a message, not a traceback
        print(f"error: {exc}", file=sys.stderr)
        return 1


def recipe_of(args) -> recipes.Recipe:
    return recipes.Recipe(
        runs=recipes.taxinet_runs(), times_of_day=tuple(float(t) for t in args.times_of_day),
        py_range=tuple(args.py_range), speed_range=tuple(args.speed_range), period=args.weave_period,
        centring=args.centring,
    )


def _main(argv: Sequence[str] | None = None) -> int:
    args = _parse(argv)
    n_traj = len(recipes.taxinet_runs()) * len(args.times_of_day)
    if args.samples < 10 * n_traj:
        print(f"error: --samples must be at least {10 * n_traj} (10 frames per run and time of day)", file=sys.stderr)
        return 1
    torch.set_num_threads(max(1, args.threads))
    t_start = time.perf_counter()
    recipe = recipe_of(args)
    data = recipes.collect(recipe, args.samples, args.seed)
    states, times = data.states, data.time_of_day
    crop = tuple(args.crop) if args.crop else None
    base = {}  # the sensor's defaults; time_of_day per sample

    def render(s, t):
        print(f"rendering {len(s)} images ({len(set(t.tolist()))} times of day, {args.workers} worker(s)) ...", flush=True)
        return render_features(s, t, base, crop, workers=args.workers)

    meta_key = {"sensor": base, "crop": crop and list(crop)}
    features, render_s = cached_features(args.data, "train", {**meta_key, "recipe": recipe.to_json()}, states, times, render)
    eval_states = np.concatenate([box_states(args.eval_samples, args.seed + 1000 + i) for i in range(len(args.times_of_day))])
    eval_times = np.repeat(np.asarray(args.times_of_day, float), args.eval_samples)
    eval_features, eval_s = (None, 0.0)
    if args.eval_samples:
        eval_features, eval_s = cached_features(args.data, "eval", meta_key, eval_states, eval_times, render)

    val = recipes.validation_mask(data)
    x = torch.as_tensor(features, dtype=torch.float32)
    y = torch.as_tensor(labels_of(states), dtype=torch.float32)
    train_x, train_y, val_x, val_y = x[~val], y[~val], x[val], y[val]
    print(f"training on {len(train_x)} samples, validating on {len(val_x)} ({args.epochs} epochs) ...", flush=True)
    t_train = time.perf_counter()
    result = fit(train_x, train_y, val_x, val_y, epochs=args.epochs, seed=args.seed,
                 batch_size=args.batch_size, lr=args.lr)
    train_s = time.perf_counter() - t_train
    train_err, val_err = rmse(result.model, train_x, train_y), rmse(result.model, val_x, val_y)
    spread = {name: float(v) for name, v in zip(OUTPUTS, y.std(0))}
    with torch.no_grad():
        val_pred = result.model(val_x).numpy()
    on_runs = evaluation.by_time_and_region(val_pred, val_y.numpy(), states[val], times[val])
    print(f"best epoch {result.best_epoch}")
    print(f"train RMSE: cte {train_err['cte']:.3f} m, he {train_err['he']:.3f} deg")
    print(f"val   RMSE: cte {val_err['cte']:.3f} m, he {val_err['he']:.3f} deg")
    print(f"(label spread: cte {spread['cte']:.2f} m, he {spread['he']:.2f} deg)")
    print("errors on the training distribution (held-out stretches of the runs):")
    print(evaluation.table(on_runs))
    off_runs = None
    if eval_features is not None:
        with torch.no_grad():
            pred = result.model(torch.as_tensor(eval_features)).numpy()
        off_runs = evaluation.by_time_and_region(pred, labels_of(eval_states), eval_states, eval_times)
        print("errors off it (states uniform over the verification box):")
        print(evaluation.table(off_runs))

    out: Path = args.out
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save(result.model.state_dict(), out)
    from visreach.plugins.sensors.sapien_runway import RunwaySensor
    from visreach.plugins.sensors.sapien_runway.sensor import SCENE_VERSION

    total_s = time.perf_counter() - t_start
    meta = {
        "network": "TinyTaxiNet " + "-".join(map(str, LAYERS)) + " fully connected ReLU",
        "outputs": {"cte": "m", "he": "deg"},
        "weights": out.name,
        "samples": {"total": len(states), "train": len(train_x), "validation": len(val_x),
                    "evaluation": len(eval_states) if args.eval_samples else 0},
        "seed": args.seed,
        "recipe": recipe.to_json(),
        "validation": "the 3rd and 8th tenth of every run (whole stretches held out)",
        "sensor": {"type": "sapien-runway", "scene_version": SCENE_VERSION,
                   "config": RunwaySensor.Config(**base).model_dump(mode="json", exclude={"time_of_day"}),
                   "times_of_day": list(recipe.times_of_day)},
        "preprocess": {"type": "tiny-taxinet", "crop": list(crop) if crop else None},
        "training": {
            "optimizer": "Adam", "lr": args.lr, "schedule": "cosine", "loss": "MSE of outputs / label std",
            "epochs": args.epochs, "best_epoch": result.best_epoch, "batch_size": args.batch_size,
            "threads": args.threads,
        },
        "rmse": {"train": _round(train_err), "validation": _round(val_err)},
        "errors_on_runs": on_runs,
        "errors_in_box": off_runs,
        "regions": evaluation.REGIONS,
        "verification_box": {k: list(v) for k, v in VERIFY_BOX.items()},
        "label_std": _round(spread),
        "seconds": {"render": round(render_s, 1), "render_eval": round(eval_s, 1), "train": round(train_s, 1),
                    "total_this_run": round(total_s, 1)},
        "versions": {"torch": torch.__version__, "python": platform.python_version()},
        # --data (a render cache) does not change the result, so it is left out of the command
        "command": "python -m visreach.plugins.policies.tiny_taxinet.train " + " ".join(
            _without_data(sys.argv[1:] if argv is None else list(argv))
        ),
    }
    meta_path = out.with_suffix(".json")
    meta_path.write_text(json.dumps(meta, indent=2) + "\n")
    print(f"wrote {out} and {meta_path} (render {render_s:.0f} + {eval_s:.0f} s, train {train_s:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

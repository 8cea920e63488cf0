"""Train TinyTaxiNet on images rendered by the `sapien-runway` sensor.

    python -m visreach.plugins.policies.tiny_taxinet.train --out specs/models/tiny_taxinet.pt \
        [--samples N] [--epochs E] [--seed S] [--workers W] [--data cache.npz]

Renders a labelled data set (morning light, time_of_day 9.0 by default; states drawn uniformly over
px, py, theta, slightly wider than the verification box), reduces each image to the 128 TinyTaxiNet
features, trains the 128-16-8-8-2 network with Adam on the (per-output normalised) mean squared
error on the CPU, prints the train/validation RMSE of cte (m) and he (deg), and writes the weights
(a state_dict, `torch.save`) and a metadata JSON beside them (same name, `.json`).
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

from .network import LAYERS, OUTPUTS, TinyTaxiNet
from .preprocess import tiny_taxinet_features

STATES = ("px", "py", "theta")
# Slightly wider than the verification box px [-11, 11], py [100, 250], theta [-30, 30] so the
# network is not extrapolating at its edges.
DEFAULT_RANGES = {"px": (-12.0, 12.0), "py": (95.0, 255.0), "theta": (-32.0, 32.0)}
VERIFY_BOX = {"px": (-11.0, 11.0), "py": (100.0, 250.0), "theta": (-30.0, 30.0)}


def _round(d: dict[str, float], digits: int = 4) -> dict[str, float]:
    return {k: round(float(v), digits) for k, v in d.items()}


# -- data ---------------------------------------------------------------------------------------


def sample_states(n: int, seed: int, ranges: dict[str, tuple[float, float]] = DEFAULT_RANGES) -> np.ndarray:
    """n states [n, 3] (px m, py m, theta deg) drawn uniformly over `ranges`."""
    rng = np.random.default_rng(seed)
    lo = np.array([ranges[s][0] for s in STATES])
    hi = np.array([ranges[s][1] for s in STATES])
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
    index, states, sensor_config, crop, chunk, pin = args
    if pin and hasattr(os, "sched_setaffinity"):
        cores = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cores[index % len(cores)]})
    torch.set_num_threads(1)
    sensor = make_sensor(sensor_config)
    out = np.empty((len(states), 128), dtype=np.float32)
    t0 = time.perf_counter()
    try:
        for start in range(0, len(states), chunk):
            images = sensor.observe(states[start : start + chunk])
            out[start : start + len(images)] = tiny_taxinet_features(images, crop).numpy()
            done = start + len(images)
            if index == 0 and (done // chunk) % 10 == 0:
                rate = done / max(time.perf_counter() - t0, 1e-9)
                print(f"  worker 0: {done}/{len(states)} images ({rate:.0f}/s)", flush=True)
    finally:
        close = getattr(sensor, "close", None)
        if close:
            close()
    return out


def render_features(
    states: np.ndarray,
    sensor_config: dict,
    crop=None,
    workers: int = 1,
    chunk: int = 256,
    pin: bool = True,
) -> np.ndarray:
    """Render each state with the sapien-runway sensor and reduce it to TinyTaxiNet features [n, 128]."""
    parts = np.array_split(states, max(1, workers))
    jobs = [(i, p, sensor_config, crop, chunk, pin) for i, p in enumerate(parts) if len(p)]
    if len(jobs) == 1:
        return _render_part(jobs[0])
    import multiprocessing as mp

    with mp.get_context("spawn").Pool(len(jobs)) as pool:
        return np.concatenate(pool.map(_render_part, jobs), axis=0)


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
        description="Render a labelled runway data set and train TinyTaxiNet (128-16-8-8-2) on the CPU.",
    )
    p.add_argument("--out", required=True, type=Path, help="weights file to write (state_dict); metadata goes to .json beside it")
    p.add_argument("--samples", type=int, default=20000, help="images to render (train + validation)")
    p.add_argument("--epochs", type=int, default=150)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--val-fraction", type=float, default=0.2)
    p.add_argument("--time-of-day", type=float, default=9.0, help="sensor time_of_day (hours); 9.0 = morning")
    p.add_argument("--crop", type=int, nargs=4, metavar=("LEFT", "TOP", "RIGHT", "BOTTOM"), default=None,
                   help="crop box of the sensor image (the policy's crop must then match); default: whole image")
    p.add_argument("--workers", type=int, default=1, help="render processes, each pinned to its own core")
    p.add_argument("--threads", type=int, default=1, help="torch threads for training")
    p.add_argument("--batch-size", type=int, default=128)
    p.add_argument("--lr", type=float, default=3e-3)
    p.add_argument("--data", type=Path, default=None,
                   help="cache of the rendered features (.npz): read if it exists and matches, else written")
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


def _main(argv: Sequence[str] | None = None) -> int:
    args = _parse(argv)
    if args.samples < 10:
        print("error: --samples must be at least 10", file=sys.stderr)
        return 1
    torch.set_num_threads(max(1, args.threads))
    t_start = time.perf_counter()
    sensor_config = {"time_of_day": float(args.time_of_day)}
    states = sample_states(args.samples, args.seed)
    labels = labels_of(states)
    crop = tuple(args.crop) if args.crop else None

    features = None
    cached_render_s = None
    if args.data and args.data.exists():
        cached = np.load(args.data)
        if cached["states"].shape == states.shape and np.allclose(cached["states"], states) and json.loads(
            str(cached["meta"])
        ) == {"sensor": sensor_config, "crop": crop and list(crop)}:
            features = cached["features"]
            cached_render_s = float(cached["render_seconds"]) if "render_seconds" in cached else None
            print(f"read {len(features)} rendered samples from {args.data}")
    t_render = time.perf_counter()
    sensor_full = None
    if features is None:
        print(f"rendering {args.samples} images (time_of_day {args.time_of_day}, {args.workers} worker(s)) ...", flush=True)
        features = render_features(states, sensor_config, crop, workers=args.workers)
        render_s = time.perf_counter() - t_render
        print(f"rendered in {render_s:.0f} s", flush=True)
        if args.data:
            args.data.parent.mkdir(parents=True, exist_ok=True)
            np.savez_compressed(
                args.data, states=states, features=features, render_seconds=render_s,
                meta=json.dumps({"sensor": sensor_config, "crop": crop and list(crop)}),
            )
    else:
        render_s = cached_render_s if cached_render_s is not None else time.perf_counter() - t_render
    try:
        from visreach.plugins.sensors.sapien_runway import RunwaySensor

        sensor_full = RunwaySensor.Config(**sensor_config).model_dump(mode="json")
    except Exception:  # the metadata is still useful without the full sensor config
        sensor_full = sensor_config

    n_val = max(1, int(round(args.samples * args.val_fraction)))
    x = torch.as_tensor(features, dtype=torch.float32)
    y = torch.as_tensor(labels, dtype=torch.float32)
    train_x, train_y, val_x, val_y = x[n_val:], y[n_val:], x[:n_val], y[:n_val]
    print(f"training on {len(train_x)} samples, validating on {len(val_x)} ({args.epochs} epochs) ...", flush=True)
    t_train = time.perf_counter()
    result = fit(train_x, train_y, val_x, val_y, epochs=args.epochs, seed=args.seed,
                 batch_size=args.batch_size, lr=args.lr)
    train_s = time.perf_counter() - t_train
    train_err = rmse(result.model, train_x, train_y)
    val_err = rmse(result.model, val_x, val_y)
    spread = {name: float(v) for name, v in zip(OUTPUTS, y.std(0))}
    val_states = states[:n_val]
    inside = np.all([(val_states[:, i] >= lo) & (val_states[:, i] <= hi)
                     for i, (lo, hi) in enumerate(VERIFY_BOX.values())], axis=0)
    box_err = rmse(result.model, val_x[inside], val_y[inside]) if inside.any() else None
    print(f"best epoch {result.best_epoch}")
    print(f"train RMSE: cte {train_err['cte']:.3f} m, he {train_err['he']:.3f} deg")
    print(f"val   RMSE: cte {val_err['cte']:.3f} m, he {val_err['he']:.3f} deg")
    if box_err:
        print(f"val   RMSE inside px [-11, 11], py [100, 250], theta [-30, 30] ({int(inside.sum())} samples): "
              f"cte {box_err['cte']:.3f} m, he {box_err['he']:.3f} deg")
    print(f"(label spread: cte {spread['cte']:.2f} m, he {spread['he']:.2f} deg)")

    out: Path = args.out
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save(result.model.state_dict(), out)
    total_s = time.perf_counter() - t_start + (render_s if cached_render_s is not None else 0.0)
    meta = {
        "network": "TinyTaxiNet " + "-".join(map(str, LAYERS)) + " fully connected ReLU",
        "outputs": {"cte": "m", "he": "deg"},
        "weights": out.name,
        "samples": {"total": args.samples, "train": len(train_x), "validation": len(val_x)},
        "seed": args.seed,
        "state_ranges": {k: list(v) for k, v in DEFAULT_RANGES.items()},
        "sensor": {"type": "sapien-runway", "config": sensor_full},
        "preprocess": {"type": "tiny-taxinet", "crop": list(crop) if crop else None},
        "training": {
            "optimizer": "Adam", "lr": args.lr, "schedule": "cosine", "loss": "MSE of outputs / label std",
            "epochs": args.epochs, "best_epoch": result.best_epoch, "batch_size": args.batch_size,
            "threads": args.threads,
        },
        "rmse": {"train": _round(train_err), "validation": _round(val_err),
                 "validation_in_verification_box": _round(box_err) if box_err else None},
        "verification_box": {k: list(v) for k, v in VERIFY_BOX.items()},
        "label_std": _round(spread),
        "seconds": {"render": round(render_s, 1), "train": round(train_s, 1), "total": round(total_s, 1)},
        "versions": {"torch": torch.__version__, "python": platform.python_version()},
        # --data (a render cache) does not change the result, so it is left out of the command
        "command": "python -m visreach.plugins.policies.tiny_taxinet.train " + " ".join(
            _without_data(sys.argv[1:] if argv is None else list(argv))
        ),
    }
    meta_path = out.with_suffix(".json")
    meta_path.write_text(json.dumps(meta, indent=2) + "\n")
    print(f"wrote {out} and {meta_path} (render {render_s:.0f} s, train {train_s:.0f} s, total {total_s:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

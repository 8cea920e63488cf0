"""Failure-driven retraining: fine-tune an estimator policy's network on the states where the closed
loop failed, labelled with their true values, mixed with the original training data (Chakraborty,
Gupta and Bansal 2024).

Works for any policy that exposes a torch `network`, its `preprocess(observations, crop, name)` and the
states its estimates estimate (`Policy.state_estimates`); writes a state_dict of the same architecture.
The safe records are labelled with their true states too, or (`safe_labels="original"`) with the original
network's own estimates: where the loop was safe the network is then taught to stay as it was, so that
retraining fixes the failures without moving the estimates that kept other states safe. Only
the data set's train split is trained on; its held-out split only measures the result (the error
before and after on held-out failing and safe records, in the record's `held_out`).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Callable

import numpy as np

from ..core.errors import UserError
from ..core.loader import Variant
from . import dataset
from .leakage import train_poses


def estimated_states(policy) -> dict[str, str]:
    """estimate name -> the state it estimates, as the policy declares it."""
    mapping = type(policy).state_estimates(policy.config)
    if not mapping:
        raise UserError(f"policy {policy.name!r} does not say which states its estimates estimate "
                        "(state_estimates), so its failures cannot be labelled for retraining")
    return dict(mapping)


def train_inputs(policy, records: dataset.Records, batch: int = 512):
    """The network inputs of the records' observations, through the policy's own preprocessing."""
    import torch

    crop = getattr(policy, "crop", None)
    parts = [policy.preprocess(records.observations[s:s + batch], crop, policy.name)
             for s in range(0, len(records.label), batch)]
    return torch.cat(parts) if parts else torch.zeros(0)


SAFE_LABELS = ("truth", "original")


def retrain(variant: Variant, data: Path, out: Path, original: Path | None = None, epochs: int = 40,
            lr: float = 5e-4, repeat: int = 4, seed: int = 0, log: Callable[[str], None] = print,
            leakage: dict | None = None, safe_labels: str = "truth", earlier: tuple[Path, ...] = ()) -> dict:
    """Fine-tune the variant's network on `data`'s train split (and the train splits of `earlier` data
    sets, as a DAgger loop aggregates its rounds), measure it on `data`'s held-out split, write it to `out`."""
    import torch

    if safe_labels not in SAFE_LABELS:
        raise UserError(f"--safe-labels: one of {', '.join(SAFE_LABELS)} (got {safe_labels!r})")

    t0 = time.perf_counter()
    parts = [(p, dataset.read(p, split=0)) for p in (data,) + tuple(earlier)]  # held-out splits never read here
    for p, part in parts:
        dataset.check_matches(part, variant, p)
    records = dataset.concat([part for _, part in parts])
    policy = variant.policy.create(variant.system)
    try:
        network = getattr(policy, "network", None)
        if not isinstance(network, torch.nn.Module) or not hasattr(policy, "preprocess"):
            raise UserError(f"policy {variant.policy.name!r} has no torch network to retrain "
                            "(retraining works for estimator policies such as tiny-taxinet)")
        mapping = estimated_states(policy)
        estimates = list(policy.estimates)
        cols = [records.names.index(mapping[e]) for e in estimates]
        fails = records.label
        if not fails.any():
            raise UserError(f"{data}: its train split holds no failing state to learn from")
        x_fail = train_inputs(policy, _subset(records, fails))
        y_fail = torch.as_tensor(records.states[fails][:, cols], dtype=torch.float32)
        xs, ys = [x_fail.repeat(repeat, *([1] * (x_fail.ndim - 1)))], [y_fail.repeat(repeat, 1)]
        x_safe = train_inputs(policy, _subset(records, ~fails))
        xs.append(x_safe)
        if safe_labels == "original":  # the untouched network's estimates: what kept these states safe
            with torch.no_grad():
                ys.append(network.to("cpu").eval()(x_safe).float())
        else:
            ys.append(torch.as_tensor(records.states[~fails][:, cols], dtype=torch.float32))
        n_orig = 0
        if original is not None:
            xo, yo = _original(original, records.names, variant.system.depends_on,
                               [mapping[e] for e in estimates], x_fail.shape[1:])
            xs.append(xo)
            ys.append(yo)
            n_orig = len(yo)
        x, y = torch.cat(xs), torch.cat(ys)
        net = network.to("cpu").train()
        std = y.std(0).clamp_min(1e-6)
        before = _rmse(net, x_fail, y_fail)
        held = dataset.read(data, split=1)  # measured on, never trained on
        held_sets = {kind: (train_inputs(policy, _subset(held, keep)),
                            torch.as_tensor(held.states[keep][:, cols], dtype=torch.float32))
                     for kind, keep in (("failing", held.label), ("safe", ~held.label)) if keep.any()}
        held_before = {kind: _rmse(net, hx, hy) for kind, (hx, hy) in held_sets.items()}
        opt = torch.optim.Adam(net.parameters(), lr=lr)
        gen = torch.Generator().manual_seed(seed)
        torch.manual_seed(seed)
        for epoch in range(epochs):
            order = torch.randperm(len(y), generator=gen)
            for s in range(0, len(y), 128):
                b = order[s:s + 128]
                opt.zero_grad()
                loss = (((net(x[b]) - y[b]) / std) ** 2).mean()
                loss.backward()
                opt.step()
            if (epoch + 1) % max(1, epochs // 5) == 0:
                log(f"retrain: epoch {epoch + 1}/{epochs}, loss {loss.item():.4f}")
        net.eval()
        after = _rmse(net, x_fail, y_fail)
        held_out = {"records": int(len(held.label)), "failing_records": int(held.label.sum())}
        for kind, (hx, hy) in held_sets.items():
            held_out[f"rmse_on_{kind}_before"] = dict(zip(estimates, held_before[kind]))
            held_out[f"rmse_on_{kind}_after"] = dict(zip(estimates, _rmse(net, hx, hy)))
        record = {"data": str(data), "earlier_data": [str(p) for p in earlier],
                  "original": str(original) if original else None, "epochs": epochs, "lr": lr,
                  "repeat": repeat, "seed": seed, "safe_labels": safe_labels, "failing_records": int(fails.sum()),
                  "safe_records": int((~fails).sum()), "original_records": n_orig,
                  "rmse_on_failing_before": dict(zip(estimates, before)),
                  "rmse_on_failing_after": dict(zip(estimates, after)),
                  "held_out": held_out,
                  # the check against the verifying spec, and the states trained on (mitigation.leakage)
                  "leakage": leakage or {"checked": False, "why": "no --verify spec given"},
                  "train_poses": train_poses(records.states, records.names),
                  "seconds": round(time.perf_counter() - t0, 1)}
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(f".{out.name}.tmp")
        torch.save({k: v.detach().cpu() for k, v in net.state_dict().items()}, tmp)
        tmp.replace(out)
        out.with_suffix(".json").write_text(json.dumps(record, indent=2) + "\n")
        return record
    finally:
        policy.close()


def _subset(records: dataset.Records, keep: np.ndarray) -> dataset.Records:
    from dataclasses import replace

    return replace(records, observations=records.observations[keep], states=records.states[keep],
                   label=records.label[keep], value=records.value[keep], variant=records.variant[keep],
                   split=records.split[keep])


def _original(path: Path, names, pose, labels, feature_shape):
    """A training cache: an npz with `states` and `features` (or the `train_` ones that the TinyTaxiNet
    training command writes with --data). Its states are the spec's (`names`) or the sensor's pose
    columns (`pose`, as a network's training cache holds them: a spec may add states the camera does not
    see, such as the speed); `labels` are the states the network estimates."""
    import torch

    try:
        with np.load(path) as z:
            prefix = "" if "states" in z.files else "train_"
            states, features = z[f"{prefix}states"], z[f"{prefix}features"]
    except (OSError, KeyError, ValueError) as exc:
        raise UserError(f"--original {path}: not a training cache with states and features ({exc})") from None
    columns = next((list(c) for c in (names, pose) if states.ndim == 2 and states.shape[1] == len(c)), None)
    if tuple(features.shape[1:]) != tuple(feature_shape) or columns is None or any(n not in columns for n in labels):
        raise UserError(f"--original {path}: its features {list(features.shape[1:])} and states "
                        f"{list(states.shape[1:])} do not match this policy's inputs {list(feature_shape)} and "
                        f"the spec's {len(names)} states ({', '.join(names)}) or the sensor's {len(pose)} "
                        f"({', '.join(pose)})")
    cols = [columns.index(n) for n in labels]
    return torch.as_tensor(features, dtype=torch.float32), torch.as_tensor(states[:, cols], dtype=torch.float32)


def _rmse(net, x, y) -> list[float]:
    import torch

    with torch.inference_mode():
        return [round(float(v), 4) for v in (net(x) - y).pow(2).mean(0).sqrt()]

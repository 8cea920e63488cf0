"""`visreach improve`: the mitigation loop as one command, round after round.

Round 0 is a finished verify run. Each round K then
  1. exports a BRT-labelled data set from round K-1's run (mitigation.dataset), leaving out every pose
     the round's spec verifies at (`dataset --avoid`), so no training image is a verification image;
  2. retrains the variant's network (mitigation.retrain) and/or trains its monitor
     (mitigation.monitor_training), starting from round K-1's;
  3. writes the round's spec (mitigation.round_spec), which names the new files, into RUN/improve/round-K/;
  4. re-verifies it on the same grid, and certifies it when asked (analysis.certify);
  5. records the tube, the vision-induced set, the cells fixed and newly failing against round 0, the
     held-out errors and the leakage check, in round-K/round.json, written last.

round.json is the round's "done". Every round carries the loop's identity (the spec's settings and
files, the --set values, the options, a digest of round 0's tubes), as results.h5 carries its spec's:
an interrupted loop resumes after its last finished round, and a loop whose spec, run or options have
changed is refused rather than mixed with the old rounds.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ..core.errors import UserError
from ..core.files import atomic_write
from ..core.loader import BASE_VARIANT, LoadedSpec, load_spec
from . import round_spec
from .watched import check_monitored, check_watched, watched_variant

MODES = ("retrain", "monitor", "both")
SUMMARY = "improve.json"
ROUND = "round.json"
FIGURE = "improve.png"
FORMAT = 1


@dataclass(frozen=True)
class Options:
    variant: str = BASE_VARIANT  # whose network (or monitor) is improved
    mode: str = "retrain"  # retrain the network, train the monitor, or both
    labels: str = ""  # monitor, both: the variant whose tube labels the data ("": the one running the watched policy alone)
    samples: int = 2000  # data set records per round
    sampling: str = "balanced"
    exclude_band: int = 1
    held_out: float = 0.2
    epochs: int = 40
    repeat: int = 4
    original: str = ""  # the network's original training cache, mixed in ("" for none)
    safe_labels: str = "truth"  # retrain: the safe records' labels, their true states or the original's estimates
    focus: bool = False  # failing records only where the reference's tube does not fail (the vision-induced)
    aggregate: bool = False  # retrain on every round's data so far (DAgger), not the round's alone
    regressions: bool = False  # a round's failing records start with the last round's new failures and their neighbours
    max_false_fire: float = 0.02  # monitor: the threshold is the held-out sweep's recommendation for this
    seed: int = 0


@dataclass(frozen=True)
class Plan:
    """What the loop verifies and trains, checked before anything is rendered."""

    variant: str  # improved
    labels: str  # whose tube labels the data
    network: str | None  # whose network is retrained (None: monitor only)
    reference: str | None  # for the vision-induced set
    verified: tuple[str, ...]  # each round's verify --variant list
    name: str  # the spec's own name (rounds are NAME-roundK)


def make_plan(loaded: LoadedSpec, datas: dict, options: Options, run: Path) -> Plan:
    from .retrain import SAFE_LABELS

    if options.mode not in MODES:
        raise UserError(f"--mode: one of {', '.join(MODES)} (got {options.mode!r})")
    if options.safe_labels not in SAFE_LABELS:  # before any round renders, not at its retraining
        raise UserError(f"--safe-labels: one of {', '.join(SAFE_LABELS)} (got {options.safe_labels!r})")
    v = options.variant
    if v not in loaded.variants:
        raise UserError(f"--variant: no variant named {v!r} (variants: {', '.join(loaded.variants)})")
    policy = loaded.variants[v].spec.policy.type
    labels = v
    if options.mode in ("monitor", "both"):
        check_monitored(loaded, v, "--variant",
                        f"--mode {options.mode} trains a monitor for a spec whose policy is `monitored` (its fallback "
                        "declared, as in specs/taxinet-recover.yaml); or use --mode retrain")
        if not options.labels:  # the variant that runs the watched policy alone, as the threshold sweep finds it
            labels = watched_variant(loaded, v, hint="the monitor learns where the watched policy alone fails from "
                                                     "its tube, or name one with --labels")
        else:
            labels = options.labels
            if labels not in loaded.variants:
                raise UserError(f"--labels: the monitor learns where the watched policy alone fails, from the tube of "
                                f"a variant with that policy; the spec has no variant {labels!r} "
                                f"(variants: {', '.join(loaded.variants)})")
            check_watched(loaded, v, labels, "--labels")
    if options.aggregate and options.mode == "monitor":
        raise UserError("--aggregate: only with --mode retrain or both (a monitor learns where the current loop "
                        "fails, which earlier rounds' labels no longer say)")
    if options.labels and options.mode == "retrain":
        raise UserError("--labels: only with --mode monitor or both (retraining learns from the variant's own tube)")
    if options.mode == "retrain" and policy == "monitored":
        raise UserError(f"--mode retrain: variant {v!r}'s policy is monitored; its network belongs to the watched "
                        "policy, whose failures another variant's tube holds: use --mode both (the network and "
                        "the monitor) or --mode monitor, with --labels naming that variant")
    network = None if options.mode == "monitor" else labels
    if network is not None:
        check_trainable(loaded.variants[network])
        round_spec.weights_holder(loaded.variants[network].spec.policy.model_dump(mode="json"),
                                  f"--variant {network}")
    missing = [n for n in dict.fromkeys([v, labels]) if n not in datas]
    if missing:
        raise UserError(f"--run {run}: holds no variant {', '.join(map(repr, missing))} (it has "
                        f"{', '.join(datas)}); verify it first: `visreach verify SPEC --out {run} "
                        + " ".join(f"--variant {n}" for n in missing) + "`")
    reference = loaded.reference if loaded.reference not in (None, v, labels) else None
    if reference is not None and reference not in datas:
        reference = None  # no round-0 reference to compare with: the vision-induced set is not counted
    verified = tuple(dict.fromkeys([v, labels] + ([reference] if reference else [])))
    return Plan(v, labels, network, reference, verified, loaded.name)


def check_trainable(variant) -> None:
    """Refuse a policy without a torch network that its own preprocessing feeds (a state feedback, say)."""
    import torch

    policy = variant.policy.create(variant.system)
    try:
        if not isinstance(getattr(policy, "network", None), torch.nn.Module) or not hasattr(policy, "preprocess"):
            raise UserError(f"--variant {variant.name}: policy {variant.policy.name!r} has no network to retrain "
                            "(improve retrains estimator policies such as tiny-taxinet; a state-feedback policy "
                            "reads the true state and has nothing to learn)")
    finally:
        policy.close()


def identity(loaded: LoadedSpec, datas: dict, plan: Plan, options: Options) -> dict:
    """What every round depends on; a loop resumes only with the same identity. The certificate is not
    part of it: it measures a round's tube without changing it, so a finished round is certified
    (again) when a later run of the loop asks for another certificate."""
    from ..core.run_identity import identity as variant_identity
    from .dataset import run_digest

    in_run = [n for n in plan.verified if n in datas]
    chosen = asdict(options)
    if not options.regressions:  # added later: a loop made before it was an option resumes as it was
        del chosen["regressions"]
    return {"format": FORMAT, "spec": {n: variant_identity(loaded.variants[n]) for n in plan.verified},
            "overrides": list(loaded.overrides), "options": chosen, "run": run_digest(datas, in_run)}


def digest(material: dict) -> str:
    return hashlib.sha256(json.dumps(material, sort_keys=True).encode()).hexdigest()[:16]


def _differences(stored: dict, current: dict) -> str:
    from ..core.run_identity import differences

    a, b = stored.get("options") or {}, current.get("options") or {}
    said = [f"options.{k} is {a.get(k)!r} there, {b.get(k)!r} here" for k in sorted(set(a) | set(b))
            if a.get(k) != b.get(k)]
    if stored.get("overrides") != current.get("overrides"):
        said.append(f"the --set values were {' '.join(stored.get('overrides') or []) or 'none'}")
    for name in sorted(set(stored.get("spec", {})) | set(current.get("spec", {}))):
        lines = differences(stored.get("spec", {}).get(name, {}), current.get("spec", {}).get(name, {}))
        said += [f"variant {name}: {line}" for line in lines]
    if stored.get("run") != current.get("run"):
        said.append("round 0's run has other tubes or grids")
    return "; ".join(said[:6]) or "its recorded identity differs"


def counts(tube0: np.ndarray, tube: np.ndarray, ref: np.ndarray | None, ref0: np.ndarray | None,
           periodic) -> dict:
    """One round's tube against round 0's, cell by cell (grid nodes)."""
    from .dataset import near_boundary

    newly = tube & ~tube0
    out = {"tube_cells": int(tube.sum()), "tube_fraction": float(tube.mean()), "cells": int(tube.size),
           "fixed": int((tube0 & ~tube).sum()), "newly_failing": int(newly.sum()),
           # more than one cell from round 0's boundary: not a boundary wobble of the grid
           "newly_failing_far": int((newly & ~near_boundary(tube0, 1, periodic)).sum())}
    if ref is not None:
        vision = tube & ~ref
        out["vision_induced"] = int(vision.sum())
        if ref0 is not None:
            vision0 = tube0 & ~ref0
            out["vision_induced_round0"] = int(vision0.sum())
            out["vision_induced_removed"] = int((vision0 & ~tube).sum())
    return out


def check(loaded: LoadedSpec, run: Path, rounds: int, options: Options) -> tuple[dict, Plan]:
    """Refuse what the loop cannot do (before anything is written): round 0's data and the plan."""
    from ..analysis.data import from_h5
    from ..core.run_identity import check_run_folder

    if rounds < 1:
        raise UserError(f"--rounds: at least 1 (got {rounds})")
    check_run_folder(loaded, Path(run))  # a run of another spec, or of other settings, is refused here
    datas = from_h5(Path(run), loaded)
    return datas, make_plan(loaded, datas, options, Path(run))


def improve(loaded: LoadedSpec, run: Path, out: Path, rounds: int, options: Options, certify=None,
            workers: int | None = None, verify: Callable | None = None, log: Callable[[str], None] = print,
            reporter=None, checked: tuple[dict, Plan] | None = None, until_clean: bool = False) -> dict:
    """Run rounds 1..`rounds` (those finished are kept), write `out`/improve.json and the figure; return the
    summary. `certify`: an analysis.certify.Options to certify each round's tube with, or None.
    `verify(spec, out, workers=, variants=, log=, reporter=)` re-verifies a round (default: results
    only, core.engine.verify; the CLI passes one that writes the report too). `checked`: what
    `check` returned for these arguments, so that round 0's run is not read and checked twice.
    `until_clean`: stop after the first round with no newly failing cell (a later round, trained from a
    tube with nothing newly broken to learn from, can break some again); it changes no round, so it is
    not part of the loop's identity."""
    from ..core.run_identity import check_run_folder

    run, out = Path(run), Path(out)
    datas, plan = checked if checked is not None else check(loaded, run, rounds, options)
    material = identity(loaded, datas, plan, options)
    key = digest(material)
    summary_path = out / SUMMARY
    if summary_path.exists():
        try:
            stored = json.loads(summary_path.read_text())
        except (OSError, ValueError) as exc:
            raise UserError(f"{summary_path}: cannot be read ({exc}); remove {out} to start again") from None
        if stored.get("identity_digest") != key:
            raise UserError(f"{out}: an improve loop made with other settings than these is there "
                            f"({_differences(stored.get('identity', {}), material)}); its rounds would mix with "
                            f"these. Remove {out} or pass another --out")
    zero = _round_zero(datas, plan)
    records = [zero]
    summary = {"format": FORMAT, "spec": str(loaded.file), "run": str(run), "variant": plan.variant,
               "mode": options.mode, "labels": plan.labels, "reference": plan.reference,
               "verified": list(plan.verified), "identity_digest": key, "identity": material, "rounds": records}
    _write_summary(out, summary)  # first: a half-done round 1 is this loop's too, and refused to another
    prev_loaded, prev_run = loaded, run
    for k in range(1, rounds + 1):
        folder = out / f"round-{k}"
        finished = _finished(folder, key)
        if finished is not None:
            derived = load_spec(folder / round_spec.FILE)
            check_run_folder(derived, folder / "run")  # its files are still those it was verified with
            log(f"improve: round {k} was finished before: kept")
            if certify is not None and (finished.get("certificate") or {}).get("options") != asdict(certify):
                finished["certificate"] = _certify(derived, folder / "run", plan.variant, certify, workers, log)
                atomic_write(folder / ROUND, json.dumps(finished, indent=2) + "\n")
        else:
            started = time.perf_counter()
            finished = _round(k, loaded, prev_loaded, prev_run, folder, datas, plan, options, certify, key,
                              workers, verify or _results_only, log, reporter)
            derived = load_spec(folder / round_spec.FILE)
            log(f"improve: round {k} done in {time.perf_counter() - started:.1f} s")
        records.append(finished)
        _write_summary(out, summary)
        prev_loaded, prev_run = derived, folder / "run"
        if until_clean and finished.get("newly_failing") == 0 and k < rounds:
            log(f"improve: round {k} has no newly failing cell: stopping (--until-clean) before round {k + 1}")
            break
    figure(records, out / FIGURE)
    return summary


def _round_zero(datas: dict, plan: Plan) -> dict:
    d = datas[plan.variant]
    ref = datas[plan.reference].tube if plan.reference else None
    record = {"round": 0, "run": None, **counts(d.tube, d.tube, ref, ref, d.grid.periodic)}
    if plan.labels != plan.variant:
        record["labels_tube_fraction"] = float(datas[plan.labels].tube.mean())
    return record


def _finished(folder: Path, key: str) -> dict | None:
    path = folder / ROUND
    if not path.exists():
        return None
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError):
        return None  # half a record is no record: the round is done again
    if record.get("identity_digest") != key:
        raise UserError(f"{path}: this round was made by an improve loop with other settings; remove {folder.parent} "
                        "or pass another --out")
    return record


def _results_only(spec, out, workers=None, variants=None, log=print, reporter=None):
    from ..core.engine import verify

    return verify(spec, out, workers, variants, reporter, log=log)


def _round(k, loaded, prev_loaded, prev_run, folder, datas, plan, options, certify, key, workers, verify, log,
           reporter) -> dict:
    from ..analysis.data import from_h5
    from . import dataset, leakage

    times = {}
    folder.mkdir(parents=True, exist_ok=True)
    # 1. the data: round K-1's tube labels, no pose that the round's verify renders
    t = time.perf_counter()
    data = folder / "data.h5"
    log(f"improve: round {k}: data set from {prev_run} ({options.samples} records of variant {plan.labels})")
    first, what = None, ""
    if options.regressions and k > 1:
        what = f"round {k - 1}'s failing nodes that round 0 kept safe, and their neighbours"

        def first(name, prev):  # on the previous round's data, as the export reads it
            mask = regressions(datas[name], prev)
            log(f"improve: round {k}: {int(mask.sum())} nodes are {what}; their failing ones come first")
            return mask
    exported = dataset.export(prev_loaded, prev_run, data, dataset.Options(
        variants=(plan.labels,), samples=options.samples, sampling=options.sampling,
        exclude_band=options.exclude_band, held_out=options.held_out, seed=options.seed + k,
        avoid=f"{loaded.name} (its sample grids)", focus=plan.reference if options.focus else "", first=what),
        log=log, reporter=reporter, avoid=loaded, first=first)
    times["dataset_s"] = round(time.perf_counter() - t, 1)
    # with --aggregate, the earlier rounds' data sets are trained on too: their train splits were checked in
    # their rounds against the same verification grids, and are checked again here, together
    earlier = tuple(folder.parent / f"round-{j}" / "data.h5" for j in range(1, k)) if options.aggregate else ()
    read = [dataset.read_states(p, split=0) for p in (data,) + earlier]
    train_states, names = np.concatenate([r[0] for r in read]), read[0][1]
    trained_on = f"round {k}'s train split" + (f" and rounds 1-{k - 1}'s" if earlier else "")
    leak = leakage.check(train_states, names, loaded, trained_on)
    leakage.refuse(leak, False, option="improve")
    # 2-3. train, and the round's spec that names what was trained
    t = time.perf_counter()
    spec_data = round_spec.repoint(round_spec.raw(prev_loaded), prev_loaded.spec_dir, folder)
    record = {"round": k, "run": str(folder / "run"), "spec": str(folder / round_spec.FILE),
              "data": {**{k2: exported[k2] for k2 in ("records", "fails", "safe", "held_out")},
                       "trained_on": len(train_states), "aggregated_rounds": list(range(1, k)) if earlier else []},
              "leakage": {"shared_poses": leak.get("shared_poses", 0), "checked": leak["checked"],
                          "said": leakage.describe(leak)}}
    changed = []
    if plan.network is not None:
        from .retrain import retrain

        weights = folder / "network.pt"
        log(f"improve: round {k}: retraining {plan.network}'s network ({options.epochs} epochs)")
        r = retrain(prev_loaded.variants[plan.network], data, weights,
                    Path(options.original) if options.original else None, epochs=options.epochs,
                    repeat=options.repeat, seed=options.seed + k, log=log, leakage=leak,
                    safe_labels=options.safe_labels, earlier=earlier)
        for name in dict.fromkeys([plan.variant, plan.network]):
            holder = round_spec.weights_holder(round_spec.policy_of(spec_data, name), f"--variant {name}")
            holder["weights"] = weights.name
        record["network"] = {"weights": weights.name, "held_out": r["held_out"],
                             "rmse_on_failing_train_before": r["rmse_on_failing_before"],
                             "rmse_on_failing_train_after": r["rmse_on_failing_after"], "seconds": r["seconds"]}
        changed.append(f"{plan.network}'s network retrained")
    if options.mode in ("monitor", "both"):
        from .monitor_training import train as train_monitor

        monitor = folder / "monitor.pt"
        log(f"improve: round {k}: training {plan.variant}'s monitor ({options.epochs} epochs)")
        config = round_spec.policy_of(spec_data, plan.variant)["config"]
        current = float(config.get("threshold", 0.5))
        # measured at the spec's threshold too, so the record says what it does where none is recommended
        m = train_monitor(data, monitor, epochs=options.epochs, seed=options.seed + k, threshold=current,
                          max_false_fire=options.max_false_fire, log=log, leakage=leak)
        atomic_write(monitor.with_suffix(".json"), json.dumps(m, indent=2) + "\n")
        config["classifier"] = monitor.name
        chosen = m.get("recommended_threshold")
        threshold = config["threshold"] = chosen if chosen is not None else current
        at = next((p for p in m.get("sweep", []) if p["threshold"] == threshold), m["held_out"])
        record["monitor"] = {"classifier": monitor.name, "threshold": threshold,
                             "threshold_from": "held-out sweep" if chosen is not None else "the spec (no threshold "
                             f"keeps false fires within {options.max_false_fire:.1%})",
                             "held_out": {k2: at[k2] for k2 in ("precision", "recall", "fires_on_safe") if k2 in at},
                             "seconds": m["seconds"]}
        changed.append(f"{plan.variant}'s monitor retrained")
    times["training_s"] = round(time.perf_counter() - t, 1)
    path = round_spec.write(spec_data, folder, f"{plan.name}-round{k}",
                            f"Round {k} of `visreach improve` on spec {plan.name} ({loaded.file}), starting from "
                            f"round {k - 1}'s run {prev_run}: {', '.join(changed)}.")
    derived = load_spec(path)
    # the spec that will verify: no training state may sit on its poses (the data left them out)
    leakage.refuse(leakage.check(train_states, names, derived, trained_on), False, option="improve")
    # 4. re-verify on round 0's grid
    t = time.perf_counter()
    log(f"improve: round {k}: verifying {', '.join(plan.verified)} of {path}")
    verify(derived, folder / "run", workers=workers, variants=list(plan.verified), log=log, reporter=reporter)
    times["verify_s"] = round(time.perf_counter() - t, 1)
    if certify is not None:
        t = time.perf_counter()
        record["certificate"] = _certify(derived, folder / "run", plan.variant, certify, workers, log)
        times["certify_s"] = round(time.perf_counter() - t, 1)
    # 5. against round 0
    now = from_h5(folder / "run", derived)
    d0, d = datas[plan.variant], now[plan.variant]
    if d.tube.shape != d0.tube.shape:
        raise UserError(f"{folder / 'run'}: solved on another grid than round 0 ({d.tube.shape} vs {d0.tube.shape})")
    ref = now[plan.reference].tube if plan.reference else None
    ref0 = datas[plan.reference].tube if plan.reference else None
    record.update(counts(d0.tube, d.tube, ref, ref0, d0.grid.periodic))
    if plan.labels != plan.variant:
        record["labels_tube_fraction"] = float(now[plan.labels].tube.mean())
    record["seconds"] = times
    record["verify_command"] = (f"visreach verify {path} --out {folder / 'run'} "
                                + " ".join(f"--variant {n}" for n in plan.verified))
    record["identity_digest"] = key
    atomic_write(folder / ROUND, json.dumps(record, indent=2) + "\n")  # last: the round is done
    return record


def regressions(zero, prev) -> np.ndarray:
    """Where the previous round fails and round 0 did not, grown by one cell (max-norm, theta wrapping):
    the new failures and the states beside them. Their own nodes may be verification poses, which a data
    set leaves out; their neighbours that are not let the network see what it got wrong there."""
    from .dataset import grow

    if prev.tube.shape != zero.tube.shape:
        raise UserError(f"--regressions: the previous round was solved on another grid than round 0 "
                        f"({prev.tube.shape} vs {zero.tube.shape})")
    return grow(prev.tube & ~zero.tube, 1, zero.grid.periodic)


def _certify(derived: LoadedSpec, run: Path, variant: str, certify, workers, log) -> dict:
    """`visreach certify` of the round's tube (written into its run, as certify writes), and its numbers."""
    from ..analysis.certify import certify as run_certify
    from ..analysis.data import from_h5

    c = run_certify(derived, from_h5(run, derived), run, [variant], certify, workers=workers or 1, log=log)[variant]
    out = {k: c[k] for k in ("samples", "samples_failed", "outliers", "epsilon", "beta", "level", "certified_cells",
                             "complement_cells", "certified_fraction_of_complement", "sentence") if k in c}
    return out | {"options": asdict(certify)}


def _write_summary(out: Path, summary: dict) -> None:
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / SUMMARY, json.dumps(summary, indent=2) + "\n")


def table(records: list[dict]) -> list[str]:
    """The per-round lines the command prints at the end."""
    # "left the tube" counts every cell round 0 failed from, also where the ideal loop fails too; the
    # vision-induced ones removed are the fix the mitigation is judged by
    rows = [("round", "tube", "vision-induced", "vision-induced removed", "left the tube", "newly failing (>1 cell)",
             "held-out RMSE on failing", "certified")]
    for r in records:
        later = r["round"] > 0
        net = r.get("network", {}).get("held_out", {}).get("rmse_on_failing_after")
        error = ", ".join(f"{k} {v:g}" for k, v in net.items()) if net else "-"
        if "monitor" in r:
            h = r["monitor"]["held_out"]
            error += f"; monitor recall {h.get('recall', 0):.2f} at {r['monitor']['threshold']:g}"
        cert = r.get("certificate")
        rows.append((str(r["round"]), f"{r['tube_fraction']:.2%} ({r['tube_cells']:,})",
                     f"{r['vision_induced']:,}" if "vision_induced" in r else "-",
                     _removed(r) if later else "-",
                     f"{r['fixed']:,}" if later else "-",
                     f"{r['newly_failing']:,} ({r['newly_failing_far']:,})" if later else "-", error,
                     f"{cert['certified_fraction_of_complement']:.1%}" if cert else "-"))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    return ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in rows]


def _removed(r: dict) -> str:
    if "vision_induced_removed" not in r:
        return "-"
    share = r["vision_induced_removed"] / max(r["vision_induced_round0"], 1)
    return f"{r['vision_induced_removed']:,} ({share:.1%})"


def figure(records: list[dict], path: Path) -> None:
    """Tube and vision-induced cells per round, with the cells fixed and newly failing against round 0."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = [r["round"] for r in records]
    fig, (a, b) = plt.subplots(1, 2, figsize=(8, 3), dpi=110)
    a.plot(k, [100 * r["tube_fraction"] for r in records], "o-", label="tube")
    if all("vision_induced" in r for r in records):
        a.plot(k, [100 * r["vision_induced"] / r["cells"] for r in records], "s--", label="vision-induced")
    a.set_xlabel("round")
    a.set_ylabel("% of the grid")
    a.set_xticks(k)
    a.legend()
    b.bar([x - 0.2 for x in k[1:]], [r["fixed"] for r in records[1:]], 0.4, label="fixed vs round 0")
    b.bar([x + 0.2 for x in k[1:]], [r["newly_failing"] for r in records[1:]], 0.4, label="newly failing")
    top = max([r["fixed"] for r in records[1:]] + [r["newly_failing"] for r in records[1:]] + [1])
    for r in records[1:]:  # the counts that matter most are the ones too small to see as bars
        b.annotate(f"{r['newly_failing']:,}", (r["round"] + 0.2, r["newly_failing"] + 0.02 * top), ha="center",
                   va="bottom", fontsize=8, color="C1")
    b.set_xlabel("round")
    b.set_ylabel("cells")
    b.set_xticks(k[1:] or [1])
    b.set_ylim(0, 1.12 * top)  # room for the counts above the bars
    b.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=2, frameon=False, fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)

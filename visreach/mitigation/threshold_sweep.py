"""A monitor's threshold measured in the closed loop, without new renders (issue 25, "threshold sweep").

A `monitored` run stores, per sampled state, the classifier's score (`monitor_score`) and the field
f(x, pi(x)) of the monitored loop at the run's threshold t. At a threshold t' >= t the loop is the
same except at the states whose score lies in [t, t') (and whose monitor is armed): there the fallback no longer acts and the
inner policy alone steers, and the inner policy alone is another variant of the run (e.g.
`unmonitored`), sampled at the same states from the same observations. So the loop's field at t' is
the run's monitored field where score >= t' or score < t, and the inner variant's field where
t <= score < t'; solved with the monitored variant's own problem and solver, it is the tube that
re-verifying at t' would give. Below t the fallback's controls were never sampled at the states it
would take over, so lower thresholds need new renders and are refused.

Only uniform fields qualify: adaptive sampling picks its nodes from each loop's own tube, so the
loop at another threshold would have sampled other nodes.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ..core.errors import UserError
from ..core.loader import LoadedSpec, Variant
from .watched import check_monitored, watched_variant

Log = Callable[[str], None]
SMALL_AXIS = 16  # a non-pose axis with at most this many nodes gets a false-fire rate per node


@dataclass(frozen=True)
class SweepPoint:
    threshold: float
    tube: np.ndarray  # bool, the solve grid: the monitored loop's tube at this threshold
    record: dict  # the JSON figures


@dataclass(frozen=True)
class Sweep:
    variant: str
    inner: str
    reference: str | None
    run_threshold: float
    points: tuple[SweepPoint, ...]
    record: dict  # everything but the points' tubes

    def point(self, threshold: float) -> SweepPoint:
        for p in self.points:
            if p.threshold == threshold:
                return p
        raise KeyError(threshold)


def default_thresholds(run_threshold: float) -> list[float]:
    """The run's threshold and a ladder towards 1, closing the gap 1 - t by fixed factors, and 1 itself
    (the monitor then fires only where its score rounds to 1)."""
    gap = 1.0 - run_threshold
    factors = (0.8, 0.6, 0.4, 0.3, 0.2, 0.1, 0.05, 0.02, 0.01, 0.005, 0.002, 0.001, 0.0)
    out = [run_threshold] + [round(1.0 - gap * f, 12) for f in factors]
    return sorted(set(t for t in out if run_threshold <= t <= 1.0))


def inner_variant(loaded: LoadedSpec, name: str) -> str:
    """The variant that is `name`'s inner policy alone (watched.watched_variant), for the sweep."""
    check_monitored(loaded, name, "--variant", "the sweep varies a monitor's threshold")
    return watched_variant(loaded, name, hint="the sweep takes the inner policy's field from it, or re-verify with "
                                              "each threshold you want (--set on policy.config.threshold)")


def _uniform(v: Variant) -> None:
    if v.spec.analysis.sampling.mode != "uniform":
        raise UserError(
            f"variant {v.name} was sampled adaptively: its nodes follow its own tube, so the monitored loop at "
            "another threshold would have sampled other nodes and the run's fields cannot answer for it. Re-run "
            "with uniform sampling (--set analysis.sampling.mode=uniform), or re-verify with each threshold you "
            "want (--set on the variant's policy.config.threshold)")


def stored_field(v: Variant, run: Path, recorded: str | None = None) -> dict[str, np.ndarray]:
    """The variant's field as the run sampled it (float64, from RUN/fields), grid-shaped; read only, never
    sampled. The store is found by the field's key, else by the name the run's summary.json records
    (`recorded`): a key holds the spec's resolved file paths, so a run read through a copy of its spec
    in another folder has other keys."""
    import h5py

    from ..core.engine import make_plan
    from ..core.sampling.identity import FieldId
    from ..core.store import FieldStore

    plan = make_plan(v, v.sample_grid)
    fields = Path(run) / "fields"
    path = fields / f"field-{FieldId.of(v, plan).key}.h5"
    if not path.exists() and recorded:
        path = fields / Path(recorded).name
    if not path.exists():
        raise UserError(f"{fields}: variant {v.name}'s field store is not in the run (the sweep renders nothing); "
                        f"re-run `visreach verify` into {run} with the same --set values")
    try:
        with h5py.File(path, "r") as fh:
            key = str(fh.attrs.get("key", ""))
    except OSError as exc:
        raise UserError(f"{path}: variant {v.name}'s field store cannot be read ({exc})") from None
    diagnostics = v.policy.registration.cls.diagnostics_for(v.policy.config)
    store = FieldStore(path, plan, v.grid.ndim, len(v.system.controls), tuple(diagnostics), key)
    problem = store.problem()
    if problem:
        raise UserError(f"{path}: not variant {v.name}'s field store (it {problem})")
    try:
        raw = store.read(complete=True)  # every batch checked against its digest
    except UserError as exc:
        raise UserError(f"{exc} (variant {v.name}; the sweep renders nothing: finish the run with "
                        "`visreach verify` first)") from None
    return {k: plan.to_grid(x) for k, x in raw.items()}


def _same_as_results(v: Variant, run: Path, stored: dict[str, np.ndarray]) -> None:
    """The store is the field results.h5 holds (which keeps it as float32), so the sweep starts from the
    run that was solved, not from another store left in the folder."""
    import h5py

    with h5py.File(Path(run) / "results.h5", "r") as fh:
        g = fh[v.name]
        same = np.array_equal(stored["field"].astype(np.float32), g["field"][...]) and all(
            np.array_equal(stored[f"diagnostics/{d}"], g[f"diagnostics/{d}"][...]) for d in g.get("diagnostics", {}))
    if not same:
        raise UserError(f"{run}: variant {v.name}'s field store does not hold the field of its results.h5; "
                        "re-run `visreach verify` into the folder")


def _recorded_stores(run: Path) -> dict[str, str]:
    try:
        variants = json.loads((Path(run) / "summary.json").read_text()).get("variants", {})
        return {n: str(x["field_store"]) for n, x in variants.items() if x.get("field_store")}
    except (OSError, ValueError, AttributeError, TypeError):
        return {}


def _false_fires(fires: np.ndarray, safe: np.ndarray, v: Variant) -> dict:
    """How often the monitor fires on the sampled states the inner loop's tube calls safe: over all of
    them, and per node of each small axis the sensor does not see (e.g. per speed)."""
    out = {"safe_states": int(safe.sum()), "all": float(fires[safe].mean()) if safe.any() else None, "by_axis": {}}
    g = v.sample_grid
    for i, a in enumerate(g.axes):
        if a.name in v.system.depends_on or a.points > SMALL_AXIS:
            continue
        rates = {}
        for k, node in enumerate(a.nodes):
            at = (slice(None),) * i + (k,)
            s = safe[at]
            rates[f"{node:g}"] = float(fires[at][s].mean()) if s.any() else None
        out["by_axis"][a.name] = rates
    return out


def _armed(v: Variant) -> np.ndarray:
    """Where the variant's monitor may fire at all (its `armed`), on the sample grid."""
    g = v.sample_grid
    mask = v.policy.registration.cls.armed_at(v.policy.config, v.system, g.states())
    return mask.reshape(g.shape)


def _solve(v: Variant, field_: np.ndarray):
    from ..core.engine import solve_variant
    from ..core.progress import Reporter

    solution, _, _ = solve_variant(v, {"field": field_}, Reporter(enabled=False), check=True)
    return solution


def sweep(loaded: LoadedSpec, run: Path, name: str, thresholds: list[float] | None = None,
          log: Log = print, out: Path | None = None, max_false_fire: float = 0.02) -> Sweep:
    """The monitored variant `name`'s closed loop at each threshold, from the fields of the run in `run`.
    With `out`, the record (JSON) is rewritten after every threshold, so an interrupted sweep keeps the
    thresholds it finished."""
    from ..analysis.data import from_h5
    from ..analysis.failures import on_grid
    from ..core.horizon import describe
    from .dataset import near_boundary

    if name not in loaded.variants:
        raise UserError(f"--variant: no variant named {name!r} (variants: {', '.join(loaded.variants)})")
    v = loaded.variants[name]
    inner_name = inner_variant(loaded, name)
    inner = loaded.variants[inner_name]
    for x in (v, inner):
        _uniform(x)
    t0 = float(v.policy.config.threshold)
    wanted = default_thresholds(t0) if thresholds is None else sorted(set(float(t) for t in thresholds))
    bad = [t for t in wanted if not (0.0 <= t <= 1.0)]
    if bad:
        raise UserError(f"--thresholds: {', '.join(f'{t:g}' for t in bad)} is not a probability in [0, 1]")
    low = [t for t in wanted if t < t0]
    if low:
        raise UserError(
            f"--thresholds: {', '.join(f'{t:g}' for t in low)} is below the run's own threshold {t0:g}: there the "
            "fallback would act at states where the run sampled only the inner policy, and its controls there "
            "were never computed. That needs new renders: re-verify with --set policy.config.threshold=T "
            f"(on variant {name}'s policy), or re-run the whole run at the lowest threshold you want to sweep")
    datas = from_h5(Path(run), loaded)
    missing = [n for n in (name, inner_name) if n not in datas]
    if missing:
        raise UserError(f"{run}: the run holds no results of variant {', '.join(missing)}; verify it first")
    reference = loaded.reference if loaded.reference in datas else None

    recorded = _recorded_stores(run)
    mon, alone = stored_field(v, run, recorded.get(name)), stored_field(inner, run, recorded.get(inner_name))
    _same_as_results(v, run, mon)
    _same_as_results(inner, run, alone)
    score = np.asarray(mon["diagnostics/monitor_score"], dtype=np.float64)
    fired = np.asarray(mon["diagnostics/monitor_fires"]) > 0.5
    armed = _armed(v)
    if not np.array_equal(fired, (score >= t0) & armed):  # the stored field is not the one at the spec's threshold
        raise UserError(f"{run}: variant {name}'s stored fires do not match its threshold {t0:g}; re-run verify")
    base = datas[inner_name]
    tube0 = on_grid(base, v.grid)
    vision = None if reference is None else tube0 & ~on_grid(datas[reference], v.grid)
    band = near_boundary(tube0, 1, v.grid.periodic)
    safe = ~on_grid(base, v.sample_grid)
    record = {
        "spec": loaded.name, "variant": name, "inner": inner_name, "reference": reference,
        "run_threshold": t0, "run_tube_cells": int(datas[name].tube.sum()),
        "grid": dict(zip(v.grid.names, v.grid.shape)), "sample_grid": dict(zip(v.sample_grid.names, v.sample_grid.shape)),
        "horizon": float(v.spec.analysis.horizon), "solver": v.solver.name,
        "inner_tube_cells": int(tube0.sum()), "cells": int(tube0.size),
        "vision_induced_cells": None if vision is None else int(vision.sum()),
        "how": ("the monitored field where the score >= the threshold or < the run's threshold, the inner "
                "variant's field elsewhere; solved with the variant's problem and solver"),
        "complete": False, "points": [],
    }
    if reference is None:
        record["note"] = loaded.reference_note or f"the run holds no results of reference variant {loaded.reference}"
    points = []
    for k, t in enumerate(wanted):
        t1 = time.perf_counter()
        fires = (score >= t) & armed
        # where the run's monitor fired but this threshold's does not, the inner policy alone steers
        handed_back = fired & ~fires
        field_ = np.where(handed_back[..., None], alone["field"], mon["field"])
        solution = _solve(v, field_)
        tube = solution.failing(v.spec.analysis.type)
        new = tube & ~tube0
        check = solution.info.get("horizon_check", {})
        p = {"threshold": t, "fires": float(fires.mean()), "tube_cells": int(tube.sum()),
             "tube_volume_fraction": float(tube.mean()), "stop_reason": solution.stop_reason,
             "horizon_check": check, "newly_failing": int(new.sum()), "newly_failing_far": int((new & ~band).sum()),
             "false_fires": _false_fires(fires, safe, v), "solve_s": round(time.perf_counter() - t1, 3)}
        if vision is not None:
            removed = int((vision & ~tube).sum())
            p["vision_removed"] = removed
            p["vision_removed_share"] = removed / max(int(vision.sum()), 1)
        if t == t0:
            p["reproduces_run_tube"] = bool(np.array_equal(tube, datas[name].tube))
        points.append(SweepPoint(t, tube, p))
        record["points"].append(p)
        log(f"[{name}] threshold {t:g} ({k + 1}/{len(wanted)}): fires at {fires.mean():.1%} of the sampled states, "
            f"tube {tube.mean():.2%}"
            + ("" if vision is None else f", {p['vision_removed']:,} of {int(vision.sum()):,} vision-induced cells "
               f"removed ({p['vision_removed_share']:.1%})")
            + f", {p['newly_failing']:,} newly failing ({p['newly_failing_far']:,} > 1 cell from the boundary)"
            + ("" if p["false_fires"]["all"] is None else f", false fires {p['false_fires']['all']:.1%}")
            + f", horizon check {check.get('status', '?')} in {p['solve_s']:.1f} s")
        warning = describe(check, f"{name} at threshold {t:g}") if check else None
        if warning:
            log(warning)
        if out is not None:
            write_record(record, out)
    record["recommended"] = recommend(record["points"], max_false_fire)
    record["complete"] = True
    if out is not None:
        write_record(record, out)
    return Sweep(name, inner_name, reference, t0, tuple(points), record)


def recommend(points: list[dict], max_false_fire: float) -> dict:
    """Per false-fire measure (over all sampled safe states; at each small unseen axis's last node, e.g.
    the top speed), the threshold that removes the most vision-induced cells (the lowest on a tie) with
    false fires at or under `max_false_fire` and no newly failing cell more than one cell from the
    boundary; None where none qualifies."""
    measures = {"all": lambda p: p["false_fires"]["all"]}
    for axis, rates in (points[0]["false_fires"]["by_axis"] if points else {}).items():
        last = list(rates)[-1]
        measures[f"{axis}={last}"] = lambda p, axis=axis, last=last: p["false_fires"]["by_axis"][axis][last]
    out = {"max_false_fire": max_false_fire}
    for key, rate in measures.items():
        ok = [p for p in points if p.get("vision_removed") is not None and rate(p) is not None
              and rate(p) <= max_false_fire and p["newly_failing_far"] == 0]
        best = min(ok, key=lambda p: (-p["vision_removed"], p["threshold"]), default=None)
        out[key] = None if best is None else best["threshold"]
    return out


def write_record(record: dict, path: Path) -> None:
    from ..core.files import atomic_write

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    atomic_write(Path(path), json.dumps(record, indent=2) + "\n")

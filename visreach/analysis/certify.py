"""`visreach certify`: a scenario-optimisation certificate for a finished run's tube (docs/certify.md).

For each variant: N states drawn i.i.d. uniformly from the tube's complement are rolled out with the
real sensor and policy; the level correction delta makes the corrected safe set {margin > delta}
hold at most K failing samples, and then, with confidence 1 - beta, a fresh uniform state of the
complement is both in the corrected set and failing with probability at most epsilon. Beside the
guarantee, and apart from it: the tube's over-approximation rate (states drawn from the tube that in
fact succeed) and an audit of the band of cells either side of its boundary, with exact intervals.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import shlex
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..core import digests
from ..core.errors import UserError
from ..core.files import atomic_write
from .certificate import binomial_tail, clopper_pearson, level_correction, samples_needed
from .certify_rollouts import CHUNK, ExecutorRoller, LocalRoller, PoolRoller, load, save, store_path, stream_key
from .certify_sampling import DRAWN, EmptySet, StateSampler
from .trajectories import DEFAULT_DT

FOLDER = "certify"
RESULT = "certificate.json"
SHOWN = 50  # failing samples listed, with their commands
# per stream: where it draws, the options that set its count, and how to ask for fewer
STREAMS_TOLD = {
    "safe": ("tube's complement", "--epsilon, --confidence and --outliers ask",
             "raise --epsilon, lower --confidence or allow fewer --outliers"),
    "tube": ("tube", "--tube-samples asks", "ask fewer --tube-samples"),
    "band": ("band at the tube's boundary", "--band-samples asks", "ask fewer --band-samples"),
}


@dataclass(frozen=True)
class Options:
    epsilon: float = 0.01
    confidence: float = 0.999
    outliers: int = 0
    seed: int = 0
    tube_samples: int = 200
    band_samples: int = 200
    band_cells: int = 3
    dt: float = DEFAULT_DT

    @property
    def beta(self) -> float:
        return 1.0 - self.confidence

    @property
    def samples(self) -> int:
        return samples_needed(self.epsilon, self.beta, self.outliers)


def value_digest(data) -> str:
    return hashlib.sha256(np.ascontiguousarray(data.value, np.float64).tobytes()).hexdigest()[:16]


def check_run(loaded, datas: dict, run_dir: Path) -> None:
    """Refuse a run that another spec made (or this spec before its grid or plugins changed): its
    tube says nothing about this spec's closed loop."""
    import h5py

    with h5py.File(run_dir / "results.h5", "r") as fh:
        made_by = str(fh.attrs.get("spec_name", ""))
    if made_by != loaded.name:
        raise UserError(f"--run {run_dir}: this run was made from spec {made_by!r}, not {loaded.name!r}; certify a run "
                        f"of this spec (`visreach verify SPEC --out DIR`)")
    try:
        summary = json.loads((run_dir / "summary.json").read_text()).get("variants", {})
    except (OSError, ValueError):
        summary = {}
    for name, data in datas.items():
        v = loaded.variants.get(name)
        if v is None:
            continue
        if data.grid.names != v.grid.names or data.grid.shape != v.grid.shape or not all(
                math.isclose(a.lo, b.lo) and math.isclose(a.hi, b.hi) for a, b in zip(data.grid.axes, v.grid.axes)):
            raise UserError(f"--run {run_dir}: variant {name!r} was solved on another grid than this spec's "
                            f"({dict(zip(data.grid.names, data.grid.shape))} vs "
                            f"{dict(zip(v.grid.names, v.grid.shape))}); rerun verify, or pass the run's --set values")
        if data.mode != v.spec.analysis.type or not math.isclose(data.horizon, v.spec.analysis.horizon):
            raise UserError(f"--run {run_dir}: variant {name!r} was solved as a {data.mode} over {data.horizon:g} s; "
                            f"the spec asks for a {v.spec.analysis.type} over {v.spec.analysis.horizon:g} s")
        stored = summary.get(name, {}).get("plugins", {})
        for kind, choice in v.plugins.items():
            was = stored.get(kind)
            if was is not None and (was.get("name") != choice.name
                                    or was.get("config") != choice.config.model_dump(mode="json")):
                raise UserError(f"--run {run_dir}: variant {name!r}'s {kind} is not the one the run was made with "
                                f"({was.get('name')} vs {choice.name}, or its config changed); rerun verify")


def certify(loaded, datas: dict, run_dir: Path, variants: list[str], options: Options, workers: int = 1,
            log=print, spec_arg: str | None = None, executor=None) -> dict[str, dict]:
    """Certify each named variant of a finished run; the outcomes are kept under run_dir/certify/.
    `executor`: one that runs jobs (a `RayExecutor`) rolls the chunks out on its workers instead of
    this machine's, with the same outcomes (a chunk is one task, rolled out whole)."""
    folder = Path(run_dir) / FOLDER
    n = options.samples
    counts = {"safe": n, "tube": options.tube_samples, "band": options.band_samples}
    log(f"certify: epsilon {options.epsilon:g}, confidence {options.confidence:g} (beta {options.beta:.3g}), "
        f"{options.outliers} outlier(s) allowed: N = {n} rollouts from each tube's complement, plus "
        f"{options.tube_samples} from the tube and {options.band_samples} from the {options.band_cells}-cell band "
        f"at its boundary; seed {options.seed}; control held per {options.dt:g} s step")
    for stream, count in counts.items():
        if count > DRAWN:  # each stream draws at most DRAWN candidates: say so now, not after drawing them
            where, what, fix = STREAMS_TOLD[stream]
            raise UserError(f"{what} for {count:,} rollouts from the {where}, more than the "
                            f"{DRAWN:,} uniform states certify draws from the grid's box; {fix}")
    plans, samplers = {}, {}
    try:
        for name in variants:
            data = datas[name]
            if data.mode == "brs":
                raise UserError(f"--variant {name}: a brs tube holds the states in the set exactly at the horizon, "
                                "which a rollout's pass or fail does not certify; certify brt and brat runs")
            if data.variant is None:
                raise UserError(f"variant {name!r} is in the run but not in the spec")
            samplers[name] = s = StateSampler(data, options.band_cells)
            for stream, count in counts.items():
                chunks = math.ceil(count / CHUNK)
                try:
                    states = s.draw(stream, chunks * CHUNK, options.seed)
                except EmptySet as exc:
                    if stream == "safe" and exc.have:
                        raise UserError(f"variant {name}: N = {count:,} rollouts from the tube's complement, but only "
                                        f"{exc.have:,} of the {DRAWN:,} states drawn from the grid's box lie in it; "
                                        f"{STREAMS_TOLD['safe'][2]}") from None
                    if stream == "safe":
                        raise UserError(f"variant {name}: the tube covers the whole grid ({exc}); there is no safe "
                                        "set to certify") from None
                    log(f"certify: {name}: no {stream} states to draw ({exc})")
                    continue
                key = stream_key(data.variant, stream, options.seed, options.dt, data.value, options.band_cells)
                path = store_path(folder, name, stream)
                o = load(path, key, states)
                o.grow(chunks, states)
                plans[(name, stream)] = (o, path, chunks, count)
        if executor is not None:
            workers = executor.n_workers
        _announce(plans, datas, run_dir, workers, options.dt, log, getattr(executor, "where", ""))
        _roll(plans, loaded, options, workers, log, executor)
        out = {}
        for name in variants:
            out[name] = _result(name, datas[name], samplers[name], plans, options, run_dir, spec_arg or
                                str(loaded.file), loaded)
    finally:
        for s in samplers.values():
            s.close()
    write_outputs(run_dir, datas, out, loaded)
    return out


def _announce(plans, datas, run_dir: Path, workers: int, dt: float, log, where: str = "") -> None:
    new = sum(int((~o.done[:chunks]).sum()) * CHUNK for o, _, chunks, _ in plans.values())
    kept = sum(int(o.done[:chunks].sum()) * CHUNK for o, _, chunks, _ in plans.values())
    steps = {name: math.ceil(d.horizon / dt - 1e-9) for name, d in datas.items()}
    renders = sum(int((~o.done[:chunks]).sum()) * CHUNK * steps[name] for (name, _), (o, _, chunks, _) in plans.items()
                  if getattr(datas[name].variant.sensor.registration.cls, "renders", False))
    rate = _render_rate(run_dir, {n for n, d in datas.items()
                                  if getattr(d.variant.sensor.registration.cls, "renders", False)})
    # the verify run's rate is of all its workers together: a fair guess when certify has as many
    eta = f"; at the verify run's {rate:.0f} renders/s, about {renders / rate:.0f} s or less" if rate and renders else ""
    log(f"certify: {new} rollouts to run ({kept} kept from {run_dir / FOLDER}); at most {renders:,} renders "
        f"(one per live rollout per step of a rendering sensor){eta}, with {workers} worker(s){where}")


def _render_rate(run_dir: Path, rendering: set[str]) -> float | None:
    """Renders per second of sampling in the verify run, all workers together, over the variants whose
    sensor renders (a state sensor's observations would flatter it)."""
    try:
        variants = {k: v for k, v in json.loads((Path(run_dir) / "summary.json").read_text())["variants"].items()
                    if k in rendering}
        done = sum(sum(lv.get("rendered", 0) for lv in v.get("sampling", {}).get("levels", [])) for v in variants.values())
        seconds = sum(v.get("timings_s", {}).get("sampling_s", 0.0) for v in variants.values())
        return done / seconds if done > 0 and seconds > 1.0 else None
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def _roll(plans, loaded, options: Options, workers: int, log, executor=None) -> None:
    tasks = []
    for (name, stream), (o, path, chunks, _) in plans.items():
        for c in np.flatnonzero(~o.done[:chunks]):
            tasks.append(((name, stream, int(c)), name, o.x0[c * CHUNK:(c + 1) * CHUNK], options.dt))
    if not tasks:
        return
    if executor is not None and hasattr(executor, "map"):
        roller = ExecutorRoller(loaded, executor)
    elif workers > 1 and loaded.file is not None:
        roller = PoolRoller(loaded, workers)
    else:
        roller = LocalRoller(loaded)
    t0, finished = time.perf_counter(), [0, 0]
    last = [t0]

    def on_done(tag, failed, failure_time, renders, seconds):
        name, stream, c = tag
        o, path, _, _ = plans[(name, stream)]
        rows = slice(c * CHUNK, (c + 1) * CHUNK)
        o.failed[rows], o.failure_time[rows] = failed, failure_time
        o.done[c], o.renders[c], o.seconds[c] = True, renders, seconds
        save(path, o)
        finished[0] += 1
        finished[1] += renders
        now = time.perf_counter()
        if now - last[0] > 10 or finished[0] == len(tasks):
            last[0] = now
            log(f"certify: {finished[0] * CHUNK} of {len(tasks) * CHUNK} rollouts done, {finished[1]:,} observations, "
                f"{now - t0:.0f} s")

    try:
        roller.run(tasks, on_done)
    except KeyboardInterrupt:
        log(f"\ncertify: interrupted; the finished rollouts are kept in {Path(plans[next(iter(plans))][1]).parent}; "
            "run the same command again to resume")
        raise
    finally:
        roller.close()


def _state(data, x) -> dict[str, float]:
    return {a.name: float(v) for a, v in zip(data.grid.axes, x)}


def simulate_command(spec_arg: str, loaded, variant: str, state: dict, run_dir: Path, dt: float) -> str:
    at = ",".join(f"{k}={v!r}" for k, v in state.items())
    parts = ["visreach", "simulate", spec_arg, "--at", at, "--variant", variant, "--run", str(run_dir)]
    if dt != DEFAULT_DT:
        parts += ["--dt", f"{dt:g}"]
    for o in loaded.overrides:
        parts += ["--set", o]
    return " ".join(shlex.quote(p) for p in parts)


def _outcome(failed: bool, t: float, mode: str, horizon: float) -> str:
    if not failed:
        return "stays safe" if mode != "brat" else "reaches the goal safely"
    if not np.isfinite(t):
        return f"does not reach the goal within {horizon:g} s"
    return f"fails at t={t:.1f} s"


def _interval(k: int, n: int, confidence: float) -> dict:
    lo, hi = clopper_pearson(k, n, confidence)
    return {"count": int(k), "of": int(n), "rate": (k / n) if n else None, "interval": [lo, hi],
            "confidence": confidence}


def _result(name, data, sampler: StateSampler, plans, options: Options, run_dir: Path, spec_arg: str, loaded) -> dict:
    n, k, eps = options.samples, options.outliers, options.epsilon
    o = plans[(name, "safe")][0]
    x, failed, ft = o.x0[:n], o.failed[:n], o.failure_time[:n]
    margin = sampler.margin(x)
    delta = level_correction(margin[failed], k)
    node_margin = -np.asarray(data.value, np.float64) if data.mode == "brat" else np.asarray(data.value, np.float64)
    complement = ~np.asarray(data.tube, bool)
    certified = complement & (node_margin > delta)
    failing = []
    for i in np.flatnonzero(failed)[np.argsort(-margin[failed], kind="stable")][:SHOWN]:
        st = _state(data, x[i])
        failing.append({"state": st, "margin": float(margin[i]), "kept_as_outlier": bool(margin[i] > delta),
                        "rollout": _outcome(True, ft[i], data.mode, data.horizon),
                        "command": simulate_command(spec_arg, loaded, name, st, run_dir, options.dt)})
    res = {
        "variant": name, "mode": data.mode, "value_digest": value_digest(data),
        "options": asdict(options) | {"beta": options.beta},
        "samples": n, "outliers": k, "epsilon": eps, "beta": options.beta, "confidence": options.confidence,
        "bound": binomial_tail(n, k, eps),
        "level": delta,
        "certified_cells": int(certified.sum()), "complement_cells": int(complement.sum()),
        "certified_fraction_of_complement": float(certified.sum() / max(complement.sum(), 1)),
        "certified_fraction_of_grid": float(certified.mean()),
        "samples_failed": int(failed.sum()),
        "samples_failed_in_certified_set": int((failed & (margin > delta)).sum()),
        "complement_failure_rate": _interval(int(failed.sum()), n, options.confidence),
        "failing_samples": failing,
        "horizon": data.horizon, "dt": options.dt,
        "observations": 0, "renders": 0, "rollout_seconds": 0.0,
    }
    for stream in ("safe", "tube", "band"):
        if (name, stream) in plans:
            so, _, chunks, _ = plans[(name, stream)]
            res["observations"] += int(so.renders[:chunks].sum())
            res["rollout_seconds"] += float(so.seconds[:chunks].sum())
    # a state sensor's observations are not renders: count only what a rendering sensor drew
    if getattr(data.variant.sensor.registration.cls, "renders", False):
        res["renders"] = res["observations"]
    if (name, "tube") in plans:
        t, _, _, count = plans[(name, "tube")]
        saved = ~t.failed[:count]
        res["over_approximation"] = _interval(int(saved.sum()), count, options.confidence)
    if (name, "band") in plans:
        b, _, _, count = plans[(name, "band")]
        inside = sampler.in_tube(b.x0[:count])
        bf = b.failed[:count]
        res["boundary_audit"] = {
            "cells": options.band_cells,
            "in_tube_but_safe": _interval(int((inside & ~bf).sum()), int(inside.sum()), options.confidence),
            "outside_but_failing": _interval(int((~inside & bf).sum()), int((~inside).sum()), options.confidence),
            "disagree": _interval(int((inside != bf).sum()), count, options.confidence),
        }
    res["sentence"] = sentence(res)
    return res


def sentence(r: dict) -> str:
    """The guarantee in one plain sentence."""
    keep = r["certified_fraction_of_complement"]
    return (f"With confidence {r['confidence']:g}, a state drawn uniformly from the {r['variant']} tube's complement is "
            f"both in the certified set (value margin > {r['level']:.4g}, {keep:.1%} of the complement) and fails with "
            f"the real sensor and policy with probability at most {r['epsilon']:g} "
            f"({r['samples']} rollouts, {r['samples_failed']} failed, {r['outliers']} outlier(s) allowed).")


# --- the outputs: certify/certificate.json, results.h5, summary.json

def read_certificates(run_dir: Path, datas: dict | None = None) -> dict[str, dict]:
    """The stored certificates whose value function is still the run's (a re-verify voids them)."""
    try:
        stored = json.loads((Path(run_dir) / FOLDER / RESULT).read_text())
    except (OSError, ValueError):
        return {}
    if not isinstance(stored, dict):
        return {}
    if datas is None:
        return stored
    return {k: v for k, v in stored.items() if k in datas and v.get("value_digest") == value_digest(datas[k])}


def write_outputs(run_dir: Path, datas: dict, new: dict[str, dict], loaded) -> None:
    import h5py

    run_dir = Path(run_dir)
    certs = read_certificates(run_dir, datas) | new
    (run_dir / FOLDER).mkdir(parents=True, exist_ok=True)
    atomic_write(run_dir / FOLDER / RESULT, json.dumps(certs, indent=2) + "\n")
    # results.h5: per variant the certified level and the boolean grid array, in a copy renamed into place
    path = run_dir / "results.h5"
    buf = io.BytesIO(path.read_bytes())
    with h5py.File(buf, "r+") as fh:
        for name, c in certs.items():
            g = fh[name]
            data = datas[name]
            margin = -np.asarray(data.value, np.float64) if data.mode == "brat" else np.asarray(data.value, np.float64)
            cert = ~np.asarray(data.tube, bool) & (margin > c["level"])
            if "certified" in g:
                del g["certified"]
            ds = g.create_dataset("certified", data=cert, compression="gzip", compression_opts=1, shuffle=True)
            for i, s in enumerate(json.loads(g.attrs["states"])):
                ds.dims[i].attach_scale(g[f"grid/{s}"])  # the solve grid's nodes, as on `tube`
            g.attrs.update(certified_level=c["level"], certificate_epsilon=c["epsilon"], certificate_beta=c["beta"],
                           certificate_samples=c["samples"], certificate_outliers=c["outliers"])
        # The file was read with every checksum checked (from_h5), so sealing it again vouches only
        # for what was read and what is added here.
        digests.seal(fh)
    atomic_write(path, buf.getvalue())
    spath = run_dir / "summary.json"
    try:
        summary = json.loads(spath.read_text())
    except (OSError, ValueError):
        return
    for name, c in certs.items():
        if name in summary.get("variants", {}):
            summary["variants"][name]["certificate"] = {
                k: c.get(k) for k in ("samples", "outliers", "epsilon", "beta", "bound", "level", "samples_failed",
                                      "certified_cells", "certified_fraction_of_complement", "observations", "renders",
                                      "rollout_seconds")
            } | {k: c[k] for k in ("over_approximation", "boundary_audit") if k in c}
    atomic_write(spath, json.dumps(summary, indent=2) + "\n")

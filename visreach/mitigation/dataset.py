"""BRT-labelled observations from a finished run: what the sensor sees at grid states, with the tube's verdict.

The file (HDF5, format below and in docs/mitigation.md) is what a runtime monitor is trained on and what
failure-driven retraining fine-tunes with. States are grid nodes, so each label is the tube's own verdict
there, not an interpolation.

    /observations  [N, ...]  the sensor's observation at the state (images as uint8)
    /states        [N, n]    the state (attribute `names`)
    /label         [N]       1 where the tube says the state fails, 0 where it is safe
    /value         [N]       the value function there (the margin; <= 0 fails for brt)
    /variant       [N]       index into the root attribute `variants`
    /split         [N]       0 train, 1 held out (never read by training)
    root attributes: format, spec_name, fingerprint, run (digest of the labelling run's grids, tubes and
                     values), options (JSON), done (records rendered so far)
"""

from __future__ import annotations

import hashlib
import json
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ..core.errors import UserError
from ..core.loader import LoadedSpec, Variant

FORMAT = 1
SAMPLINGS = ("balanced", "stratified")


@dataclass(frozen=True)
class Options:
    variants: tuple[str, ...]
    samples: int = 2000
    sampling: str = "balanced"
    exclude_band: int = 0
    held_out: float = 0.2
    seed: int = 0
    batch: int = 256
    avoid: str = ""  # the spec whose verification poses are left out (`--avoid`), "" for none
    # a variant of the run (the ideal reference): no failing record where its tube fails too, so the
    # failures learnt from are the vision-induced ones, which a better estimate can fix ("" for all)
    focus: str = ""
    # what `first` holds where export is given it ("" for none): those failing nodes are exported
    # before any other failing node is drawn (improve --regressions: a round's new failures)
    first: str = ""


def fingerprint(variant: Variant) -> str:
    """What makes two specs' observations and labels comparable: states and ranges, sensor, failure set."""
    spec = variant.spec
    material = {
        # Not the number of points: labels from a fine run serve a coarse one and back.
        "states": {k: [list(v.range), v.periodic] for k, v in spec.system.states.items()},
        "sensor": spec.sensor.model_dump(mode="json"),
        "depends_on": list(variant.system.depends_on),
        "failure": spec.failure, "goal": spec.goal, "type": spec.analysis.type,
    }
    return hashlib.sha256(json.dumps(material, sort_keys=True).encode()).hexdigest()[:16]


def run_digest(datas: dict, variants) -> str:
    """What the labels are taken from: the chosen variants' grids, tubes and values. A file is resumed
    only from the run it was started from, so it never holds another run's labels."""
    h = hashlib.sha256()
    for name in variants:
        d = datas[name]
        h.update(json.dumps([name, [(a.name, a.lo, a.hi, a.points) for a in d.grid.axes]]).encode())
        h.update(np.ascontiguousarray(d.tube, dtype=bool).tobytes())
        h.update(np.ascontiguousarray(d.value, dtype=np.float64).tobytes())
    return h.hexdigest()[:16]


def grow(mask: np.ndarray, k: int, periodic: tuple[bool, ...]) -> np.ndarray:
    """True where a node lies within k cells (max-norm) of a True node; periodic axes wrap."""
    if k <= 0:
        return np.asarray(mask, bool).copy()
    from scipy.ndimage import maximum_filter

    mode = ["wrap" if p else "nearest" for p in periodic]
    return maximum_filter(np.asarray(mask, np.uint8), size=2 * k + 1, mode=mode).astype(bool)


def near_boundary(tube: np.ndarray, k: int, periodic: tuple[bool, ...]) -> np.ndarray:
    """True where a node lies within k cells (max-norm) of a node with the other verdict."""
    if k <= 0:
        return np.zeros(tube.shape, bool)
    tube = np.asarray(tube, bool)
    return grow(tube, k, periodic) & grow(~tube, k, periodic)


def select(tube: np.ndarray, value: np.ndarray, periodic, options: Options, seed: int,
           allowed: np.ndarray | None = None, first: np.ndarray | None = None) -> np.ndarray:
    """Flat node indices to export: balanced (half fail, half safe) or stratified (as the grid holds them),
    among the nodes `allowed` (default all); the failing nodes in `first` are taken before any other
    failing node is drawn."""
    rng = np.random.default_rng(seed)
    usable = ~near_boundary(tube, options.exclude_band, periodic)
    if allowed is not None:
        usable &= allowed.reshape(tube.shape)
    fails = np.flatnonzero(usable & tube)
    if first is not None:  # a random order with `first`'s nodes ahead, so a cut keeps them
        ahead = first.reshape(-1)[fails]
        fails = np.concatenate([rng.permutation(fails[ahead]), rng.permutation(fails[~ahead])])
    safe = np.flatnonzero(usable & ~tube)
    n = options.samples
    if options.sampling == "balanced":
        n_fail = min(len(fails), n // 2)
        n_safe = min(len(safe), n - n_fail)
        n_fail = min(len(fails), n - n_safe)
    else:
        pool = len(fails) + len(safe)
        n_fail = min(len(fails), int(round(n * len(fails) / max(pool, 1))))
        n_safe = min(len(safe), n - n_fail)
    chosen = fails[:n_fail] if first is not None else rng.choice(fails, n_fail, replace=False)
    picked = np.concatenate([chosen, rng.choice(safe, n_safe, replace=False)])
    return np.sort(picked)


def export(loaded: LoadedSpec, run: Path, out: Path, options: Options, log: Callable[[str], None] = print,
           reporter=None, avoid: LoadedSpec | None = None, first: Callable | None = None) -> dict:
    """Render and write the data set; resumes a file made with the same options. `reporter`: a
    core.progress.Reporter (default: silent). `avoid`: a spec whose verification poses (its variants'
    sample-grid nodes, mitigation.leakage) no record may sit on, so that a monitor or network trained
    on the file can be verified with that spec on images it never saw. `first(name, data)`: for a variant
    and its data in the run, a grid mask whose failing nodes are exported before the others are drawn
    (`options.first` says what it holds)."""
    import h5py

    from ..core.progress import Reporter

    from ..analysis.data import from_h5
    from ..analysis.failures import on_grid

    if options.sampling not in SAMPLINGS:
        raise UserError(f"--sampling: one of {', '.join(SAMPLINGS)} (got {options.sampling!r})")
    if not 0 <= options.held_out < 1:
        raise UserError(f"--held-out: a fraction in [0, 1) (got {options.held_out})")
    datas = from_h5(run, loaded)
    unknown = [v for v in options.variants if v not in datas or v not in loaded.variants]
    if unknown:
        raise UserError(f"--variant: {', '.join(unknown)} is not in both the spec and {run}/results.h5 "
                        f"(run has {', '.join(datas)})")
    plan = []
    for i, name in enumerate(options.variants):
        d, v = datas[name], loaded.variants[name]
        if d.grid.shape != v.grid.shape or d.grid.names != v.grid.names:
            raise UserError(f"{run}: variant {name!r} was solved on another grid than the spec gives; "
                            "pass the run's --set values")
        allowed = None
        if avoid is not None:
            from .leakage import verification_poses

            nodes = _node_states(d.grid, np.arange(d.tube.size))
            allowed = np.ones(d.tube.size, bool)
            for poses in verification_poses(avoid, tuple(v.system.states)):
                allowed &= poses.node_index(nodes, tuple(v.system.states)) < 0
            log(f"dataset: --avoid {avoid.name}: {int((~allowed).sum())} of {allowed.size} nodes of variant "
                f"{name!r} are its verification poses, left out")
        if options.focus:
            if options.focus not in datas:
                raise UserError(f"--focus: {options.focus!r} is not a variant of {run}/results.h5 "
                                f"(run has {', '.join(datas)})")
            both = (d.tube & on_grid(datas[options.focus], d.grid)).reshape(-1)
            allowed = ~both if allowed is None else allowed & ~both
            log(f"dataset: --focus {options.focus}: {int(both.sum())} of the {int(d.tube.sum())} failing nodes of "
                f"variant {name!r} fail with {options.focus} too, left out")
        ahead = None if first is None else first(name, d)
        if ahead is not None and ahead.shape != d.tube.shape:
            raise UserError(f"dataset: the nodes to take first ({options.first}) lie on another grid than "
                            f"variant {name!r}'s ({ahead.shape} vs {d.tube.shape})")
        if (ahead is None) != (not options.first):
            raise ValueError("dataset: `first` is given exactly when options.first says what it holds")
        idx = select(d.tube, d.value, d.grid.periodic, options, options.seed + i, allowed, ahead)
        plan.append((i, name, v, d, idx))
    total = sum(len(p[4]) for p in plan)
    if total == 0:
        raise UserError(f"{run}: no state to export (every state is within {options.exclude_band} cells of the boundary?)")
    chosen = asdict(options)
    if not options.first:  # added later: a file begun before it was an option resumes as it was
        del chosen["first"]
    meta = {"options": json.dumps(chosen), "spec_name": loaded.name,
            "fingerprint": fingerprint(loaded.variants[options.variants[0]]),
            "run": run_digest(datas, options.variants)}
    out.parent.mkdir(parents=True, exist_ok=True)
    fh = _open(out, meta)
    with fh, (reporter or Reporter(enabled=False)).task(
            "dataset", total=total, unit="records", completed=int(fh.attrs.get("done", 0))) as advance:
        done = int(fh.attrs.get("done", 0))
        if done:
            log(f"{out}: resuming at record {done} of {total}")
        offset = 0
        for i, name, v, d, idx in plan:
            states = _node_states(d.grid, idx)
            labels = d.tube.reshape(-1)[idx]
            values = d.value.reshape(-1)[idx]
            rng = np.random.default_rng(options.seed + 1000 + i)
            split = (rng.random(len(idx)) < options.held_out).astype(np.uint8)
            pose = [v.system.states.index(s) for s in v.system.depends_on]
            sensor = None
            try:
                for start in range(0, len(idx), options.batch):
                    stop = min(start + options.batch, len(idx))
                    if offset + stop <= done:
                        continue
                    lo = max(start, done - offset)
                    if sensor is None:
                        sensor = v.sensor.create(v.system)
                    obs = np.asarray(sensor.observe(states[lo:stop][:, pose]))
                    _append(fh, offset + lo, obs, states[lo:stop], labels[lo:stop], values[lo:stop], i,
                            split[lo:stop], total, v.system.states)
                    fh.attrs["done"] = offset + stop
                    fh.flush()
                    advance(stop - lo)
            finally:
                if sensor is not None:
                    sensor.close()
            offset += len(idx)
        fh.attrs["variants"] = json.dumps(list(options.variants))
        labels_all = fh["label"][...]
        split_all = fh["split"][...]
    return {"file": str(out), "records": total, "fails": int(labels_all.sum()),
            "safe": int(total - labels_all.sum()), "held_out": int(split_all.sum())}


def _node_states(grid, flat: np.ndarray) -> np.ndarray:
    multi = np.unravel_index(flat, grid.shape)
    return np.stack([grid.axes[k].nodes[multi[k]] for k in range(grid.ndim)], axis=1)


def _open(out: Path, meta: dict):
    import h5py

    if out.exists():
        try:
            fh = h5py.File(out, "a")
        except OSError as exc:
            raise UserError(f"{out}: exists but is not a readable data set ({exc}); remove it") from None
        same = all(fh.attrs.get(k) == v for k, v in meta.items() if k != "run") and \
            int(fh.attrs.get("format", 0)) == FORMAT
        if not same:
            fh.close()
            raise UserError(f"{out}: was made from another spec or with other options; remove it or choose "
                            "another --out (a data set resumes only with the options it was started with)")
        if fh.attrs.get("run") != meta["run"]:
            fh.close()
            raise UserError(f"{out}: was made from another run (other tubes or grid; or by an older visreach, "
                            "which did not record its run), so its labels are not this run's; remove it or "
                            "choose another --out")
        return fh
    fh = h5py.File(out, "w")
    fh.attrs["format"] = FORMAT
    for k, v in meta.items():
        fh.attrs[k] = v
    fh.attrs["done"] = 0
    return fh


def _append(fh, at, obs, states, labels, values, variant, split, total, names) -> None:
    if "observations" not in fh:
        chunk = (1,) + obs.shape[1:]
        fh.create_dataset("observations", shape=(total,) + obs.shape[1:], dtype=obs.dtype, chunks=chunk,
                          compression="gzip", compression_opts=4, fletcher32=True)
        fh.create_dataset("states", shape=(total, states.shape[1]), dtype="f8", fletcher32=True)
        fh["states"].attrs["names"] = json.dumps(list(names))
        fh.create_dataset("label", shape=(total,), dtype="u1", fletcher32=True)
        fh.create_dataset("value", shape=(total,), dtype="f4", fletcher32=True)
        fh.create_dataset("variant", shape=(total,), dtype="i2", fletcher32=True)
        fh.create_dataset("split", shape=(total,), dtype="u1", fletcher32=True)
    n = len(obs)
    if fh["observations"].shape[1:] != obs.shape[1:]:
        raise UserError(f"the sensor's observations changed shape ({fh['observations'].shape[1:]} -> {obs.shape[1:]})")
    fh["observations"][at:at + n] = obs
    fh["states"][at:at + n] = states
    fh["label"][at:at + n] = labels.astype(np.uint8)
    fh["value"][at:at + n] = values
    fh["variant"][at:at + n] = variant
    fh["split"][at:at + n] = split


@dataclass(frozen=True)
class Records:
    """A data set in memory (or the part asked for)."""

    observations: np.ndarray
    states: np.ndarray
    names: tuple[str, ...]
    label: np.ndarray
    value: np.ndarray
    variant: np.ndarray
    split: np.ndarray
    spec_name: str
    fingerprint: str
    variants: tuple[str, ...]


def read(path: Path, split: int | None = None) -> Records:
    """The records of a finished data set; `split` 0 (train) or 1 (held out) picks one part."""
    with _finished(path, split) as (fh, sel, part):
        return Records(
            observations=fh["observations"][sel] if len(sel) else fh["observations"][:0],
            states=fh["states"][...][sel], names=tuple(json.loads(fh["states"].attrs["names"])),
            label=fh["label"][...][sel].astype(bool), value=fh["value"][...][sel],
            variant=fh["variant"][...][sel], split=part[sel], spec_name=str(fh.attrs["spec_name"]),
            fingerprint=str(fh.attrs["fingerprint"]), variants=tuple(json.loads(fh.attrs["variants"])),
        )


def read_states(path: Path, split: int | None = None) -> tuple[np.ndarray, tuple[str, ...]]:
    """The records' states and the states' names, without their observations (a leakage check needs no
    images, and a data set's images are most of its bytes)."""
    with _finished(path, split) as (fh, sel, _):
        return fh["states"][...][sel], tuple(json.loads(fh["states"].attrs["names"]))


@contextmanager
def _finished(path: Path, split: int | None):
    """A finished data set, open: (the file, the indices of the records of `split`, every record's split)."""
    import h5py

    path = Path(path)
    if not path.exists():
        raise UserError(f"{path}: no such data set; make one with `visreach dataset SPEC --run DIR --out {path}`")
    try:
        with h5py.File(path, "r") as fh:
            if int(fh.attrs.get("format", 0)) != FORMAT or "label" not in fh:
                raise UserError(f"{path}: not a visreach data set (format {FORMAT})")
            total = len(fh["label"])
            if int(fh.attrs.get("done", 0)) < total:
                raise UserError(f"{path}: unfinished ({int(fh.attrs.get('done', 0))} of {total} records); "
                                "run the same `visreach dataset` command again to finish it")
            part = fh["split"][...]
            yield fh, np.flatnonzero(part == split if split is not None else np.ones(total, bool)), part
    except OSError as exc:
        raise UserError(f"{path}: damaged data set ({exc})") from None


def concat(parts: list[Records]) -> Records:
    """Several data sets' records as one (the first one's spec and fingerprint; check each against the
    variant with `check_matches` first)."""
    from dataclasses import replace

    first = parts[0]
    if len(parts) == 1:
        return first
    other = [i for i, p in enumerate(parts) if p.names != first.names or p.observations.shape[1:] != first.observations.shape[1:]]
    if other:
        raise UserError(f"data sets {other} hold other states or observations than the first "
                        f"({', '.join(first.names)}; {list(first.observations.shape[1:])})")
    return replace(first, **{f: np.concatenate([getattr(p, f) for p in parts])
                             for f in ("observations", "states", "label", "value", "variant", "split")})


def check_matches(records: Records, variant: Variant, path: Path) -> None:
    """Refuse a data set made from another spec's states, sensor or failure set."""
    if records.fingerprint != fingerprint(variant):
        raise UserError(f"{path}: this data set was made from spec {records.spec_name!r} with other states, "
                        f"sensor or failure set than variant {variant.name!r} of this spec; export one from this spec")

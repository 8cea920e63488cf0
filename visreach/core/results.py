"""The run's outputs: results.h5 (documented in docs/results.md) and summary.json.

Both are written with core.files (whole or not at all; a full disk is a user error naming the file).
results.h5 records each variant's spec identity (core.run_identity) and checksums (core.digests).
A `verify --variant` into a folder that holds a run of the same spec keeps the run's other variants
(`kept_variants` checks that they still match the spec before anything is sampled); it never drops
them silently.
"""

from __future__ import annotations

import json
import platform
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from .. import __version__
from . import digests
from .errors import UserError
from .files import atomic_h5, atomic_write
from .loader import LoadedSpec
from .run_identity import IDENTITY, RESULTS_FORMAT, check_format, check_run, identity_text


def write_results(loaded: LoadedSpec, results: list, out: Path) -> None:
    """results.h5 and summary.json of `results`, with the variants of the run already in `out` that
    are not among them (same spec, same settings: see kept_variants)."""
    out.mkdir(parents=True, exist_ok=True)
    fresh = [r.variant.name for r in results]
    kept = read_kept(loaded, out, kept_variants(loaded, out, fresh))
    order = [n for n in loaded.variants if n in fresh or n in kept]
    by_name = {r.variant.name: r for r in results} | kept
    everything = [by_name[n] for n in order]
    summary = summarize(loaded, everything)
    old = _old_summary(out)
    for name in kept:
        if name in old:
            summary["variants"][name] = old[name]
    atomic_h5(out / "results.h5", lambda fh: _fill_h5(loaded, everything, fh))
    atomic_write(out / "summary.json", json.dumps(summary, indent=2) + "\n")


def kept_variants(loaded: LoadedSpec, out: Path, fresh: list[str]) -> list[str]:
    """The variants of the run in `out` that a verify of only `fresh` keeps: none when `fresh` is every
    variant of the spec or `out` holds no run; else the others the run holds, once checked to be of this
    spec with the settings it gives now (a UserError otherwise, before anything is sampled)."""
    import h5py

    path = Path(out) / "results.h5"
    if set(loaded.variants) <= set(fresh) or not path.exists():
        return []
    why = "; verify every variant (no --variant) to replace the run, or pass another --out"
    try:
        fh = h5py.File(path, "r")
    except OSError as exc:
        raise UserError(f"{path}: holds a run that cannot be read ({exc}), so --variant cannot add to it{why}") from None
    with fh:
        try:
            check_format(fh, path)
            check_run(fh, loaded, path)
            names = json.loads(fh.attrs["variants"])
            for name in names:
                if name not in fresh:
                    _check_group(fh[name], path)
        except UserError as exc:
            raise UserError(f"--variant {' '.join(fresh)} would add to the run in {out}, but: {exc}{why}") from None
        except (KeyError, TypeError, ValueError):
            raise UserError(f"{path}: damaged results file (its variant list cannot be read){why}") from None
    return [n for n in names if n not in fresh]


def _check_group(g, path: Path) -> None:
    """Every checksum of a variant group: the kept variants are copied only when undamaged."""
    import h5py

    digests.check(g, None, path)
    objects = []
    g.visititems(lambda _name, obj: objects.append(obj))
    for obj in objects:
        digests.check(obj, obj[()] if isinstance(obj, h5py.Dataset) else None, path)


@dataclass
class _StoredSolution:
    value: np.ndarray
    time: float
    steps: int
    stop_reason: str
    snapshots: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)


@dataclass
class StoredResult:
    """A variant kept from the run already in the folder, in the shape write_results writes."""

    variant: object
    sampled: dict
    target: np.ndarray
    obstacle: np.ndarray | None
    solution: _StoredSolution
    failing: np.ndarray
    timings: dict = field(default_factory=dict)
    reused_field: bool = True
    store_path: Path | None = None
    levels: list = field(default_factory=list)

    @property
    def volume_fraction(self) -> float:
        return float(self.failing.mean())


def read_kept(loaded: LoadedSpec, out: Path, names: list[str]) -> dict[str, StoredResult]:
    """The `names` variants of out/results.h5, every dataset checked against its checksum."""
    if not names:
        return {}
    path = Path(out) / "results.h5"
    try:
        return _read_kept(loaded, path, names)
    except (KeyError, OSError, TypeError, ValueError) as exc:
        raise UserError(f"{path}: the run's variants {', '.join(names)} cannot be kept ({type(exc).__name__}: "
                        f"{exc}); verify every variant (no --variant), or pass another --out") from None


def _read_kept(loaded: LoadedSpec, path: Path, names: list[str]) -> dict[str, StoredResult]:
    import h5py

    kept = {}
    with h5py.File(path, "r") as fh:
        for name in names:
            g = fh[name]
            digests.check(g, None, path)

            def get(key, g=g):
                ds = g[key]
                values = ds[()]
                digests.check(ds, values, path)
                return values

            sampled = {"controls": get("controls"), "field": get("field")}
            for key in g.get("diagnostics", {}):
                sampled[f"diagnostics/{key}"] = get(f"diagnostics/{key}")
            snapshots = {float(g[f"snapshots/{k}"].attrs["time"]): get(f"snapshots/{k}")
                         for k in g.get("snapshots", {})}
            a = g.attrs
            # The horizon check travels with its tube: without it a kept variant would read as unchecked.
            info = {"horizon_check": json.loads(a["horizon_check"])} if "horizon_check" in a else {}
            solution = _StoredSolution(get("value"), float(a["time_reached"]), int(a["steps"]), str(a["stop_reason"]),
                                       snapshots, info)
            kept[name] = StoredResult(loaded.variants[name], sampled, get("target"),
                                      get("obstacle") if "obstacle" in g else None, solution,
                                      np.asarray(get("tube"), bool))
    return kept


def _old_summary(out: Path) -> dict:
    try:
        return dict(json.loads((Path(out) / "summary.json").read_text()).get("variants") or {})
    except (OSError, ValueError, AttributeError):
        return {}


def _fill_h5(loaded: LoadedSpec, results: list, fh: "h5py.File") -> None:
    fh.attrs["format"] = RESULTS_FORMAT
    fh.attrs["spec_name"] = loaded.name
    fh.attrs["visreach_version"] = __version__
    fh.attrs["variants"] = json.dumps([r.variant.name for r in results])
    fh.attrs["overrides"] = json.dumps(list(loaded.overrides))
    for r in results:
        g = fh.create_group(r.variant.name)
        v = r.variant
        scales = _coordinates(g, v)
        opts = dict(compression="gzip", compression_opts=1, shuffle=True)
        g.create_dataset("value", data=r.solution.value, **opts)
        g.create_dataset("tube", data=r.failing, **opts)
        g.create_dataset("target", data=r.target.astype(np.float32), **opts)
        if r.obstacle is not None:
            g.create_dataset("obstacle", data=r.obstacle.astype(np.float32), **opts)
        g.create_dataset("controls", data=r.sampled["controls"], **opts)
        g["controls"].attrs["names"] = json.dumps(list(v.system.controls))
        g.create_dataset("field", data=r.sampled["field"].astype(np.float32), **opts)
        for key, values in r.sampled.items():
            if key.startswith("diagnostics/"):
                g.create_dataset(key, data=values, **opts)
        for t, snap in sorted(r.solution.snapshots.items()):
            ds = g.create_dataset(f"snapshots/{len(g.get('snapshots', {}))}", data=snap, **opts)
            ds.attrs["time"] = t
        _attach(g, scales, v.system.states)
        g.attrs.update(
            mode=v.spec.analysis.type, horizon=v.spec.analysis.horizon, time_reached=r.solution.time,
            steps=r.solution.steps, stop_reason=r.solution.stop_reason, volume_fraction=r.volume_fraction,
            states=json.dumps(list(v.system.states)),
        )
        if "horizon_check" in r.solution.info:
            g.attrs["horizon_check"] = json.dumps(_plain(r.solution.info["horizon_check"]))
        g.attrs[IDENTITY] = identity_text(v)
    digests.seal(fh)


# The variant group's own datasets: a coordinate may not take one of these names.
_DATASETS = {"grid", "sample_grid", "value", "tube", "target", "obstacle", "controls", "field", "diagnostics",
             "snapshots"}


def _coordinates(g: "h5py.Group", v) -> dict[str, "h5py.Dataset"]:
    """The grids' nodes as HDF5 dimension scales, by dimension name: STATE (solve grid),
    STATE_sample (sample grid), control and component (the last axes of controls and field).

    netCDF readers (xarray with h5netcdf) name a dimension after its scale's dataset and look for it
    in the variable's group and above, so the scales sit in the variant group under their dimension
    names and `grid/STATE`, `sample_grid/STATE` are soft links to them. Where a state's name would
    clash with a dataset of the group, the scales are `grid/STATE`, `sample_grid/STATE` themselves
    (h5py still reads them; netCDF readers then see no coordinates)."""
    states = v.system.states
    names = [*states, *(f"{s}_sample" for s in states), "control", "component"]
    in_group = len(set(names)) == len(names) and not set(names) & _DATASETS
    scales = {}
    for folder, grid, suffix in (("grid", v.grid, ""), ("sample_grid", v.sample_grid, "_sample")):
        for a in grid.axes:
            dim = a.name + suffix
            ds = g.create_dataset(dim if in_group else f"{folder}/{a.name}", data=a.nodes)
            if in_group:
                g[f"{folder}/{a.name}"] = h5py.SoftLink(ds.name)
            if folder == "grid":
                ds.attrs.update(unit=a.unit, label=a.label, periodic=a.periodic)
            ds.make_scale(dim)
            scales[dim] = ds
    if in_group:
        for dim, labels in (("control", v.system.controls), ("component", [f"d{s}/dt" for s in states])):
            scales[dim] = g.create_dataset(dim, data=np.array(labels, dtype=h5py.string_dtype()))
            scales[dim].make_scale(dim)
    return scales


def _attach(g: "h5py.Group", scales: dict, states: tuple[str, ...]) -> None:
    """Attach the scales to the dimensions of every array of the variant."""
    solve = [scales[s] for s in states]
    sample = [scales[f"{s}_sample"] for s in states]
    arrays = [(g[name], solve) for name in ("value", "tube", "target", "obstacle") if name in g]
    arrays += [(ds, solve) for ds in g.get("snapshots", {}).values()]
    arrays += [(ds, sample) for ds in g.get("diagnostics", {}).values()]
    for name, last in (("controls", "control"), ("field", "component")):
        arrays.append((g[name], sample + ([scales[last]] if last in scales else [])))
    for ds, dims in arrays:
        for i, scale in enumerate(dims):
            ds.dims[i].attach_scale(scale)


def summarize(loaded: LoadedSpec, results: list) -> dict:
    variants = {}
    for r in results:
        v = r.variant
        variants[v.name] = {
            "analysis": v.spec.analysis.type,
            "horizon": v.spec.analysis.horizon,
            "plugins": {k: {"name": c.name, "version": c.registration.version, "source": c.registration.source,
                            "config": c.config.model_dump(mode="json")} for k, c in v.plugins.items()},
            "grid": {a.name: {"range": [a.lo, a.hi], "points": a.points, "periodic": a.periodic, "unit": a.unit}
                     for a in v.grid.axes},
            "sample_grid": {a.name: a.points for a in v.sample_grid.axes},
            "tube_volume_fraction": r.volume_fraction,
            "tube_cells": int(r.failing.sum()),
            "solver": {"stop_reason": r.solution.stop_reason, "time_reached": r.solution.time,
                       "steps": r.solution.steps, **{k: _plain(x) for k, x in r.solution.info.items()}},
            "timings_s": {k: round(x, 3) for k, x in r.timings.items()},
            "field_reused": r.reused_field,
            "sampling": {"mode": v.spec.analysis.sampling.mode, "levels": getattr(r, "levels", [])},
            "field_store": str(r.store_path) if r.store_path else None,
        }
    return {
        "spec": loaded.name,
        "spec_file": str(loaded.file) if loaded.file else None,
        "overrides": list(loaded.overrides),
        "visreach_version": __version__,
        "python": platform.python_version(),
        "variants": variants,
    }


def _plain(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, (str, int, float, bool)) or x is None:
        return x
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    return str(x)

"""The field store: one HDF5 file per sampled field, named by a hash of everything that determines it.

Batches are written as they finish and marked done only after their data is flushed, so a run that
is interrupted resumes from what it had, and a re-solve (or another variant with the same system,
sensor and policy) reuses the field without sampling again.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import h5py
import numpy as np

from .errors import UserError

FORMAT = 1


def file_digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _files_in(value: Any, base: Path) -> Iterable[Path]:
    """Every string in a config that names an existing file: its content is part of the key."""
    if isinstance(value, dict):
        for v in value.values():
            yield from _files_in(v, base)
    elif isinstance(value, (list, tuple)):
        for v in value:
            yield from _files_in(v, base)
    elif isinstance(value, (str, Path)) and str(value) and len(str(value)) < 4096:
        p = Path(value)
        p = p if p.is_absolute() else base / p
        try:
            if p.is_file():
                yield p
        except OSError:
            return


def field_key(material: dict, spec_dir: Path) -> tuple[str, dict]:
    files = sorted({str(p.resolve()): file_digest(p) for p in _files_in(material, spec_dir)}.items())
    material = dict(material, files=files, store_format=FORMAT)
    text = json.dumps(material, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:20], material


@dataclass
class FieldStore:
    path: Path
    n_batches: int
    shape: tuple[int, int]  # (poses, states per pose)
    n_states: int
    n_controls: int
    diagnostics: tuple[str, ...]
    key: str

    @classmethod
    def open(cls, directory: Path, key: str, material: dict, n_batches: int, shape: tuple[int, int],
             n_states: int, n_controls: int, diagnostics: tuple[str, ...]) -> "FieldStore":
        directory.mkdir(parents=True, exist_ok=True)
        path = directory / f"field-{key}.h5"
        store = cls(path, n_batches, shape, n_states, n_controls, tuple(diagnostics), key)
        if path.exists():
            try:
                with h5py.File(path, "r") as fh:
                    ok = fh.attrs.get("key") == key and fh["done"].shape == (n_batches,)
            except (OSError, KeyError):
                ok = False
            if not ok:
                # Damaged by a crash mid-write, or written by another version: keep it aside, start over.
                path.replace(path.with_suffix(".h5.damaged"))
        if not path.exists():
            tmp = path.with_suffix(".h5.tmp")
            with h5py.File(tmp, "w") as fh:
                fh.attrs["key"] = key
                fh.attrs["material"] = json.dumps(material, sort_keys=True, default=str)
                fh.attrs["format"] = FORMAT
                per = max(1, shape[0] // max(n_batches, 1))
                chunk = (min(per, shape[0]), shape[1])
                fh.create_dataset("field", shape + (n_states,), "f8", chunks=chunk + (n_states,))
                fh.create_dataset("controls", shape + (n_controls,), "f8", chunks=chunk + (max(n_controls, 1),) if n_controls else None)
                for name in diagnostics:
                    fh.create_dataset(f"diagnostics/{name}", shape, "f8", chunks=chunk)
                fh.create_dataset("done", (n_batches,), "u1")
            tmp.replace(path)
        return store

    def done(self) -> np.ndarray:
        with h5py.File(self.path, "r") as fh:
            return fh["done"][...].astype(bool)

    def writer(self) -> "h5py.File":
        return h5py.File(self.path, "r+")

    @staticmethod
    def write(fh: "h5py.File", batch: int, rows: slice, field: np.ndarray, controls: np.ndarray,
              diagnostics: dict[str, np.ndarray]) -> None:
        fh["field"][rows] = field
        if controls.size:
            fh["controls"][rows] = controls
        for name, values in diagnostics.items():
            fh[f"diagnostics/{name}"][rows] = values
        fh.flush()
        fh["done"][batch] = 1
        fh.flush()

    def read(self) -> dict[str, np.ndarray]:
        with h5py.File(self.path, "r") as fh:
            if not fh["done"][...].all():
                raise UserError(f"{self.path}: the field is not complete")
            out = {"field": fh["field"][...], "controls": fh["controls"][...]}
            for name in self.diagnostics:
                out[f"diagnostics/{name}"] = fh[f"diagnostics/{name}"][...]
        return out

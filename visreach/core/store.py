"""The field store: one HDF5 file per sampled field, named by the field's key (sampling.identity).

Batches (the plan's tiles) are written as their task finishes (the whole task's rows in one write
per dataset) and marked done, each with a SHA-256 digest of its data, only after that data is
flushed. So a run that is interrupted resumes from what
it had, a re-solve reuses the field without sampling again, and a batch whose bytes changed on disk
(a bad sector, a stray write) is found on reuse and sampled again, never used. A file that cannot
be opened or read is set aside under another name (kept for a look) and sampled afresh. The file's
full size is reserved on disk when it is created: a full disk is then a clear error up front, not a
crash halfway.
"""

from __future__ import annotations

import errno
import hashlib
import os
import shutil
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import h5py
import numpy as np

from .errors import UserError
from .files import disk_error, disk_errors
from .sampling.identity import STORE_FORMAT, FieldId
from .sampling.plan import Plan

Log = Callable[[str], None]
DIGEST = 32  # bytes of SHA-256


@dataclass
class FieldStore:
    path: Path
    plan: Plan
    n_states: int
    n_controls: int
    diagnostics: tuple[str, ...]
    key: str

    @property
    def shape(self) -> tuple[int, int]:
        return (self.plan.n_slots, self.plan.per_pose)

    @property
    def n_batches(self) -> int:
        return self.plan.n_batches

    @classmethod
    def open(cls, directory: Path, fid: FieldId, plan: Plan, n_states: int, n_controls: int,
             diagnostics: tuple[str, ...], log: Log = print) -> "FieldStore":
        with disk_errors(directory):
            directory.mkdir(parents=True, exist_ok=True)
        store = cls(directory / f"field-{fid.key}.h5", plan, n_states, n_controls, tuple(diagnostics), fid.key)
        if store.path.exists():
            problem = store.problem()
            if problem:
                store._set_aside(problem, log)
        if not store.path.exists():
            store._create(fid)
        return store

    # --- checking ------------------------------------------------------------------------

    def problem(self) -> str | None:
        """Why the file cannot serve as this field's store, or None if its layout is right."""
        try:
            with h5py.File(self.path, "r") as fh:
                if fh.attrs.get("key") != self.key or fh.attrs.get("format") != STORE_FORMAT:
                    return "was written for another field or by another version"
                expected = {name: shape for name, shape in self._datasets()}
                for name, shape in expected.items():
                    if fh[name].shape != shape:
                        return f"has {name} of shape {fh[name].shape}, not {shape}"
                fh["done"][...]
                fh["digest"][...]
        except Exception as exc:  # any failure to read it (HDF5 reports many kinds) makes it unusable
            _raise_if_in_use(exc, self.path)
            return f"cannot be read ({_first_line(exc)})"
        return None

    def done(self, log: Log = print) -> np.ndarray:
        """Which batches are stored and intact. A batch whose digest does not match is sampled
        again; the file as found is copied aside first, for a look."""
        try:
            with h5py.File(self.path, "r") as fh:
                done = fh["done"][...].astype(bool)
                digests = fh["digest"][...]
                damaged = []
                for chunk in self._chunks(done):
                    try:
                        data = self._rows(fh, chunk)
                    except Exception:  # an unreadable chunk
                        damaged.extend(chunk.tolist())
                        continue
                    damaged.extend(b for b in self._mismatched(data, chunk, digests).tolist())
        except Exception as exc:
            _raise_if_in_use(exc, self.path)
            self._set_aside(f"cannot be read ({_first_line(exc)})", log)
            return np.zeros(self.n_batches, bool)
        if damaged:
            copy = self._aside_name()
            try:
                shutil.copy2(self.path, copy)
                kept = f"the file as found is kept as {copy.name}"
            except OSError as exc:
                kept = f"no copy kept ({disk_error(exc, copy)})"
            shown = ", ".join(map(str, damaged[:10])) + (", ..." if len(damaged) > 10 else "")
            log(f"note: {self.path}: {len(damaged)} of {self.n_batches} stored batches fail their checksum "
                f"(batch {shown}); {kept}; sampling those batches again")
            with disk_errors(self.path), h5py.File(self.path, "r+") as fh:
                fh["done"][sorted(damaged)] = 0
            done[damaged] = False
        return done

    # --- writing -------------------------------------------------------------------------

    @contextmanager
    def writer(self) -> Iterator["h5py.File"]:
        """The store open for writing; a failure to write it, at close too (where HDF5 reports a
        file-size limit or a full disk), is a UserError naming the file. Batches marked done before
        stay done: a rerun resumes from them."""
        with disk_errors(self.path):
            fh = h5py.File(self.path, "r+")
        try:
            yield fh
        finally:
            with disk_errors(self.path):
                fh.close()

    def write(self, fh: "h5py.File", batches: tuple[int, ...], field: np.ndarray, controls: np.ndarray,
              diagnostics: dict[str, np.ndarray]) -> None:
        """Store a task's batches (increasing), whose rows come one batch after another: one write
        per dataset for the whole task (its rows as one selection), then the digests and marks."""
        arrays = {"field": field, "controls": controls, **{f"diagnostics/{k}": v for k, v in diagnostics.items()}}
        arrays = {k: np.ascontiguousarray(v, dtype=np.float64) for k, v in arrays.items()}
        batches = np.asarray(batches, np.int64)
        starts, sizes = self.plan.starts(batches), self.plan.sizes(batches)
        offsets = np.concatenate([[0], np.cumsum(sizes)])
        runs = _runs(starts, sizes)
        try:
            for name, values in arrays.items():
                if values.size:
                    _write_rows(fh[name], runs, values)
            fh.flush()
            digests = np.stack([np.frombuffer(self._digest({k: v[lo:hi] for k, v in arrays.items()}), np.uint8)
                                for lo, hi in zip(offsets[:-1].tolist(), offsets[1:].tolist())])
            order = batches.tolist()
            fh["digest"][order] = digests
            fh["done"][order] = 1
            fh.flush()
        except (OSError, RuntimeError) as exc:
            raise disk_error(exc if isinstance(exc, OSError) else OSError(None, str(exc)), self.path) from None

    def read(self, complete: bool = True) -> dict[str, np.ndarray]:
        """Every dataset, checked against its digests; with complete=False, NaN where not done."""
        try:
            with h5py.File(self.path, "r") as fh:
                done = fh["done"][...].astype(bool)
                if complete and not done.all():
                    raise UserError(f"{self.path}: the field is not complete")
                out = {name: fh[name][...] for name, _ in self._datasets() if name not in ("done", "digest")}
                digests = fh["digest"][...]
        except (OSError, RuntimeError) as exc:  # h5py raises both for a damaged file
            raise UserError(f"{self.path}: cannot be read ({_first_line(exc)}); run again to sample it afresh") from None
        changed = self._mismatched(out, np.flatnonzero(done), digests, whole=True)
        if len(changed):
            raise UserError(f"{self.path}: batch {changed[0]} changed on disk while this run used the store; "
                            "run again to sample it afresh")
        slot = self.plan.poses_per_batch
        for v in out.values():
            v.reshape((self.n_batches, slot) + v.shape[1:])[~done] = np.nan
        return out

    # --- internals -----------------------------------------------------------------------

    def _datasets(self) -> list[tuple[str, tuple]]:
        shape = self.shape
        return ([("field", shape + (self.n_states,)), ("controls", shape + (self.n_controls,))]
                + [(f"diagnostics/{d}", shape) for d in self.diagnostics]
                + [("done", (self.n_batches,)), ("digest", (self.n_batches, DIGEST))])

    def _chunks(self, done: np.ndarray) -> list[np.ndarray]:
        """The done batches, grouped by the file chunk that holds them (read together)."""
        per = self._chunk_rows() // self.plan.poses_per_batch
        batches = np.flatnonzero(done)
        return np.split(batches, np.flatnonzero(np.diff(batches // per)) + 1) if len(batches) else []

    def _rows(self, fh: "h5py.File", batches: np.ndarray) -> dict[str, np.ndarray]:
        """The stored rows from the first of `batches` to the end of the last."""
        lo = int(self.plan.starts(batches[:1])[0])
        hi = int(self.plan.starts(batches[-1:])[0] + self.plan.sizes(batches[-1:])[0])
        return {name: fh[name][lo:hi] for name, _ in self._datasets() if name not in ("done", "digest")}

    def _mismatched(self, data: dict[str, np.ndarray], batches: np.ndarray, digests: np.ndarray,
                    whole: bool = False) -> np.ndarray:
        """Those of `batches` whose rows in `data` (read from the first batch's start, or the whole
        store if `whole`) do not match their stored digest."""
        if not len(batches):
            return np.zeros(0, np.int64)
        starts, sizes = self.plan.starts(batches), self.plan.sizes(batches)
        base = 0 if whole else int(starts[0])
        bad = [b for b, lo, n in zip(batches.tolist(), (starts - base).tolist(), sizes.tolist())
               if bytes(digests[b]) != self._digest({k: v[lo:lo + n] for k, v in data.items()})]
        return np.asarray(bad, np.int64)

    def _chunk_rows(self) -> int:
        """Rows per file chunk: whole batches, about 512 poses."""
        slot = self.plan.poses_per_batch
        return slot * max(1, 512 // slot)

    def _digest(self, arrays: dict[str, np.ndarray]) -> bytes:
        h = hashlib.sha256()
        for name in sorted(arrays):
            h.update(name.encode())
            h.update(np.ascontiguousarray(arrays[name], dtype=np.float64).data)  # no copy of the bytes
        return h.digest()

    def _create(self, fid: FieldId) -> None:
        need = sum((1 if name in ("done", "digest") else 8) * int(np.prod(s)) for name, s in self._datasets()) + (1 << 16)
        free = shutil.disk_usage(self.path.parent).free
        if free < need:
            raise UserError(f"no space left on device while writing {self.path}: the field needs "
                            f"{need / 1e6:.1f} MB, {free / 1e6:.1f} MB are free")
        tmp = self.path.with_suffix(".h5.tmp")
        rows = self._chunk_rows()
        try:
            with disk_errors(self.path):
                tmp.unlink(missing_ok=True)  # a link left there would have its target truncated by "w"
                with h5py.File(tmp, "w") as fh:
                    fh.attrs["key"] = fid.key
                    fh.attrs["material"] = fid.text
                    fh.attrs["format"] = STORE_FORMAT
                    for name, shape in self._datasets():
                        dtype = "u1" if name in ("done", "digest") else "f8"
                        # Chunks of whole batches: a damaged chunk then costs only the batches in it;
                        # the chunks are all allocated now, so writing a batch never needs new space.
                        chunks = ((min(rows, shape[0]),) + shape[1:]) if name not in ("done", "digest") else None
                        dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
                        dcpl.set_alloc_time(h5py.h5d.ALLOC_TIME_EARLY)
                        fh.create_dataset(name, shape, dtype, chunks=chunks if all(shape) else None, dcpl=dcpl)
                _reserve(tmp)
                tmp.replace(self.path)
        finally:
            tmp.unlink(missing_ok=True)

    def _aside_name(self) -> Path:
        n = 1
        while (aside := self.path.with_name(f"{self.path.name}.damaged{'' if n == 1 else f'-{n}'}")).exists():
            n += 1
        return aside

    def _set_aside(self, problem: str, log: Log) -> None:
        aside = self._aside_name()
        with disk_errors(self.path):
            self.path.replace(aside)
        log(f"note: {self.path} {problem}; set aside as {aside.name}, sampling the field again")


def _runs(starts: np.ndarray, sizes: np.ndarray) -> list[tuple[int, int]]:
    """The store rows of batches (starts, sizes), merged into runs [lo, hi) of adjacent rows."""
    if not len(starts):
        return []
    ends = starts + sizes
    cut = np.flatnonzero(starts[1:] != ends[:-1]) + 1  # where a batch does not follow the one before
    first = np.concatenate([[0], cut])
    last = np.concatenate([cut - 1, [len(ends) - 1]])
    return list(zip(starts[first].tolist(), ends[last].tolist()))


def _write_rows(dataset: "h5py.Dataset", runs: list[tuple[int, int]], values: np.ndarray) -> None:
    """Write `values` (the runs' rows, one run after another) to those rows of `dataset` in one
    call: a plain slice for one run, else a union of hyperslabs (a write per run cost more than
    the sampling of a state sensor)."""
    if len(runs) == 1:
        dataset[runs[0][0]:runs[0][1]] = values
        return
    tail = dataset.shape[1:]
    space = dataset.id.get_space()
    space.select_none()
    for lo, hi in runs:
        space.select_hyperslab((lo,) + (0,) * len(tail), (hi - lo,) + tail, op=h5py.h5s.SELECT_OR)
    dataset.id.write(h5py.h5s.create_simple(values.shape), space, values)


def _reserve(path: Path) -> None:
    """Reserve the file's blocks: HDF5 leaves holes that a full disk would only reveal later. Where
    the system or file system cannot reserve (macOS, some network file systems), the check of the
    free space before creation is what remains."""
    if not hasattr(os, "posix_fallocate"):
        return
    with open(path, "r+b") as raw:
        try:
            os.posix_fallocate(raw.fileno(), 0, os.fstat(raw.fileno()).st_size)
        except OSError as exc:
            if exc.errno in (errno.EOPNOTSUPP, errno.EINVAL, errno.ENOSYS):
                return
            raise


def _raise_if_in_use(exc: BaseException, path: Path) -> None:
    """HDF5's file lock taken by another process is not damage: never set a file in use aside."""
    if "unable to lock file" in str(exc):
        raise UserError(f"{path} is in use by another process (HDF5 file lock); wait for it to finish") from None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__

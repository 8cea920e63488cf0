"""Fault injection on the field store and the outputs: corrupted bytes, a full disk, an unwritable --out.

Each fault is made for real where the machine allows it (bytes overwritten in the HDF5 file, a
tmpfs of 1 MB), and otherwise injected as the OSError the kernel would give.
"""

import errno
import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from visreach.core import files
from visreach.core.engine import verify
from visreach.core.errors import UserError
from visreach.core.loader import load_spec

from unicycle_spec import unicycle_spec

SPEC = unicycle_spec(156)


@pytest.fixture
def run(tmp_path):
    """A finished run: (spec path, out, first result, store file)."""
    path = tmp_path / "spec.yaml"
    path.write_text(SPEC)
    out = tmp_path / "out"
    (first,) = verify(load_spec(path), out, workers=1, log=lambda m: None)
    (store,) = (out / "fields").glob("field-*.h5")
    return path, out, first, store


def again(path, out):
    logs = []
    (result,) = verify(load_spec(path), out, workers=1, log=logs.append)
    return result, "\n".join(logs)


def chunk_offsets(store: Path, dataset: str) -> list[tuple[int, int]]:
    with h5py.File(store, "r") as fh:
        ds = fh[dataset].id
        return [(ds.get_chunk_info(i).byte_offset, ds.get_chunk_info(i).size) for i in range(ds.get_num_chunks())]


def overwrite(store: Path, offset: int, data: bytes) -> None:
    with open(store, "r+b") as fh:
        fh.seek(offset)
        fh.write(data)


def test_a_zeroed_4k_block_is_found_and_only_its_batches_are_sampled_again(run):
    path, out, first, store = run
    chunks = chunk_offsets(store, "field")
    with h5py.File(store, "r") as fh:
        n = fh["done"].shape[0]
        per_chunk = fh["field"].chunks[0] // (fh["field"].shape[0] // n)  # batches in one chunk
    overwrite(store, chunks[2][0], bytes(4096))  # 4 kB from the start of the third field chunk
    result, log = again(path, out)
    assert "field reused" not in log
    assert f"note: {store}: " in log and "fail their checksum" in log and f"(batch {2 * per_chunk}, " in log
    assert (store.parent / f"{store.name}.damaged").exists()  # the file as found, kept for a look
    bad = int(log.split("note: ")[1].split(" of ")[0].split(": ")[-1])
    assert 1 <= bad < n and f"resuming: {n - bad} of {n} batches" in log
    np.testing.assert_array_equal(result.sampled["field"], first.sampled["field"])
    np.testing.assert_array_equal(result.solution.value, first.solution.value)
    # Once repaired, the store is reused as it is.
    _, log = again(path, out)
    assert "field reused" in log and "note:" not in log


def test_random_bytes_in_a_chunk_of_controls(run):
    path, out, first, store = run
    offset, size = chunk_offsets(store, "controls")[-1]
    overwrite(store, offset, np.random.default_rng(3).bytes(size))
    result, log = again(path, out)
    assert f"note: {store}: " in log and "fail their checksum" in log
    with h5py.File(store, "r") as fh:  # at most the batches of that one chunk are sampled again
        per_chunk = fh["controls"].chunks[0] // (fh["controls"].shape[0] // fh["done"].shape[0])
    assert 1 <= int(log.split(f"note: {store}: ")[1].split(" of ")[0]) <= per_chunk
    np.testing.assert_array_equal(result.sampled["controls"], first.sampled["controls"])


def test_random_bytes_over_the_file_header_set_the_store_aside(run):
    path, out, first, store = run
    overwrite(store, 0, np.random.default_rng(5).bytes(4096))
    result, log = again(path, out)
    assert f"note: {store} cannot be read" in log and "set aside as" in log
    assert (store.parent / f"{store.name}.damaged").exists()
    np.testing.assert_array_equal(result.sampled["field"], first.sampled["field"])


def test_a_truncated_store_is_set_aside_and_sampled_again(run):
    path, out, first, store = run
    with open(store, "r+b") as fh:
        fh.truncate(os.path.getsize(store) // 2)
    result, log = again(path, out)
    assert f"note: {store}" in log and "set aside" in log
    np.testing.assert_array_equal(result.sampled["field"], first.sampled["field"])


def test_a_full_disk_while_sampling_is_a_user_error_and_the_rerun_resumes(tmp_path, monkeypatch):
    path = tmp_path / "spec.yaml"
    path.write_text(SPEC)
    (reference,) = verify(load_spec(path), tmp_path / "ref", workers=1, log=lambda m: None)
    original = h5py.Dataset.__setitem__
    calls = {"n": 0}

    def fills_up(self, key, value):
        if self.name == "/field":
            calls["n"] += 1
            if calls["n"] > 3:
                raise OSError(errno.ENOSPC, "No space left on device")
        return original(self, key, value)

    monkeypatch.setattr(h5py.Dataset, "__setitem__", fills_up)
    out = tmp_path / "out"
    with pytest.raises(UserError, match=rf"no space left on device while writing {out}/fields/field-\w+\.h5"):
        verify(load_spec(path), out, workers=1, log=lambda m: None)
    monkeypatch.setattr(h5py.Dataset, "__setitem__", original)
    result, log = again(path, out)
    # three tasks were stored before the disk filled up: their batches are kept, the rest sampled
    resumed, total = map(int, log.split("resuming: ")[1].split(" batches")[0].split(" of "))
    assert 3 <= resumed < total
    np.testing.assert_array_equal(result.sampled["field"], reference.sampled["field"])


def test_a_full_disk_while_writing_an_output_leaves_no_temporary_file(tmp_path, monkeypatch):
    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(files.os, "fsync", full)
    with pytest.raises(UserError, match=f"no space left on device while writing {tmp_path}/summary.json"):
        files.atomic_write(tmp_path / "summary.json", "{}\n")
    with pytest.raises(UserError, match="results.h5"):
        files.atomic_h5(tmp_path / "results.h5", lambda fh: fh.create_dataset("x", data=np.zeros(10)))
    assert list(tmp_path.iterdir()) == []


# --- for real, on a tmpfs (root only) -------------------------------------------------------


@pytest.fixture
def tmpfs(tmp_path):
    mnt = tmp_path / "disk"
    mnt.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1M", "tmpfs", str(mnt)],
                                           capture_output=True).returncode != 0:
        pytest.skip("mounting a small tmpfs needs root")
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "visreach.cli.main", *map(str, args)], capture_output=True,
                          text=True, timeout=300, cwd=cwd)


RESUME_SPEC = (Path(__file__).parent / "test_resume.py").read_text().split('SPEC = """\\\n')[1].split('"""')[0]


def test_a_real_full_disk_gives_one_clear_error_and_poisons_no_rerun(tmp_path, tmpfs):
    spec = tmp_path / "spec.yaml"
    spec.write_text(RESUME_SPEC)  # a 3 MB field on a 1 MB disk
    out = tmpfs / "out"
    full = cli("verify", spec, "--out", out, "--workers", "1", "--quiet")
    assert full.returncode == 1, full.stderr[-2000:]  # not a crash (139), not a field half on disk
    assert f"no space left on device while writing {out}/fields/field-" in full.stderr
    assert "Traceback" not in full.stderr
    # Room for the field, not for the results: the field is kept, no temporary file is left.
    subprocess.run(["mount", "-o", "remount,size=3700k", str(tmpfs)], check=True)
    short = cli("verify", spec, "--out", out, "--workers", "1", "--quiet")
    assert short.returncode == 1 and f"no space left on device while writing {out}/results.h5" in short.stderr
    assert "Traceback" not in short.stderr
    assert not [p for p in out.rglob("*") if ".tmp" in p.name]
    subprocess.run(["mount", "-o", "remount,size=16M", str(tmpfs)], check=True)
    ok = cli("verify", spec, "--out", out, "--workers", "1")
    assert ok.returncode == 0 and "field reused" in ok.stdout, ok.stdout + ok.stderr
    ref = cli("verify", spec, "--out", tmp_path / "ref", "--workers", "1", "--quiet")
    with h5py.File(out / "results.h5") as a, h5py.File(tmp_path / "ref" / "results.h5") as b:
        np.testing.assert_array_equal(a["nominal/value"][...], b["nominal/value"][...])
    assert ref.returncode == 0


@pytest.mark.parametrize("where", ["under-a-file", "proc", "read-only"])
def test_an_unwritable_out_is_a_user_error_naming_it(tmp_path, where):
    spec = tmp_path / "spec.yaml"
    spec.write_text(SPEC)
    if where == "under-a-file":
        (tmp_path / "plain").write_text("")
        out = tmp_path / "plain" / "out"
    elif where == "proc":
        out = Path("/proc/visreach-out")
    else:
        out = tmp_path / "ro"
        out.mkdir()
        if os.geteuid() == 0:  # root writes through permissions: a read-only mount instead
            if subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(out)],
                              capture_output=True).returncode != 0:
                pytest.skip("no read-only mount")
        else:
            out.chmod(0o555)
    try:
        r = cli("verify", spec, "--out", out, "--quiet")
    finally:
        if where == "read-only" and os.geteuid() == 0:
            subprocess.run(["umount", "-l", str(out)], capture_output=True)
    assert r.returncode == 1, r.stderr
    assert r.stderr.startswith(f"error: --out {out}: cannot write there ("), r.stderr
    assert "Traceback" not in r.stderr

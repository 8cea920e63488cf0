"""A real run killed with SIGKILL loses no finished batch and ends bit-identical to an uninterrupted one."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

SPEC = """\
visreach: 1
name: killed
system:
  states:
    x: {range: [-2, 2], points: 61}
    y: {range: [-2, 2], points: 61}
    th: {range: [-3.14159265, 3.14159265], points: 24, periodic: true}
  controls: {w: {}}
  dynamics:
    x: cos(th)
    y: sin(th)
    th: w
policy: {type: state-feedback, config: {law: {w: "-0.8 * y * cos(th) + 0.8 * x * sin(th)"}}}
failure: x**2 + y**2 >= 1.9**2
analysis: {type: brt, horizon: 2.0, batch_size: 256, solver: {type: levelset, config: {accuracy: high}}}
"""


def start(spec: Path, out: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "visreach.cli.main", "verify", str(spec), "--out", str(out),
                             "--workers", "1"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def done_batches(out: Path) -> tuple[int, int]:
    stores = list((out / "fields").glob("field-*.h5"))
    if not stores:
        return 0, 1
    try:
        with h5py.File(stores[0], "r", locking=False) as fh:
            done = fh["done"][...]
            return int(done.sum()), done.size
    except (OSError, KeyError):
        return 0, 1


def wait_until(condition, timeout=120.0):
    end = time.time() + timeout
    while time.time() < end:
        if condition():
            return True
        time.sleep(0.02)
    return False


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    root = tmp_path_factory.mktemp("reference")
    spec = root / "spec.yaml"
    spec.write_text(SPEC)
    proc = start(spec, root / "out")
    assert proc.wait(timeout=600) == 0, proc.stdout.read()
    with h5py.File(root / "out" / "results.h5") as fh:
        return spec, fh["nominal/value"][...], fh["nominal/controls"][...]


def test_killed_while_sampling_resumes_and_matches(tmp_path, reference):
    spec, value, controls = reference
    out = tmp_path / "out"
    proc = start(spec, out)
    assert wait_until(lambda: done_batches(out)[0] >= 10)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    kept, total = done_batches(out)
    assert 10 <= kept < total, "the run should have been killed partway through sampling"
    assert not (out / "results.h5").exists()
    again = start(spec, out)
    log = again.communicate(timeout=600)[0]
    assert again.returncode == 0, log
    assert f"resuming: {kept} of {total} batches" in log or "resuming:" in log
    with h5py.File(out / "results.h5") as fh:
        np.testing.assert_array_equal(fh["nominal/controls"][...], controls)
        np.testing.assert_array_equal(fh["nominal/value"][...], value)


def test_killed_while_solving_reuses_the_field_and_matches(tmp_path, reference):
    spec, value, _ = reference
    out = tmp_path / "out"
    proc = start(spec, out)
    assert wait_until(lambda: done_batches(out)[0] == done_batches(out)[1])
    time.sleep(0.3)  # inside the solve, which takes seconds on this grid
    assert proc.poll() is None, "the run finished before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (out / "results.h5").exists()
    again = start(spec, out)
    log = again.communicate(timeout=600)[0]
    assert again.returncode == 0 and "field reused" in log, log
    with h5py.File(out / "results.h5") as fh:
        np.testing.assert_array_equal(fh["nominal/value"][...], value)


def test_a_second_run_on_the_same_folder_is_refused(tmp_path, reference):
    spec, _, _ = reference
    out = tmp_path / "out"
    first = start(spec, out)
    assert wait_until(lambda: (out / ".lock").exists() and done_batches(out)[0] >= 1)
    second = subprocess.run([sys.executable, "-m", "visreach.cli.main", "verify", str(spec), "--out", str(out)],
                            capture_output=True, text=True, timeout=120)
    first.kill()
    first.wait()
    assert second.returncode == 1 and "in use by another visreach run" in second.stderr
    assert "Traceback" not in second.stderr


def test_killed_while_writing_the_report_leaves_no_half_file(tmp_path, reference):
    spec, value, _ = reference
    out = tmp_path / "out"
    proc = start(spec, out)
    # results.h5 lands before the report is written; kill as soon as it does.
    assert wait_until(lambda: (out / "results.h5").exists() or proc.poll() is not None)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (out / "report.html").exists() or (out / "report.html").read_text().rstrip().endswith("</html>")
    again = start(spec, out)
    log = again.communicate(timeout=600)[0]
    assert again.returncode == 0 and "field reused" in log, log
    assert (out / "report.html").read_text().rstrip().endswith("</html>")
    with h5py.File(out / "results.h5") as fh:
        np.testing.assert_array_equal(fh["nominal/value"][...], value)

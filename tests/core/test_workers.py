"""Worker processes of a real `verify --workers 2`: they die with their parent, SIGTERM keeps the
finished batches like Ctrl-C, and Ctrl-C while they start prints one line, not a traceback each."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

SPEC = (Path(__file__).parent / "test_resume.py").read_text().split('SPEC = """\\\n')[1].split('"""')[0]
# Many small batches: sampling lasts long enough to be caught in the middle.
BIG = ["--set", "system.states.x.points=101", "--set", "system.states.y.points=101", "--set", "analysis.batch_size=64"]


def children(pid: int) -> list[int]:
    """Live processes whose parent is `pid` (zombies are finished)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        state, ppid = stat.rsplit(")", 1)[1].split()[:2]
        if int(ppid) == pid and state != "Z":
            found.append(int(entry.name))
    return found


def alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def samplers(pid: int) -> list[int]:
    """The sampling workers among a run's children (not multiprocessing's resource tracker)."""
    out = []
    for c in children(pid):
        try:
            cmd = Path(f"/proc/{c}/cmdline").read_bytes()
        except OSError:
            continue
        if b"multiprocessing" in cmd and b"resource_tracker" not in cmd:  # spawned, and past exec
            out.append(c)
    return out


def wait_until(condition, timeout=60.0, step=0.01):
    end = time.time() + timeout
    while time.time() < end:
        if value := condition():
            return value
        time.sleep(step)
    return None


def start(tmp_path, *extra, **kw) -> tuple[subprocess.Popen, Path]:
    spec = tmp_path / "spec.yaml"
    spec.write_text(SPEC)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "visreach.cli.main", "verify", str(spec), "--out", str(out),
                             "--workers", "2", "--quiet", *BIG, *extra], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, **kw)
    return proc, out


def stored(out: Path) -> int:
    import h5py

    for store in (out / "fields").glob("field-*.h5"):
        try:
            with h5py.File(store, "r", locking=False) as fh:
                return int(fh["done"][...].sum())
        except (OSError, KeyError):
            return 0
    return 0


pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")


def test_workers_exit_when_the_parent_is_killed(tmp_path):
    proc, out = start(tmp_path)
    try:
        workers = wait_until(lambda: len(samplers(proc.pid)) == 2 and stored(out) >= 2 and samplers(proc.pid))
        assert workers, "the run never had two sampling workers busy"
        proc.kill()
        proc.wait()
        assert wait_until(lambda: not any(alive(w) for w in workers), timeout=10), "orphaned workers kept running"
    finally:
        for w in children(proc.pid):
            os.kill(w, signal.SIGKILL)


def test_sigterm_keeps_the_finished_batches_and_says_so_in_one_line(tmp_path):
    proc, out = start(tmp_path)
    workers = wait_until(lambda: len(samplers(proc.pid)) == 2 and stored(out) >= 2 and samplers(proc.pid))
    assert workers
    proc.terminate()
    log = proc.communicate(timeout=60)[0]
    assert proc.returncode == 143, log
    assert "Traceback" not in log
    assert [line for line in log.splitlines() if line.strip()][-1].startswith("interrupted: finished batches are kept")
    assert log.count("interrupted") == 1
    assert stored(out) >= 2
    assert wait_until(lambda: not any(alive(w) for w in workers), timeout=10)


def ignores_ctrl_c(pid: int) -> bool:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    mask = next(line for line in status.splitlines() if line.startswith("SigIgn:")).split()[1]
    return bool(int(mask, 16) & (1 << (signal.SIGINT - 1)))


def test_ctrl_c_while_the_workers_start_prints_one_line(tmp_path):
    # A terminal's Ctrl-C goes to the whole process group: the run and its workers alike. Sent as
    # soon as both workers are launched, while they import and build their plugins.
    proc, out = start(tmp_path, start_new_session=True)
    workers = wait_until(lambda: len(samplers(proc.pid)) == 2 and not ignores_ctrl_c(proc.pid)
                         and samplers(proc.pid), step=0.002)
    assert workers, "no worker started"
    assert all(ignores_ctrl_c(w) for w in workers)
    assert stored(out) == 0, "the workers were past their start-up"
    os.killpg(proc.pid, signal.SIGINT)
    log = proc.communicate(timeout=60)[0]
    assert proc.returncode == 130, log
    assert "Traceback" not in log and "KeyboardInterrupt" not in log, log
    assert log.count("interrupted: finished batches are kept") == 1
    assert wait_until(lambda: not any(alive(w) for w in workers), timeout=10)


def test_a_worker_killed_mid_sampling_is_a_clear_message_and_the_finished_batches_stay(tmp_path):
    """SIGKILL from outside (the out-of-memory killer): one message, no traceback, the tiles kept."""
    proc, out = start(tmp_path)
    try:
        workers = wait_until(lambda: len(samplers(proc.pid)) == 2 and stored(out) >= 2 and samplers(proc.pid))
        assert workers
        os.kill(workers[0], signal.SIGKILL)
        log = proc.communicate(timeout=60)[0]
    finally:
        for w in children(proc.pid):
            os.kill(w, signal.SIGKILL)
    assert proc.returncode == 1, log
    assert "Traceback" not in log
    assert "sampling worker" in log and f"(pid {workers[0]}) was killed by SIGKILL" in log
    assert "run the same command again to resume" in log
    assert stored(out) >= 2


def test_a_rollout_worker_keeps_torch_to_one_thread_even_when_torch_comes_later():
    """settle_rollout_worker in a fresh process that has not imported torch yet: the torch a policy plugin
    imports afterwards runs one intra-op thread, as in a worker that had it loaded already."""
    import subprocess
    import sys as _sys

    code = ("import sys; from visreach.core.sampling.worker import settle_rollout_worker; "
            "assert 'torch' not in sys.modules; settle_rollout_worker(0); import torch; "
            "print(torch.get_num_threads())")
    out = subprocess.run([_sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "1"

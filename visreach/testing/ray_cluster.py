"""A throwaway multi-node Ray cluster on this one machine: a head and more nodes, each its own raylet.

`ray start --head` and `ray start --address` the way a real cluster is started, each node with its
own `--num-cpus` (and `--num-gpus`, declared), so that what a cluster does to a run (a node lost,
a node without a driver) can be tried here. Everything it starts is its own: its own ports, its own
temporary directory and auth token, each node in a process group of its own. `stop()` kills those
groups and anything else still running from its temporary directory; it never runs `ray stop`,
which would stop every Ray instance on the machine, other people's included.

    with LocalCluster(nodes=[{"cpus": 1}, {"cpus": 1}]) as cluster:
        RayExecutor(workers=2, address=cluster.address) ...
        cluster.kill(1)  # the second node: its raylet and workers gone at once
"""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# Ports a node needs beside the worker range; each is found free just before the node starts.
_NODE_PORTS = ("--node-manager-port", "--object-manager-port", "--metrics-export-port",
               "--dashboard-agent-listen-port", "--dashboard-agent-grpc-port", "--runtime-env-agent-port")
_HEAD_PORTS = ("--port", "--ray-client-server-port", "--dashboard-port")
WORKER_PORTS = 60  # per node


def _free_range(n: int, taken: list[tuple[int, int]]) -> int:
    """The first port of n consecutive ports that are free now, apart from the ranges in `taken`
    ((first, count) each: the cluster's other ports), which this adds to. Below Linux's ephemeral
    range (32768 on), where a process that binds port 0 gets its port: a port picked there (the GCS's
    was) can be taken by another process once its owner is killed, and a dead head whose GCS port
    something else listens on looks alive (seen: in one of five runs the run went on after its head
    was killed)."""
    for _ in range(200):
        start = secrets.randbelow(10000 - n) + 20000
        if any(start < t + w and t < start + n for t, w in taken):
            continue
        try:
            socks = []
            for p in range(start, start + n):
                s = socket.socket()
                socks.append(s)
                s.bind(("127.0.0.1", p))
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
        taken.append((start, n))
        return start
    raise RuntimeError(f"no {n} consecutive free ports found")


class LocalCluster:
    """Nodes: one dict each, {"cpus": 1, "gpus": 0, "env": {...}}; the first is the head."""

    def __init__(self, nodes: list[dict] | None = None, ray: str | None = None, object_store_mb: int = 100,
                 token: str | None = None):
        self.nodes = nodes or [{"cpus": 1}, {"cpus": 1}]
        self.ray = ray or str(Path(sys.executable).with_name("ray"))
        self.object_store = object_store_mb * 1_000_000
        # A process that joined one cluster keeps its token (Ray caches it): pass the same token to
        # every cluster one process joins.
        self.token = token or secrets.token_hex(32)
        self.procs: list[subprocess.Popen | None] = []
        self.ports: list[tuple[int, int]] = []  # the ports the nodes were given: (first, count) each
        self.dir: str | None = None
        self.address: str | None = None

    @property
    def env(self) -> dict[str, str]:
        """What a driver needs in its environment to join: the cluster's auth token."""
        return {"RAY_AUTH_TOKEN": self.token, "RAY_USAGE_STATS_ENABLED": "0"}

    def __enter__(self) -> "LocalCluster":
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def start(self, timeout: float = 120.0) -> None:
        # A short path: Ray's unix sockets live under it, and a socket path has at most 107 bytes.
        self.dir = tempfile.mkdtemp(prefix="vr-ray-", dir="/tmp")
        for i in range(len(self.nodes)):
            self._start_node(i, timeout)
        self.wait_for_nodes(len(self.nodes), timeout)

    def _start_node(self, i: int, timeout: float, tries: int = 3) -> None:
        # `ray start` gives a raylet 30 s (fixed) to register; on a loaded machine it can miss that.
        for attempt in range(tries):
            try:
                return self._start_node_once(i, timeout)
            except RuntimeError:
                self.kill(i)
                if attempt == tries - 1:
                    raise

    def _start_node_once(self, i: int, timeout: float) -> None:
        node = self.nodes[i]
        args = [self.ray, "start", "--block", "--disable-usage-stats", "--node-ip-address", "127.0.0.1",
                "--num-cpus", str(node.get("cpus", 1)), "--num-gpus", str(node.get("gpus", 0)),
                "--object-store-memory", str(self.object_store)]
        ports = _NODE_PORTS + (_HEAD_PORTS if i == 0 else ())
        for flag in ports:
            args += [flag, str(_free_range(1, self.ports))]
        first = _free_range(WORKER_PORTS, self.ports)
        args += ["--min-worker-port", str(first), "--max-worker-port", str(first + WORKER_PORTS - 1)]
        if i == 0:
            args += ["--head", "--temp-dir", self.dir, "--include-dashboard", "false"]
            self.address = f"127.0.0.1:{args[args.index('--port') + 1]}"
        else:
            args += ["--address", self.address]
        # Ray starts its workers at niceness +15 by default: on a machine shared with other work (or
        # with the local executor it is compared with) they would yield the cores. Here they run at
        # the niceness the node has, as local workers do.
        env = dict(os.environ, RAY_worker_niceness="0", **self.env, **node.get("env", {}))
        log = open(Path(self.dir) / f"node-{i}.log", "wb")
        # A session of its own: the node's raylet, its workers (and the head's GCS) share its
        # process group, so one killpg takes the node away at once, as a lost machine does.
        proc = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        log.close()
        if i < len(self.procs):
            self.procs[i] = proc
        else:
            self.procs.append(proc)
        deadline = time.monotonic() + timeout
        while b"Ray runtime started" not in (Path(self.dir) / f"node-{i}.log").read_bytes():
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"Ray node {i} did not start:\n{self.log(i)[-3000:]}")
            time.sleep(0.2)

    def log(self, i: int) -> str:
        return (Path(self.dir) / f"node-{i}.log").read_text(errors="replace")

    def wait_for_nodes(self, n: int, timeout: float = 120.0) -> None:
        """Until n nodes are alive in the cluster's own view (asked from a separate process, so that
        this one is not left connected)."""
        script = ("import ray, time, sys\n"
                  f"ray.init(address={self.address!r}, log_to_driver=False)\n"
                  f"deadline = time.monotonic() + {timeout}\n"
                  f"while sum(n['Alive'] for n in ray.nodes()) != {n}:\n"
                  "    if time.monotonic() > deadline: sys.exit(1)\n"
                  "    time.sleep(0.3)\n")
        r = subprocess.run([sys.executable, "-c", script], env=dict(os.environ, **self.env), capture_output=True,
                           text=True, timeout=timeout + 60)
        if r.returncode:
            raise RuntimeError(f"the cluster did not reach {n} live nodes:\n{r.stderr[-3000:]}")

    def add(self, node: dict, timeout: float = 120.0) -> int:
        """Start one more node; its index."""
        self.nodes.append(node)
        self._start_node(len(self.nodes) - 1, timeout)
        return len(self.nodes) - 1

    def kill(self, i: int) -> None:
        """Node i gone at once, as a lost machine goes: SIGKILL to its process group (its raylet, and
        for the head, i = 0, the GCS) and to every process below it (Ray's workers, which run in
        process groups of their own)."""
        proc = self.procs[i]
        if proc is None:
            return
        below = _descendants(proc.pid)
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        for pid in below:
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass
        proc.wait(timeout=30)
        self.procs[i] = None

    def stop(self) -> None:
        for i in range(len(self.procs)):
            self.kill(i)
        if self.dir:
            _kill_left_over(self.dir)
            shutil.rmtree(self.dir, ignore_errors=True)
            self.dir = None


def _descendants(root: int) -> list[int]:
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        children.setdefault(ppid, []).append(int(entry.name))
    out, todo = [], [root]
    while todo:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def _kill_left_over(marker: str) -> None:
    """SIGKILL every process of this user whose command line names `marker` (this cluster's own
    temporary directory): a Ray process that left its node's process group would otherwise live on."""
    me = os.getuid()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            if entry.stat().st_uid != me:
                continue
            cmd = (entry / "cmdline").read_bytes()
        except OSError:
            continue
        if marker.encode() in cmd:
            try:
                os.kill(int(entry.name), signal.SIGKILL)
            except OSError:
                pass

"""The execution layer on Ray, every Ray process of ours on 127.0.0.1: a local Ray for a run,
and a two-node cluster on this machine (Ray's `cluster_utils.Cluster`, one CPU and a small
object store a node, ended by its `shutdown`, never `ray stop`, which would end every Ray on
the machine), the sweep run on it giving the serial run's table, jobs landing on both
nodes.  Skipped only if Ray is not installed.

Ray turns a node address of 127.0.0.1 into the machine's network address (so that other
machines can join), and then its servers listen on every interface and its token
authentication (on by default in recent Ray) wants a token: the cluster's head node used
to refuse to start without one, which is why this test skipped.  Both Rays here run as
single-node Rays (`ray_setup.single_node_ray_environment`): the nodes keep 127.0.0.1 and
share a token of this process's own.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import threading
import time
from pathlib import Path

import pytest

from robofish_cosim.cli import main as cli
from robofish_cosim.experiments.execution import ray_setup
from robofish_cosim.experiments.execution.executor import Executor, map_jobs
from robofish_cosim.experiments.execution.worker_process import worker_identity
from robofish_cosim.experiments.batch.sweep import run_sweep

from test_sweep import seeded_sweep, table, without_wall_time

ray = pytest.importorskip("ray", reason="Ray is not installed (pip install 'robofish-cosim[ray]')")

START_TIMEOUT = 400.0  # s for the two nodes to come up (a loaded 2-core machine takes minutes)
LOOPBACK = ("127.", "[::ffff:127.", "[::1]")


@pytest.fixture(scope="module")
def cluster():
    """The address of a running two-node Ray cluster on 127.0.0.1: Ray's own
    `cluster_utils.Cluster` (its nodes' processes below this one), as a single-node Ray
    (`ray_setup.single_node_ray_environment`: without it Ray gives the nodes the machine's
    network address and its servers listen on every interface).  Its temp dir is a short
    one under /tmp: Ray's socket paths below it must stay within AF_UNIX's 107 bytes, which
    pytest's own (…/pytest-161/popen-gw0/ray0/session_<date>_<pid>/sockets/…) can exceed."""
    from ray.cluster_utils import Cluster
    tmp = Path(tempfile.mkdtemp(prefix="rf", dir="/tmp"))
    node = dict(num_cpus=1, object_store_memory=80_000_000, include_dashboard=False, temp_dir=str(tmp))
    with ray_setup.single_node_ray_environment(ray):
        nodes = Cluster(shutdown_at_exit=True)
        try:
            nodes.add_node(wait=False, **node)
            nodes.add_node(wait=False, **node)
            deadline = time.monotonic() + START_TIMEOUT
            ray.init(address=nodes.address, log_to_driver=False)
            try:
                while len([n for n in ray.nodes() if n["Alive"]]) < 2:
                    if time.monotonic() > deadline:
                        pytest.fail(f"the two Ray nodes did not come up in {START_TIMEOUT:g} s: {ray.nodes()}")
                    time.sleep(1.0)
            finally:
                ray.shutdown()
            yield nodes.address
        finally:
            nodes.shutdown()
            shutil.rmtree(tmp, ignore_errors=True)


def _descendants(pid: int) -> set[int]:
    """pid and every process below it (from /proc)."""
    parent = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                parent[int(d)] = int(Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                pass
    mine = {pid}
    while True:
        more = {p for p, pp in parent.items() if pp in mine} - mine
        if not more:
            return mine
        mine |= more


def _listening(lines: str, pids: set[int]) -> list[str]:
    """The local addresses `ss -ltunpH` shows for sockets of `pids`."""
    out = []
    for line in lines.splitlines():
        cols = line.split()
        if len(cols) >= 5 and any(f"pid={p}," in line for p in pids):
            out.append(cols[4].rsplit(":", 1)[0])
    return out


@pytest.mark.skipif(not Path("/proc").is_dir() or not shutil.which("ss"), reason="needs /proc and ss (Linux)")
def test_a_local_ray_listens_on_loopback_only():
    """`--ray` without an address starts a Ray for the run: every socket its processes
    (below this one: GCS, raylet, agents, workers) listen on is on 127.0.0.1, none on the
    machine's network address or 0.0.0.0; and no token is written to ~/.ray."""
    home_token = Path.home() / ".ray" / "auth_token"
    had_token = home_token.exists()
    seen: list[str] = []
    stop = threading.Event()

    def watch():  # while the job runs: the sockets of this process's descendants
        while not stop.is_set():
            pids = _descendants(os.getpid())
            shown = subprocess.run(["ss", "-ltunpH"], capture_output=True, text=True).stdout
            now = _listening(shown, pids)
            if len(now) >= len(seen):   # the fullest view: GCS, raylet, agents and the worker up
                seen[:] = now
            stop.wait(0.5)

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    try:
        where = map_jobs(worker_identity, [6.0], Executor.ray(None, 1))  # the job holds its CPU 6 s
    finally:
        stop.set()
        watcher.join()
    assert where[0]["ray_node"] and not ray.is_initialized()
    assert seen, "no socket of the local Ray was seen while its job ran"
    assert [a for a in seen if not a.startswith(LOOPBACK)] == [], seen
    assert home_token.exists() == had_token


def test_jobs_run_on_both_nodes(cluster):
    where = map_jobs(worker_identity, [1.0] * 6, Executor.ray(cluster))  # each job holds its node's one CPU 1 s
    assert len({w["ray_node"] for w in where}) == 2
    assert not ray.is_initialized()  # the layer disconnects after its jobs


def test_a_sweep_on_the_cluster_gives_the_serial_table(cluster, tmp_path, capsys):
    p = seeded_sweep(tmp_path)
    run_sweep(p, tmp_path / "serial", Executor.serial(), plots=False)
    assert cli(["sweep", str(p), "--out", str(tmp_path / "ray"), "--ray", cluster, "--quiet", "--no-plots"]) == 0
    assert "6 complete, 0 failed" in capsys.readouterr().out
    cols_s, rows_s = table(tmp_path / "serial")
    cols_r, rows_r = table(tmp_path / "ray")
    assert cols_s == cols_r and without_wall_time(rows_s) == without_wall_time(rows_r)


@pytest.mark.skipif(not Path("/proc").is_dir() or not shutil.which("ss"), reason="needs /proc and ss (Linux)")
def test_the_cluster_listens_on_loopback_only(cluster):
    pids = _descendants(os.getpid())
    shown = subprocess.run(["ss", "-ltunpH"], capture_output=True, text=True).stdout
    addresses = _listening(shown, pids)
    assert len(addresses) >= 4, shown          # GCS, two raylets, their agents
    assert [a for a in addresses if not a.startswith(LOOPBACK)] == [], shown


def test_ray_workers_leave_no_extracted_fmus(tmp_path):
    """Ray ends its workers without their atexit hooks: Workers.close has each worker close
    its FMUs first, so a --ray run leaves no extracted FMU folder behind."""
    import sys
    tmp = Path(tempfile.mkdtemp(prefix="rf", dir="/tmp"))  # short: Ray's sockets live under TMPDIR too
    try:
        env = {**os.environ, "TMPDIR": str(tmp)}
        proc = subprocess.run([sys.executable, "-m", "robofish_cosim.cli", "optimize", "--method", "pso", "--budget",
                               "20", "--ray", "--workers", "2", "--out", str(tmp_path / "out"), "--quiet"],
                              capture_output=True, text=True, env=env, timeout=600)
        assert proc.returncode == 0, proc.stderr
        left = [p.name for p in tmp.iterdir() if (p / "modelDescription.xml").exists()]
        assert left == [], f"extracted FMUs left in {tmp}: {left}"
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

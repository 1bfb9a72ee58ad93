"""The runner on a real two-node Ray cluster without shared storage (ditree_gym.runner, backend "ray").

On this machine: a head node (``ray start --head``, 1 CPU) and a second node (``ray start --address``,
1 CPU), each started from its own working directory with its own ``--temp-dir``. Ray 2.61 allows a
temp dir per node (``ray start --help``: "Can be specified per node"; before Ray 2.5x a worker
node's ``--temp-dir`` was ignored with a warning and it used the head's); the test checks that each
node's session lives in its own. A Ray worker's working directory is the one its node was started
from (its raylet's), and Ray puts the driver's directory on the workers' ``sys.path``, nothing
more: the driver's relative output folder (``out``, in a directory of its own) means nothing on a
worker, and only the driver writes it.

Checked: jobs run on both nodes, none in the driver's directory; every file appears only in the
driver's folder and equals the local backend's byte for byte; the shared blob is fetched at most
once per worker process. Then the second node is killed (SIGKILL to every process of its ``ray
start --block`` session: its raylet and its workers) while it runs a job: that job is retried on
the head (or named in a RunnerError), nothing finished is lost, and a rerun completes the rest.
Both tests share one cluster (module scope: its start is most of their time); the one that kills
the second node is the file's last, and each test's driver has a directory of its own.

Two nodes on one host need their own ports: the GCS port, the dashboard's and the dashboard agents'
are chosen free here (the defaults would collide between the nodes and with any other Ray on the
machine). The driver runs in a subprocess with a timeout, and the cluster's processes are killed
by session at the end whatever happened, so a failure never leaves Ray running or hangs the suite.
Skipped, with the cause, only when Ray is not installed or a node cannot start here.
"""

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

ray = pytest.importorskip("ray", reason="the ray backend's cluster test needs Ray (pip install 'ditree-gym[distributed]')")

RAY = str(Path(sys.executable).with_name("ray"))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _session_pids(sid: int) -> list[int]:
    """Every process of the session ``sid`` (a ``ray start --block`` and all it started)."""
    pids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                if os.getsid(int(entry)) == sid:
                    pids.append(int(entry))
            except OSError:
                pass
    return pids


def kill_session(sid: int, sig=signal.SIGKILL) -> None:
    for pid in _session_pids(sid):
        try:
            os.kill(pid, sig)
        except OSError:
            pass


class Node:
    """A ``ray start --block`` in a session of its own, from ``cwd``, logging to ``cwd/ray.log``."""

    def __init__(self, args: list[str], cwd: Path, env: dict):
        self.cwd, self.log = cwd, cwd / "ray.log"
        self.proc = subprocess.Popen([RAY, "start", "--block", "--disable-usage-stats", *args], cwd=cwd, env=env,
                                     start_new_session=True, stdout=open(self.log, "w"), stderr=subprocess.STDOUT)

    def tail(self) -> str:
        return self.log.read_text()[-1500:] if self.log.exists() else "(no log)"

    def stop(self) -> None:
        kill_session(self.proc.pid, signal.SIGTERM)
        deadline = time.monotonic() + 2
        while _session_pids(self.proc.pid) and time.monotonic() < deadline:
            time.sleep(0.2)
        kill_session(self.proc.pid, signal.SIGKILL)
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """(address, head, second node): one cluster for the module's tests (the test that kills the second
    node runs last, it is the file's last); every process stopped afterwards."""
    # Short paths: Ray's Unix sockets live under the temp dir and a socket path has at most 107 bytes.
    temps = [Path(tempfile.mkdtemp(prefix="rh", dir="/tmp")), Path(tempfile.mkdtemp(prefix="rw", dir="/tmp"))]
    base = tmp_path_factory.mktemp("cluster")
    dirs = {name: base / name for name in ("head", "node")}
    for d in dirs.values():
        d.mkdir()
    # A fast health check: the head declares a killed node dead within seconds (default: about 30 s).
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0", RAY_health_check_period_ms="1000",
               RAY_health_check_timeout_ms="1000", RAY_health_check_failure_threshold="3", OMP_NUM_THREADS="1")
    port = _free_port()
    address = f"127.0.0.1:{port}"
    nodes = []
    try:
        head = Node(["--head", "--port", str(port), "--num-cpus", "1", "--temp-dir", str(temps[0]),
                     "--include-dashboard", "false", "--dashboard-port", str(_free_port()), "--node-ip-address",
                     "127.0.0.1", "--dashboard-agent-listen-port", str(_free_port())], dirs["head"], env)
        nodes.append(head)
        _wait(address, 1, head, env, "the head node")
        second = Node(["--address", address, "--num-cpus", "1", "--temp-dir", str(temps[1]), "--node-ip-address",
                       "127.0.0.1", "--dashboard-agent-listen-port", str(_free_port())], dirs["node"], env)
        nodes.append(second)
        _wait(address, 2, second, env, "the second node")
        # Each node's session in its own temp dir.
        for t in temps:
            assert list(t.glob("session_*/logs")), f"no Ray session under {t}"
        yield address, head, second
    finally:
        for n in reversed(nodes):
            n.stop()
        for t in temps:
            shutil.rmtree(t, ignore_errors=True)


@pytest.fixture
def driver(tmp_path):
    """The driver's directory, one per test (its output folders relative to it)."""
    d = tmp_path / "driver"
    d.mkdir()
    return d


def _wait(address: str, count: int, node: Node, env: dict, what: str, timeout: float = 60) -> None:
    probe = (f"import ray, sys; ray.init(address={address!r}, log_to_driver=False); "
             f"print(sum(n['Alive'] for n in ray.nodes()))")
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if node.proc.poll() is not None:
            pytest.skip(f"Ray cannot start {what} here (ray start exited {node.proc.returncode}): {node.tail()}")
        try:
            r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=30, env=env)
            if r.returncode == 0 and int(r.stdout.strip().splitlines()[-1]) >= count:
                return
        except (subprocess.TimeoutExpired, ValueError, IndexError):
            pass
        time.sleep(1)
    pytest.skip(f"Ray cannot start {what} here: not up within {timeout:g} s: {node.tail()}")


def _files(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name != "progress.jsonl"}


def _drive(script: str, args: list[str], cwd: Path, timeout: float = 240) -> tuple[dict, float]:
    """Run a driver ``script`` in ``cwd`` (a process of its own, with a timeout); its RESULT and wall seconds."""
    t0 = time.perf_counter()
    try:
        proc = subprocess.run([sys.executable, "-c", script, *args], cwd=cwd, capture_output=True, text=True,
                              timeout=timeout, env=dict(os.environ, OMP_NUM_THREADS="1", RAY_USAGE_STATS_ENABLED="0"))
    except subprocess.TimeoutExpired as err:
        pytest.fail(f"the Ray driver did not finish within {timeout:g} s: {(err.stderr or b'')[-2000:]!r}")
    lines = [line for line in proc.stdout.splitlines() if line.startswith("RESULT ")]
    assert proc.returncode == 0 and lines, proc.stderr[-4000:]
    return json.loads(lines[-1][len("RESULT "):]), time.perf_counter() - t0


# A real tiny study on the same two nodes: the factorial pool on Narrow at 2 edges per candidate.
_STUDY_DRIVER = r'''
import json, sys
from ditree_gym.study import plan_study

address = sys.argv[1]
ray = plan_study("factorial", "out", scenarios=["Narrow"], iterations=2, backend="ray", address=address, workers=2,
                 progress=False)
ref = plan_study("factorial", "ref", scenarios=["Narrow"], iterations=2, workers=1, progress=False)
print("RESULT " + json.dumps({"ray": ray, "ref": ref}))
'''

#: Sidecar fields that are measured times (they differ from run to run, whatever the backend).
_TIMING = ("wall_time", "time_to_solution", "time_breakdown", "sidecar_sha256")
_TIMING_STATS = ("cpu_time", "cpu_time_to_solution")


def _untimed(sidecar: dict) -> dict:
    out = {k: v for k, v in sidecar.items() if k not in _TIMING}
    out["stats"] = {k: v for k, v in sidecar.get("stats", {}).items() if k not in _TIMING_STATS}
    return out


def test_a_real_study_on_two_nodes_is_written_by_the_driver_alone_as_the_local_backend_writes_it(cluster, driver):
    address, head, second = cluster
    res, took = _drive(_STUDY_DRIVER, [address], driver)
    assert (res["ray"]["planned"], res["ray"]["reused"], res["ray"]["interrupted"]) == (15, 0, False)
    assert res["ray"]["folder"] == "out/factorial"  # relative to the driver, as asked
    got, ref = _files(driver / "out" / "factorial"), _files(driver / "ref" / "factorial")
    assert sorted(got) == sorted(ref) and len([k for k in got if k.endswith(".npz")]) == 15
    for name in got:
        if name.endswith(".npz"):
            assert got[name] == ref[name], name  # the arrays byte for byte
        elif name != "study.json":
            assert _untimed(json.loads(got[name])) == _untimed(json.loads(ref[name])), name
    assert got["study.json"] == ref["study.json"]
    for node in (head, second):
        stray = [p for p in node.cwd.rglob("*") if p.suffix in (".npz", ".json")]
        assert not stray, f"a worker wrote in its node's directory: {stray}"
    log = [json.loads(line) for line in (driver / "out" / "factorial" / "progress.jsonl").read_text().splitlines()]
    assert len(log) == 15 and {"scenario", "label", "status", "length", "wall_time"} <= set(log[0])
    print(f"two-node Ray study (15 candidates, then the local reference): {took:.1f} s")


# The driver: a process of its own in a directory of its own, the output folder relative to it.
_DRIVER = r'''
import json, os, signal, sys, warnings
from ditree_gym import runner
from ditree_gym.runner import Job

address, second_sid, second_cwd = sys.argv[1], int(sys.argv[2]), sys.argv[3]
BLOB = b"a sampler checkpoint stand-in " * 1000

def jobs(seeds, sleep):
    return [Job(f"Sc{s % 3}/seed{s}-dgb0.85", "ditree_gym._testing:product", {"seed": s, "sleep": sleep, "blob": "ckpt"},
                {"seed": s}) for s in seeds]

def info(d):
    return {"key": d.job.key, "reused": d.reused, "cwd": d.info.get("cwd"), "pid": d.info.get("pid"),
            "node": d.info.get("node"), "fetched": d.info.get("fetched")}

out = {}
# 1. Ray, both nodes, into the relative folder "out"; then the local backend into "ref".
done = list(runner.run(jobs(range(8), 0.4), "out", backend="ray", address=address, workers=2,
                       shared={"ckpt": BLOB}, progress=False))
out["ray"] = [info(d) for d in done]
runner.run_all(jobs(range(8), 0.0), "ref", shared={"ckpt": BLOB}, progress=False)
# 2. Kill the second node while it runs a job.
killed, error, seen = False, None, []
try:
    for d in runner.run(jobs(range(8), 1.0), "kill", backend="ray", address=address, workers=2,
                        shared={"ckpt": BLOB}, progress=False):
        seen.append(info(d))
        if not killed and d.info.get("cwd") == second_cwd:
            for entry in os.listdir("/proc"):
                if entry.isdigit():
                    try:
                        if os.getsid(int(entry)) == second_sid:
                            os.kill(int(entry), signal.SIGKILL)
                    except OSError:
                        pass
            killed = True
except runner.RunnerError as err:
    error = str(err)
out["kill"] = {"killed": killed, "error": error, "done": seen}
# 3. A rerun completes what is left (on the head alone).
out["rerun"] = [info(d) for d in runner.run(jobs(range(8), 1.0), "kill", backend="ray", address=address, workers=2,
                                            shared={"ckpt": BLOB}, progress=False)]
runner.run_all(jobs(range(8), 0.0), "ref_kill", shared={"ckpt": BLOB}, progress=False)
print("RESULT " + json.dumps(out))
'''


def test_two_nodes_without_shared_storage_write_the_local_bytes_and_survive_a_killed_node(cluster, driver):
    """Last in the file: it kills the cluster's second node."""
    address, head, second = cluster
    res, took = _drive(_DRIVER, [address, str(second.proc.pid), str(second.cwd)], driver)

    # 1. Both nodes ran jobs, each in its node's directory, none in the driver's; the files are the driver's
    #    alone and equal the local backend's byte for byte; the blob fetched at most once per worker process.
    ray_runs = res["ray"]
    cwds = {r["cwd"] for r in ray_runs}
    assert cwds == {str(head.cwd), str(second.cwd)}, cwds
    assert len({r["node"] for r in ray_runs}) == 2
    per_pid: dict = {}
    for r in ray_runs:
        per_pid.setdefault(r["pid"], []).extend(r["fetched"])
    assert all(v == ["ckpt"] for v in per_pid.values()), per_pid
    got, ref = _files(driver / "out"), _files(driver / "ref")
    assert len(got) == 16 and got == ref
    for node in (head, second):
        stray = [p for p in node.cwd.rglob("*") if p.suffix in (".npz", ".json")]
        assert not stray, f"a worker wrote in its node's directory: {stray}"

    # 2. The second node killed mid-run: its job retried on the head, or named; nothing finished lost.
    kill = res["kill"]
    assert kill["killed"], "no job ran on the second node before the end"
    finished = [r["key"] for r in kill["done"]]
    if kill["error"] is not None:
        assert "not done" in kill["error"] and "rerun" in kill["error"], kill["error"]
    for key in finished:
        assert (driver / "kill" / f"{key}.json").is_file()
    after_kill = kill["done"][finished.index(next(r["key"] for r in kill["done"]
                                                                if r["cwd"] == str(second.cwd))) + 1:]
    assert all(r["cwd"] == str(head.cwd) for r in after_kill), after_kill

    # 3. The rerun reuses every finished job and makes the rest; the result equals the local backend's.
    rerun = res["rerun"]
    assert sorted(r["key"] for r in rerun if r["reused"]) == sorted(finished)
    assert len(rerun) == 8 and all(r["cwd"] == str(head.cwd) for r in rerun if not r["reused"])
    assert _files(driver / "kill") == _files(driver / "ref_kill")
    print(f"two-node Ray driver: {took:.1f} s; after the kill: {len(finished)}/8 done"
          f"{', error: ' + kill['error'] if kill['error'] else ', the lost job retried'}")

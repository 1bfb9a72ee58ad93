"""Writers and processes of issue 30: one writer per output folder, no orphaned worker, no unprobed Ray address.

* W10: a user's dot-files in a result folder (``.notes.md``, ``.zenodo.json``) were deleted by the
  next run: any dot-file with a known suffix counted as a temporary;
* W11: two drivers on one folder removed each other's in-flight temporaries (the first stopped with a
  SaveError or a raw FileNotFoundError); the folder is now locked by its driver and a second one
  refused, naming the first;
* H1: ``--address auto`` with ``RAY_ADDRESS`` or Ray's current-cluster file naming a silent endpoint
  skipped the probe, wrote ``study.json`` and hung in ``ray.init``;
* H2: the spawn workers of a driver killed with SIGKILL planned on, then idled forever; a driver on
  the runner API ended at once on SIGTERM, leaving them too;
* the unclear cases: a ``progress.jsonl`` that is a folder or cannot be appended to, a job folder
  that cannot be made (found after the first job), ``RAY_ADDRESS`` without an address ("the Ray
  cluster at None"), a job whose kwargs do not pickle (named nowhere): each refused before any job runs.

The job functions are ditree_gym/_testing.py's (importable by spawned workers); the drivers that are
killed run in subprocesses. No test needs a Ray cluster: a socket that accepts and never answers stands
in for a silent endpoint, and ``ray.init`` is made to fail at once.
"""

import importlib.util
import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from conftest import SilentServer

from ditree_gym import _io, runner
from ditree_gym.runner import Job
from ditree_gym.study import StudyError, plan_study

PRODUCT = "ditree_gym._testing:product"
NO_RAY = pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="needs ray (the test extra has it)")
pytestmark = pytest.mark.skipif(not hasattr(os, "killpg"), reason="POSIX processes and signals")


def job(key: str, seed: int, sleep: float = 0.0) -> Job:
    return Job(key, PRODUCT, {"seed": seed, "sleep": sleep}, {"seed": seed})


def files_under(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in Path(root).rglob("*") if p.is_file())


# A driver on the runner API, in a process of its own: argv out, workers, then key:seed:sleep per job.
# It prints run_all's counts when it returns.
DRIVER = textwrap.dedent("""
    import json, sys
    from ditree_gym import runner
    from ditree_gym.runner import Job

    out, workers = sys.argv[1], int(sys.argv[2])
    jobs = []
    for spec in sys.argv[3:]:
        key, seed, sleep = spec.split(":")
        jobs.append(Job(key, "ditree_gym._testing:product", {"seed": int(seed), "sleep": float(sleep)},
                        {"seed": int(seed)}))
    res = runner.run_all(jobs, out, workers=workers, progress=False)
    print(json.dumps({"made": res["made"], "interrupted": res["interrupted"]}), flush=True)
""")


def start_driver(tmp: Path, out: Path, workers: int, *specs: str) -> tuple[subprocess.Popen, Path]:
    log = tmp / "driver.log"
    proc = subprocess.Popen([sys.executable, "-c", DRIVER, str(out), str(workers), *specs], cwd=tmp,
                            stdout=open(log, "w"), stderr=subprocess.STDOUT, start_new_session=True)
    return proc, log


def wait_for(what, proc: subprocess.Popen, log: Path, timeout: float = 60.0):
    deadline = time.monotonic() + timeout
    while not (found := what()):
        assert proc.poll() is None, f"the driver exited with {proc.returncode}:\n{log.read_text()}"
        assert time.monotonic() < deadline, f"not within {timeout:g} s:\n{log.read_text()}"
        time.sleep(0.05)
    return found


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()


def _stat(pid: int) -> list[str] | None:
    """The fields of /proc/<pid>/stat after the command name (state, ppid, ...), None when it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return text.rpartition(")")[2].split()


def spawn_workers(parent: int) -> list[int]:
    """The multiprocessing spawn workers of ``parent`` (its children running spawn_main; not the resource tracker)."""
    pids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit() and (fields := _stat(int(entry))) and int(fields[1]) == parent:
            try:
                cmd = Path(f"/proc/{entry}/cmdline").read_bytes()
            except OSError:
                continue
            if b"spawn_main" in cmd and b"resource_tracker" not in cmd:
                pids.append(int(entry))
    return pids


def alive(pid: int) -> bool:
    fields = _stat(pid)
    return fields is not None and fields[0] != "Z"  # a zombie has stopped: it waits for its new parent to reap it


def kill_all(pids) -> None:
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass


# ----- W10: a user's dot-files are theirs -------------------------------------------------------------------

def test_a_users_dot_files_in_a_result_folder_survive_a_run_and_only_temporaries_go(tmp_path):
    out = tmp_path / "out"
    (out / "Sc0").mkdir(parents=True)
    mine = {out / ".notes.md": "# my notes\n", out / ".zenodo.json": "{}\n", out / "Sc0" / ".zenodo.json": "{}\n",
            out / "Sc0" / ".s0.backup.npz": "mine"}
    for path, text in mine.items():
        path.write_text(text)
    killed = [_io._temp_beside(out / "Sc0" / "s0.npz"), _io._temp_beside(out / "s9.json")]  # a killed write's
    res = runner.run_all([job("s9", 9), job("Sc0/s0", 0)], out, progress=False)
    assert res["made"] == 2
    assert {p: p.read_text() if p.exists() else None for p in mine} == mine  # before: every one deleted
    assert not any(p.exists() for p in killed)


# ----- W11: one writer per output folder ----------------------------------------------------------------------

def test_a_second_driver_on_a_folder_is_refused_naming_the_first_and_a_killed_one_blocks_nobody(tmp_path):
    out = tmp_path / "out"
    proc, log = start_driver(tmp_path, out, 1, "a:1:0", "b:2:60")
    try:
        wait_for(lambda: (out / "a.json").exists(), proc, log)
        # Before: nothing stopped it; it removed the first driver's temporaries, which then failed to save.
        with pytest.raises(runner.RunnerError, match=rf"is being written by another process \(pid {proc.pid} on host "):
            runner.run([job("c", 3)], out, progress=False)
        assert not (out / "c.json").exists()
        os.killpg(proc.pid, signal.SIGKILL)  # dies holding the lock: the system lets go of it
        proc.wait()
    finally:
        stop(proc)
    assert runner.run_all([job("c", 3)], out, progress=False)["made"] == 1
    assert not (out / _io.LOCK_FILE).exists()  # the lock file goes with its last holder


def test_one_process_runs_nested_runs_on_one_folder(tmp_path):
    # A study driver may run the runner several times on one folder (or nested ones): it never locks itself out.
    out = tmp_path / "out"
    outer = runner.run([job("Sc0/a", 1), job("Sc0/b", 2)], out, progress=False)
    assert next(outer).job.key == "Sc0/a"
    assert runner.run_all([job("c", 3)], out, progress=False)["made"] == 1
    assert runner.run_all([job("d", 4)], out / "Sc0", progress=False)["made"] == 1
    assert (out / _io.LOCK_FILE).exists()  # still held by the outer run
    assert [d.job.key for d in outer] == ["Sc0/b"]
    assert not (out / _io.LOCK_FILE).exists() and not (out / "Sc0" / _io.LOCK_FILE).exists()


def test_plan_on_a_folder_another_process_writes_is_refused_before_planning(tmp_path, capsys):
    from ditree_gym.agents import make_agent
    from ditree_gym.cli import main

    out = tmp_path / "out"
    proc, log = start_driver(tmp_path, out, 1, "a:1:0", "held:2:60")
    try:
        wait_for(lambda: (out / "a.json").exists(), proc, log)
        rc = main(["plan", "--agent", "rrt", "--scenario", "Narrow", "--iterations", "2", "--out", str(out),
                   "--no-video", "--no-progress"])
        err = capsys.readouterr().err
        # Before: the plan ran beside it (exit status 0), each removing the other's temporaries.
        assert rc == 2 and f"pid {proc.pid} on host" in err, err
        with pytest.raises(ValueError, match=f"pid {proc.pid} on host"):
            make_agent("rrt", progress=False).plan("Narrow", iterations=2, out=out)
        assert not (out / "Narrow").exists()  # nothing planned
    finally:
        stop(proc)


def test_a_folder_lock_records_its_holder_and_is_re_entrant(tmp_path):
    with _io.FolderLock(tmp_path) as lock:
        holder = json.loads((tmp_path / _io.LOCK_FILE).read_text())
        assert holder["pid"] == os.getpid() and holder["host"] == socket.gethostname()
        with _io.FolderLock(tmp_path):
            pass
        assert (tmp_path / _io.LOCK_FILE).exists()
        assert not _io.is_write_temp(tmp_path / _io.LOCK_FILE)  # never removed as a temporary
    lock.release()  # again: nothing
    assert not (tmp_path / _io.LOCK_FILE).exists()


# ----- H1: --address auto is resolved and probed ---------------------------------------------------------------


@pytest.fixture
def ray_env(monkeypatch, tmp_path):
    """No RAY_ADDRESS, Ray's temp dir (its current-cluster file) in tmp_path, and ``ray.init`` failing at once:
    before the fix the study reached it (and there retried a silent endpoint until killed)."""
    import ray

    def refuse(*args, **kwargs):
        raise AssertionError("ray.init reached: the address was not refused first")

    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    monkeypatch.setenv("RAY_TMPDIR", str(tmp_path / "raytmp"))
    monkeypatch.setattr(ray, "init", refuse)
    return tmp_path / "raytmp" / "ray" / "ray_current_cluster"


@NO_RAY
@pytest.mark.parametrize("where", ["RAY_ADDRESS", "current-cluster file"])
def test_address_auto_probes_the_address_it_finds_before_anything_is_written(tmp_path, monkeypatch, ray_env, where):
    with SilentServer() as port:
        address = f"127.0.0.1:{port}"
        if where == "RAY_ADDRESS":
            monkeypatch.setenv("RAY_ADDRESS", address)
        else:
            ray_env.parent.mkdir(parents=True)
            ray_env.write_text(address + "\n")
        t0 = time.perf_counter()
        found = rf"no Ray cluster at '{address}' \(the address 'auto' found it in .*{where}"
        with pytest.raises(StudyError, match=found):
            plan_study("factorial", tmp_path / "out", scenarios=["Narrow"], iterations=2, backend="ray",
                       address="auto", progress=False)
        took = time.perf_counter() - t0
    assert took < 20, f"took {took:.1f} s"  # the probe's 5 s per host, not ray.init's minutes
    assert not (tmp_path / "out").exists() or not files_under(tmp_path / "out")  # no study.json


@NO_RAY
def test_address_auto_that_finds_no_cluster_says_so(tmp_path, monkeypatch, ray_env):
    from ray._private import services

    monkeypatch.setattr(services, "find_gcs_addresses", lambda: frozenset())  # no Ray process on this machine
    with pytest.raises(runner.RunnerError, match="the Ray address 'auto' finds no cluster: RAY_ADDRESS is not set"):
        runner.run([job("a", 1)], tmp_path / "out", backend="ray", address="auto", progress=False)
    assert not (tmp_path / "out").exists()


# ----- H2: no orphaned worker --------------------------------------------------------------------------------

def test_workers_exit_when_their_driver_is_killed(tmp_path):
    proc, log = start_driver(tmp_path, tmp_path / "out", 2, "a:1:60", "b:2:60")
    workers = []
    try:
        workers = wait_for(lambda: len(w := spawn_workers(proc.pid)) == 2 and w, proc, log)
        time.sleep(2.0)  # both in their job
        os.kill(proc.pid, signal.SIGKILL)  # the driver alone, not its workers
        proc.wait()
        deadline = time.monotonic() + 15
        while any(alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        # Before: they planned on (here, slept their 60 s), then waited for work forever.
        assert not [w for w in workers if alive(w)], "workers outlived their driver"
    finally:
        stop(proc)
        kill_all(workers)


def test_a_runner_api_driver_stops_its_workers_on_sigterm_and_keeps_what_finished(tmp_path):
    out = tmp_path / "out"
    proc, log = start_driver(tmp_path, out, 2, "a:1:0", "b:2:60", "c:3:60")
    workers = []
    try:
        wait_for(lambda: (out / "a.json").exists(), proc, log)
        workers = wait_for(lambda: spawn_workers(proc.pid), proc, log)
        time.sleep(1.0)
        os.kill(proc.pid, signal.SIGTERM)
        rc = proc.wait(timeout=30)
        text = log.read_text()
        # Before: SIGTERM's default ended the driver at once (exit status -15), its workers left running.
        assert rc == 0, f"exit status {rc}:\n{text}"
        assert json.loads(text.strip().splitlines()[-1]) == {"made": 1, "interrupted": True}, text
        assert not [w for w in workers if alive(w)]
        assert files_under(out) == ["a.json", "a.npz", runner.PROGRESS_LOG]
    finally:
        stop(proc)
        kill_all(workers)


# ----- the unclear cases: each refused before any job runs -------------------------------------------------------

@pytest.mark.parametrize("log_kind", ["folder", "dangling link"])
def test_a_progress_log_that_cannot_be_appended_to_is_refused_before_any_job(tmp_path, log_kind):
    out = tmp_path / "out"
    out.mkdir()
    if log_kind == "folder":
        (out / runner.PROGRESS_LOG).mkdir()
        message = "is a folder"
    else:
        (out / runner.PROGRESS_LOG).symlink_to(tmp_path / "nowhere" / "progress.jsonl")
        message = "cannot be appended to"
    # Before: IsADirectoryError / FileNotFoundError, after the first job had run and been written.
    with pytest.raises(runner.RunnerError, match=rf"the progress log .*{runner.PROGRESS_LOG}' {message}"):
        runner.run([job("a", 1), job("b", 2)], out, progress=False)
    assert not (out / "a.json").exists()


def test_a_job_folder_that_cannot_be_made_is_refused_before_any_job(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "Sc1").write_text("a file where a job's folder goes")
    # Before: Sc0/s0 ran and was written, then Sc1/s1 ran and could not be saved (SaveError).
    with pytest.raises(runner.RunnerError, match=r"the folder of job 'Sc1/s1' '.*Sc1' exists and is not a folder"):
        runner.run([job("Sc0/s0", 0), job("Sc1/s1", 1)], out, progress=False)
    assert not (out / "Sc0" / "s0.json").exists()


@NO_RAY
def test_ray_address_in_the_environment_without_an_address_is_refused(tmp_path, monkeypatch, ray_env):
    monkeypatch.setenv("RAY_ADDRESS", "127.0.0.1:1")
    # Before: study.json written, then "cannot reach the Ray cluster at None" from ray.init.
    with pytest.raises(StudyError, match=r"RAY_ADDRESS is set \('127.0.0.1:1'\) but no Ray address was given: give "
                                         r"the address 'auto'"):
        plan_study("factorial", tmp_path / "out", scenarios=["Narrow"], iterations=2, backend="ray", progress=False)
    assert not (tmp_path / "out").exists() or not files_under(tmp_path / "out")


@NO_RAY
def test_a_local_ray_instance_never_joins_the_current_cluster(tmp_path, monkeypatch, ray_env):
    import ray

    ray_env.parent.mkdir(parents=True)
    ray_env.write_text("127.0.0.1:1\n")  # left by a `ray start` here: ray.init() without an address joins it
    calls = []

    def init(*args, **kwargs):
        calls.append(kwargs)
        raise RuntimeError("no Ray here")

    monkeypatch.setattr(ray, "init", init)
    with pytest.raises(runner.RunnerError, match="cannot start a local Ray instance"):
        runner.run_all([job("a", 1)], tmp_path / "out", backend="ray", progress=False)
    assert [c.get("address") for c in calls] == ["local"]  # before: None, and Ray joined the file's cluster


def test_a_job_whose_kwargs_do_not_pickle_is_named_before_any_job(tmp_path):
    out = tmp_path / "out"
    bad = Job("Sc0/s1", PRODUCT, {"seed": 1, "tag": lambda: "t"}, {"seed": 1})
    # Before: a PicklingError from the pool's feeder thread naming no job.
    with pytest.raises(runner.RunnerError, match=r"job 'Sc0/s1' \(ditree_gym._testing:product\) cannot be sent to a "
                                                 r"worker process: its kwargs do not pickle"):
        runner.run([job("Sc0/s0", 0), bad], out, workers=2, progress=False)
    assert not (out / "Sc0" / "s0.json").exists()

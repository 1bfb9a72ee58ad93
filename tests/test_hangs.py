"""Hangs and unclear failures of issue 20, each refused or survived within a bounded time.

* W4: a Ray address where another service listens (it accepts TCP but speaks no gRPC) hung the
  study in ``ray.init``'s retries after ``study.json`` was written;
* W5: a pool worker killed mid-candidate hung the study forever (``multiprocessing.Pool`` never
  reports the lost task);
* ``--workers`` had no upper bound, and a pool was spawned with nothing left to plan;
* ``video --out`` to an unwritable, suffix-less, unknown-suffix or folder path gave raw tracebacks
  (after loading and rendering); a failed compact result gave a one-frame video;
* ``env.step`` with NaN (a zero torque) or inf (full torque), ``set_snapshot`` with NaN (the next
  step reset the simulation and reported a collision) were taken silently;
* every OMPL run ended with nanobind's "leaked instances" list on stderr.
"""

import http.server
import importlib.util
import json
import os
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import SilentServer

from ditree_gym.study import StudyError, plan_study
from ditree_gym import runner

NO_RAY = pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="needs ray (the test extra has it)")
NO_OMPL = pytest.mark.skipif(importlib.util.find_spec("ompl") is None, reason="needs ompl (the test extra has it)")


def files_under(root: Path) -> list[Path]:
    return sorted(p for p in Path(root).rglob("*") if p.is_file())


# ----- W4: a Ray address where no Ray cluster is --------------------------------------------------


class _Http:
    """An HTTP/1 server (the standard library's) on 127.0.0.1."""

    def __enter__(self):
        class Quiet(http.server.BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

        self.server = http.server.HTTPServer(("127.0.0.1", 0), Quiet)
        threading.Thread(target=self.server.serve_forever, daemon=True).start()
        return self.server.server_address[1]

    def __exit__(self, *exc):
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture
def no_ray_init(monkeypatch):
    """``ray.init`` made to fail at once: before the fix the study reached it (and there hung for good)."""
    import ray

    def refuse(*args, **kwargs):
        raise AssertionError("ray.init reached: the address was not refused first")

    monkeypatch.setattr(ray, "init", refuse)


@NO_RAY
@pytest.mark.parametrize("service", [SilentServer, _Http], ids=["silent-socket", "http-server"])
def test_a_non_ray_service_at_the_address_is_refused_fast_before_anything_is_written(tmp_path, service, no_ray_init):
    with service() as port:
        address = f"127.0.0.1:{port}"
        t0 = time.perf_counter()
        with pytest.raises(StudyError, match=f"no Ray cluster at '{address}': something listens at 127.0.0.1 port {port}"):
            plan_study("factorial", tmp_path / "out", scenarios=["Narrow"], iterations=2, backend="ray",
                       address=address, progress=False)
        took = time.perf_counter() - t0
    assert took < 20, f"took {took:.1f} s"  # the probe waits at most its 5 s timeout per host
    assert not (tmp_path / "out").exists() or not files_under(tmp_path / "out")  # no study.json, nothing


@NO_RAY
def test_the_cli_names_a_non_ray_address_and_exits_2(tmp_path, capsys, no_ray_init):
    from ditree_gym.cli import main

    with _Http() as port:
        rc = main(["study", "factorial", "--scenarios", "Narrow", "--iterations", "2", "--backend", "ray",
                   "--address", f"127.0.0.1:{port}", "--out", str(tmp_path / "out"), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and f"no Ray cluster at '127.0.0.1:{port}'" in err and "not as a gRPC server" in err, err
    assert not (tmp_path / "out" / "factorial" / "study.json").exists()


@NO_RAY
def test_a_real_ray_cluster_passes_the_check():
    # The probe must accept what a Ray cluster's GCS answers (the address `ray start --head` prints).
    import ray

    assert not ray.is_initialized()
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        address = ray.get_runtime_context().gcs_address
        t0 = time.perf_counter()
        runner.check_ray(address)
        assert time.perf_counter() - t0 < 5
    finally:
        ray.shutdown()


# ----- W5: a worker killed mid-candidate ------------------------------------------------------------
# The study plans on ditree_gym.runner: its local pool's bounded restarts (a killed worker's jobs run
# again in a fresh pool, a job that always kills its worker named) are tested in tests/test_runner.py.


# ----- --workers: bounded, and no pool for nothing -------------------------------------------------------

def test_no_pool_and_no_ray_instance_is_started_when_nothing_is_left(monkeypatch):
    import multiprocessing.process

    def no_process(self):
        raise AssertionError("a worker process was started with nothing to plan")

    monkeypatch.setattr(multiprocessing.process.BaseProcess, "start", no_process)
    assert list(runner._run_local([], 2, {})) == []
    if importlib.util.find_spec("ray") is not None:
        import ray

        monkeypatch.setattr(ray, "init", lambda *a, **k: (_ for _ in ()).throw(AssertionError("ray.init for nothing")))
        assert list(runner._run_ray([], 2, None, {})) == []


@pytest.mark.parametrize("workers, message", [
    ((os.cpu_count() or 1) + 1, "more than this machine's"),
    (0, "workers must be a positive integer"),
])
def test_workers_beyond_the_cpus_or_below_one_are_refused_before_anything_is_written(tmp_path, capsys, workers,
                                                                                       message):
    with pytest.raises(StudyError, match=message):
        plan_study("factorial", tmp_path / "out", scenarios=["Narrow"], iterations=2, workers=workers, progress=False)
    from ditree_gym.cli import main

    assert main(["study", "factorial", "--scenarios", "Narrow", "--iterations", "2", "--workers", str(workers),
                 "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "out").exists() or not files_under(tmp_path / "out")


# ----- video --out and failed compact results ------------------------------------------------------------------

def _plan_result(n=6):
    """A failed run of ``n - 1`` zero torques in Narrow: its states are its actions' replay, as a saved run's
    must be."""
    from ditree_gym.envs.scenarios import get_scenario
    from ditree_gym.planners.results import PlanResult
    from ditree_gym.robots import robot_spec

    scenario = get_scenario("Narrow")
    rep = robot_spec(None).build(scenario).replay(np.zeros((n - 1, 8)))
    return PlanResult(success=False, status="iterations", snapshots=rep.snapshots, actions=np.zeros((n - 1, 8)),
                      length=rep.length, wall_time=0.1,
                      time_to_solution=None, iterations=1, tree_size=1, time_breakdown={},
                      params={"scenario": "Narrow", "agent": "test", "seed": 1, "dgb": 0.5, "rs": 1,
                              "problem": scenario.identity()})


@pytest.fixture
def saved(tmp_path):
    stem = tmp_path / "runs" / "seed1"
    _plan_result().save(stem)
    return stem


@pytest.fixture
def nothing_loaded_or_rendered(monkeypatch):
    import ditree_gym.cli.saved as saved
    import ditree_gym.render as render

    def refuse(*args, **kwargs):
        raise AssertionError("loaded or rendered before the output path was checked")

    monkeypatch.setattr(saved, "load_saved", refuse)
    for name in ("plan_frames", "comparison_frames"):
        monkeypatch.setattr(render, name, refuse)


_READ_ONLY = "read-only"


@pytest.mark.parametrize("out, problem", [
    ("/proc/x.mp4", "cannot be written"),
    (_READ_ONLY, "cannot be written"),
    ("{tmp}/x.xyz", "has the suffix '.xyz', which is no video format"),
    ("{tmp}/x", "has no suffix"),
    ("{tmp}", "is a folder"),
], ids=["proc", "read-only-dir", "unknown-suffix", "no-suffix", "existing-dir"])
@pytest.mark.parametrize("compare", [False, True], ids=["one", "compare"])
def test_a_bad_video_output_is_named_before_loading_or_rendering(tmp_path, saved, capsys, nothing_loaded_or_rendered,
                                                                 out, problem, compare):
    from ditree_gym.cli import main

    if out == _READ_ONLY:
        if os.geteuid() == 0:
            pytest.skip("root writes into a read-only folder")
        (tmp_path / "ro").mkdir()
        os.chmod(tmp_path / "ro", 0o555)
        out = str(tmp_path / "ro" / "x.mp4")
    out = out.format(tmp=tmp_path)
    args = ["video", *(["--compare"] if compare else []), str(saved), "--out", out, "--height", "96"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert f"video output {out!r}" in err and problem in err, err
    assert "Traceback" not in err
    assert not list(tmp_path.glob("x*"))


def test_video_of_a_failed_compact_result_is_refused_not_one_frame(tmp_path, capsys):
    from ditree_gym.cli import main

    stem = tmp_path / "runs" / "seed1"
    _plan_result().save(stem, compact=True)  # as a study saves a failure: its summary only
    assert main(["video", str(stem), "--out", str(tmp_path / "v.mp4"), "--height", "96"]) == 2
    err = capsys.readouterr().err
    assert str(stem) in err and "no trajectory" in err and "nothing to show" in err, err
    assert not (tmp_path / "v.mp4").exists()
    # --compare --all leaves it out, says so, and shows the rest.
    _plan_result().save(tmp_path / "runs" / "seed2")
    assert main(["video", "--compare", str(tmp_path / "runs"), "--all", "--every", "5", "--height", "96",
                 "--out", str(tmp_path / "c.gif")]) == 0
    captured = capsys.readouterr()
    assert "leaving out 1 failed result(s) saved without a trajectory: seed1" in captured.err
    assert json.loads(captured.out)["frames"] == 2 and (tmp_path / "c.gif").is_file()


# ----- NaN / inf actions and snapshots ------------------------------------------------------------------------

@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf], ids=["nan", "inf", "-inf"])
def test_env_step_refuses_non_finite_actions_naming_them(bad):
    from ditree_gym.envs.ant_maze import DiTreeAntMazeEnv

    env = DiTreeAntMazeEnv("Narrow")
    env.reset(seed=0)
    before = env.get_snapshot()
    action = np.zeros(8)
    action[[3, 6]] = bad
    with pytest.raises(ValueError, match=rf"not finite: action\[3\] = {bad}, action\[6\] = {bad}"):
        env.step(action)
    assert np.array_equal(env.get_snapshot(), before)  # nothing was stepped
    env.close()


def test_set_snapshot_and_the_planning_paths_refuse_nan_naming_the_entries():
    from ditree_gym.envs.ant_maze import DiTreeAntMazeEnv
    from ditree_gym.envs.planning import PlanningWrapper, replay

    env = PlanningWrapper(DiTreeAntMazeEnv("Narrow"))
    env.reset(seed=0)
    good = env.get_state()
    snap = good.copy()
    snap[5] = np.nan
    with pytest.raises(ValueError, match=r"not finite: snapshot\[5\] = nan"):
        env.unwrapped.set_snapshot(snap)
    with pytest.raises(ValueError, match=r"not finite: snapshot\[5\] = nan"):
        env.set_state(snap)
    assert np.array_equal(env.get_state(), good)
    _, _, terminated, _, info = env.step(np.zeros(8))  # the env still steps from its own state
    assert not info["collision"] and not terminated
    actions = np.zeros((4, 8))
    actions[2, 1] = np.inf
    with pytest.raises(ValueError, match=r"not finite: actions\[2, 1\] = inf"):
        env.propagate(good, actions)
    with pytest.raises(ValueError, match=r"not finite: actions\[2, 1\] = inf"):
        replay("Narrow", actions)
    env.close()


# ----- OMPL: no nanobind leak report -----------------------------------------------------------------------------

@NO_OMPL
def test_ompl_runs_end_without_nanobind_leak_reports(tmp_path):
    script = textwrap.dedent("""
        from ditree_gym.envs.scenarios import make_scenario
        from ditree_gym.agents import make_agent
        from ditree_gym.planners.ompl import OMPLPlanner

        tiny = make_scenario([[1, 1, 1, 1, 1], [1, 0, 0, 0, 1], [1, 1, 1, 0, 1], [1, 0, 0, 0, 1], [1, 1, 1, 1, 1]],
                             (1, 1), (1, 2), name="Tiny")
        solved = OMPLPlanner(tiny, "rrt", seed=1).plan(iterations=400)  # reaches the goal (tests/test_ompl.py)
        print("solved", solved.success)
        for name in ("ompl-rrt", "ompl-kpiece", "ompl-est", "ompl-syclop-rrt", "ompl-syclop-est"):
            res = make_agent(name, progress=False).plan("Narrow", iterations=20)
            print(name, res.status)
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300,
                          env=dict(os.environ, MUJOCO_GL="egl"))
    assert proc.returncode == 0, proc.stderr
    assert "solved True" in proc.stdout and proc.stdout.count("iterations") == 5, proc.stdout
    assert "leaked" not in proc.stderr, proc.stderr[:2000]
    # The CLI too (its plan writes results and a figure).
    proc = subprocess.run([sys.executable, "-m", "ditree_gym", "plan", "--agent", "ompl-kpiece", "--scenario", "Narrow",
                           "--iterations", "20", "--no-video", "--no-progress", "--out", str(tmp_path / "runs")],
                          capture_output=True, text=True, timeout=300, env=dict(os.environ, MUJOCO_GL="egl"))
    assert proc.returncode == 0, proc.stderr
    assert "leaked" not in proc.stderr, proc.stderr[:2000]

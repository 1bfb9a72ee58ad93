"""A newcomer's first hour: the ecosystem's checkers as their docs call them, a headless machine,
RecordVideo, the command line explaining itself, CPU budgets from the command line, a
self-contained repository, a light ``import``, and the MuJoCo version a saved result needs."""

import json
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from ditree_gym.cli import main

ROOT = Path(__file__).resolve().parents[1]


def _headless_env() -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["MUJOCO_GL"] = "egl"
    return env


def _run_python(code: str, timeout: int = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout,
                          env=_headless_env(), cwd=ROOT)


# ----- the checkers, as their documentation calls them -------------------------------------------

def test_gymnasium_check_env_with_its_render_checks_on_a_headless_machine():
    # Gymnasium's checker makes the env once per listed render mode; "human" aborted the
    # interpreter in GLFW (SIGABRT) on a machine without a display. A subprocess, so an abort fails
    # this test instead of killing the suite.
    code = ("import warnings, gymnasium as gym, ditree_gym\n"
            "from gymnasium.utils.env_checker import check_env\n"
            "env = gym.make('DiTreeAntMaze-Narrow', width=64, height=64)\n"
            "assert 'human' not in env.unwrapped.metadata['render_modes'], env.unwrapped.metadata\n"
            "with warnings.catch_warnings(record=True) as caught:\n"
            "    warnings.simplefilter('always')\n"
            "    check_env(env.unwrapped)\n"
            "other = [str(w.message) for w in caught if 'infinity' not in str(w.message)]\n"
            "assert not other, other\n"
            "print('ok')\n")
    proc = _run_python(code)
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-3000:])
    assert proc.stdout.strip() == "ok"


def test_stable_baselines3_check_env_as_documented():
    # SB3 documents check_env(env) on the environment instance; on the gym.make() wrapper stack it
    # calls compute_reward on Gymnasium's TimeLimit, which (Gymnasium 1.x) forwards no attributes.
    from stable_baselines3.common.env_checker import check_env

    env = gym.make("DiTreeAntMaze-Narrow")
    check_env(env.unwrapped)
    env.close()


def test_human_render_mode_without_a_display_is_a_clear_error_not_an_abort():
    code = ("import gymnasium as gym, ditree_gym\n"
            "try:\n"
            "    gym.make('DiTreeAntMaze-Narrow', render_mode='human')\n"
            "except RuntimeError as err:\n"
            "    print('refused:', err)\n")
    proc = _run_python(code, timeout=120)
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-2000:])  # -6 would be the SIGABRT
    assert "refused:" in proc.stdout and "no display" in proc.stdout and "rgb_array" in proc.stdout


def test_record_video_wrapper_writes_a_video(tmp_path):
    pytest.importorskip("moviepy", reason="RecordVideo needs moviepy: pip install 'ditree-gym[notebook]'")
    env = gym.make("DiTreeAntMaze-Narrow", render_mode="rgb_array", width=64, height=64)
    env = gym.wrappers.RecordVideo(env, str(tmp_path / "videos"), episode_trigger=lambda e: True,
                                   disable_logger=True)
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.zeros(8, dtype=np.float32))
    env.close()
    (video,) = (tmp_path / "videos").glob("*.mp4")
    assert video.stat().st_size > 1000


def test_the_extras_carry_moviepy():
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    for extra in ("notebook", "test"):
        assert any(req.startswith("moviepy") for req in extras[extra]), extra


# ----- the command line explains itself ------------------------------------------------------------

def test_version(capsys):
    import mujoco

    import ditree_gym

    assert main(["--version"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"ditree-gym {ditree_gym.__version__} ") and f"MuJoCo {mujoco.__version__}" in out


def test_help_names_every_subcommand_agent_choice_and_default(capsys):
    from ditree_gym.agents import agent_names
    from ditree_gym.budget import CLOCKS
    from ditree_gym.cli.parser import BACKEND_CHOICES, CLOCK_CHOICES, build_parser
    from ditree_gym.render import VIDEO_EVERY
    from ditree_gym.study.planning import BACKENDS

    assert main(["--help"]) == 0
    top = capsys.readouterr().out
    description = build_parser().description
    for command in ("scenarios", "rollout", "plan", "study", "video"):
        assert command in description
    assert "``" not in description and "examples:" in top and "ditree-gym plan --scenario" in top
    assert sorted(CLOCK_CHOICES) == sorted(CLOCKS) and sorted(BACKEND_CHOICES) == sorted(BACKENDS)

    assert main(["plan", "--help"]) == 0
    plan = " ".join(capsys.readouterr().out.split())
    for name in agent_names():  # the ompl-* agents too
        assert name in plan, name
    assert "--clock {cpu,wall}" in plan and "(default: cpu)" in plan and "(default: runs/plan)" in plan

    assert main(["study", "--help"]) == 0
    study = " ".join(capsys.readouterr().out.split())
    assert "--backend {local,ray}" in study and "--clock {cpu,wall}" in study and "(default: 1)" in study
    assert "factorial: Table I" in study  # the positional is explained

    assert main(["rollout", "--help"]) == 0
    rollout = " ".join(capsys.readouterr().out.split())
    assert "--seed SEED seed of the environment reset" in rollout and "(default: 0)" in rollout

    assert main(["video", "--help"]) == 0
    assert f"(default {VIDEO_EVERY}," in " ".join(capsys.readouterr().out.split())


def test_an_unknown_agent_is_named_with_the_known_ones(capsys):
    assert main(["plan", "--agent", "nope", "--iterations", "1"]) == 2
    err = capsys.readouterr().err
    assert "unknown agent 'nope'" in err and "ompl-kpiece" in err


# ----- plan --clock: one Budget from the command line to the planner ------------------------------

def test_plan_budget_counts_cpu_seconds_by_default_and_wall_on_request(tmp_path, capsys):
    for clock, extra in (("cpu", []), ("wall", ["--clock", "wall"])):
        out = tmp_path / clock
        argv = ["plan", "--scenario", "Narrow", "--agent", "rrt", "--budget", "1", "--no-video", "--no-progress",
                "--out", str(out)] + extra
        assert main(argv) == 0
        report = json.loads(capsys.readouterr().out)
        assert report["budget"] == {"seconds": 1.0, "iterations": None, "clock": clock}
        row = report["results"][0]
        assert row["planning_elapsed_s"] > 0 and row["planning_cpu_s"] > 0
        assert report["elapsed_s"] >= row["planning_elapsed_s"] - 0.1 and report["cpu_s"] > 0
        assert row["folder"] == str(out / "Narrow")
        assert str(out / "Narrow" / "seed42-dgb0.05.json") in row["files"]
        assert all(Path(f).is_file() for f in row["files"])
        saved = json.loads((out / "Narrow" / "seed42-dgb0.05.json").read_text())["params"]
        assert saved["budget_clock"] == clock and saved["budget_seconds"] == 1.0


def test_plan_preset_budget_is_counted_on_the_clock_given():
    from ditree_gym.cli.parser import build_parser

    args = build_parser().parse_args(["plan", "--agent", "baseline"])
    assert args.clock == "cpu" and args.budget is None  # the preset's 120 s, counted in CPU seconds


def test_a_bad_budget_is_refused_before_anything_is_planned():
    # In a subprocess with a terminal-less stderr: nothing but the error may be printed, and quickly
    # (no torch import, no sampler load, no progress bar).
    proc = subprocess.run([sys.executable, "-m", "ditree_gym", "plan", "--budget", "-5"], capture_output=True,
                          text=True, timeout=120, env=_headless_env())
    assert proc.returncode == 2
    assert proc.stderr.strip() == "ditree-gym: error: --budget: the time budget must be a positive number of seconds, got -5.0"
    assert proc.stdout == ""


# ----- a self-contained repository -----------------------------------------------------------------

def _repository_files() -> list[Path]:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    listed = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, capture_output=True,
                            text=True, check=True).stdout.splitlines()
    return [ROOT / p for p in listed if (ROOT / p).is_file()]


def test_no_file_of_the_repository_points_outside_it():
    # A user's clone has only the repository: the paper and the design notes live in docs/. (The
    # needles are spelled in pieces so that this file does not match itself.)
    bad = []
    for path in _repository_files():
        if path.suffix in (".npz", ".png", ".pt", ".gif", ".mp4", ".pdf", ".zip"):
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except (UnicodeDecodeError, OSError):
            continue
        for needle in (".." + "/shared", "shared" + "/DESIGN", "shared" + "/paper"):
            if needle in text:
                bad.append(f"{path.relative_to(ROOT)}: {needle}")
    assert not bad, bad


def test_the_repository_carries_license_citation_changelog_and_docs():
    from ditree_gym import ENV_REVISION
    from ditree_gym.hybrid.params import POSTPROCESS_REVISION

    assert "MIT License" in (ROOT / "LICENSE").read_text() and "ditree-gym contributors" in (ROOT / "LICENSE").read_text()
    yaml = pytest.importorskip("yaml")
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0" and cff["type"] == "software" and cff["license"] == "MIT"
    assert "H-Graph" in cff["preferred-citation"]["title"]
    changelog = (ROOT / "CHANGELOG.md").read_text()
    assert f"**Revision {ENV_REVISION}**" in changelog and f"**Revision {POSTPROCESS_REVISION}**" in changelog
    paper = (ROOT / "docs" / "paper.md").read_text()
    for table in ("Table I", "Table II", "Table III", "@unpublished"):
        assert table in paper
    import csv

    for name in ("table1_factorial", "table2_rs"):  # the printed tables are the shipped CSVs
        for row in csv.DictReader((ROOT / "ditree_gym" / "study" / "paper" / f"{name}.csv").open()):
            if row["hgraph"]:
                assert f"| {row['env_name']} | {row['best_ind']} | {row['pool_mean']} |" in paper, row
    assert (ROOT / "docs" / "design.md").is_file() and (ROOT / "ditree_gym" / "py.typed").is_file()
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["authors"] and project["keywords"] and "Typing :: Typed" in project["classifiers"]


# ----- start-up -------------------------------------------------------------------------------------

def test_import_and_make_load_no_planner_training_or_figure_package():
    # The time itself is measured in benchmarks/import_time.py, never asserted.
    code = ("import sys, gymnasium as gym, ditree_gym; gym.make('DiTreeAntMaze-Shapes2')\n"
            "heavy = [m for m in ('torch', 'ompl', 'matplotlib', 'networkx', 'stable_baselines3', 'scipy', 'minari',"
            " 'h5py') if m in sys.modules]\n"
            "print(','.join(heavy))\n")
    proc = _run_python(code, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == ""


# ----- the MuJoCo version a saved result needs --------------------------------------------------------

def _file(stem: Path, suffix: str) -> Path:
    return stem.with_name(stem.name + suffix)  # labels have dots: with_suffix would cut them


def _committed_result() -> Path:
    stem = ROOT / "results" / "peers" / "runs" / "ditree" / "Narrow" / "seed42-dgb0.85-rs1"
    if not _file(stem, ".json").is_file():
        pytest.skip("committed results not present")
    return stem


def test_the_mujoco_requirement_is_a_range_and_the_reproduce_extra_pins_the_committed_results_version():
    from packaging.requirements import Requirement

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    (mujoco_req,) = [Requirement(r) for r in project["dependencies"] if r.startswith("mujoco")]
    assert mujoco_req.specifier.contains("4.1.0") and not mujoco_req.specifier.contains("5.0.0")
    (pinned,) = [Requirement(r) for r in project["optional-dependencies"]["reproduce"]]
    saved = json.loads(_file(_committed_result(), ".json").read_text())["params"]["mujoco"]
    assert str(pinned.specifier) == f"=={saved}" and mujoco_req.specifier.contains(saved)
    assert f"mujoco=={saved}" in project["optional-dependencies"]["test"]  # the suite checks committed results
    from ditree_gym.planners.results import REPRODUCE_MUJOCO

    assert REPRODUCE_MUJOCO == saved  # the message that names the extra names this pin


def test_a_result_that_does_not_replay_under_another_mujoco_names_both_versions(monkeypatch, tmp_path):
    """Under another MuJoCo a committed result replays into a collision (4.1.0 does this to every one
    of them). Simulated here: the version reads 4.1.0 and the replay's arithmetic differs."""
    import mujoco

    import ditree_gym.robots.ant as ant  # the Ant's replay, which a saved result is checked with
    from ditree_gym.planners.results import PlanResult, ResultLoadError

    stem = _committed_result()
    for suffix in (".json", ".npz"):
        shutil.copy(_file(stem, suffix), tmp_path / (stem.name + suffix))
    copy = tmp_path / stem.name
    saved = json.loads(_file(stem, ".json").read_text())["params"]["mujoco"]
    assert PlanResult.load(copy).success  # under the recorded version: verified by its replay

    real_replay = ant.replay

    def other_arithmetic(scenario, actions, *args, **kwargs):  # another integrator: the ant ends elsewhere
        return real_replay(scenario, np.asarray(actions)[: len(actions) // 2], *args, **kwargs)

    monkeypatch.setattr(mujoco, "__version__", "4.1.0")
    monkeypatch.setattr(ant, "replay", other_arithmetic)
    with pytest.raises(ResultLoadError) as err:
        PlanResult.load(copy)
    message = str(err.value)
    assert f"planned under MuJoCo {saved}, replayed under 4.1.0" in message and f"mujoco=={saved}" in message
    assert "ditree-gym[reproduce]" in message


def test_a_run_planned_under_another_mujoco_is_another_run(monkeypatch):
    import mujoco

    from ditree_gym.planners.results import describe_mismatch, identity_mismatch

    saved = json.loads(_file(_committed_result(), ".json").read_text())["params"]
    monkeypatch.setattr(mujoco, "__version__", "4.1.0")
    here = dict(saved, mujoco=mujoco.__version__)
    differ = identity_mismatch(saved, here)
    assert set(differ) == {"mujoco"} and "mujoco" in describe_mismatch(differ)

"""The benchmark scripts' own logic (benchmarks/*.py are scripts, loaded here from their files):
the peers benchmark's per-planner seeds, its clock, its compact resumable runs."""

import importlib.util
import json
from pathlib import Path

import pytest
from conftest import SMALL_MAP

from ditree_gym.envs.scenarios import make_scenario
from ditree_gym.planners import Budget, KinodynamicRRT, UniformControlProposer

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"
TINY = make_scenario(SMALL_MAP, (1, 1), (1, 2), name="Tiny")


def _script(name: str):
    spec = importlib.util.spec_from_file_location(f"bench_{name}", BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def peers():
    return _script("peers")


def test_planner_seeds_are_parsed_and_bad_ones_named(peers):
    planners = ["ditree", "ompl-rrt"]
    assert peers.parse_planner_seeds(["ompl-rrt=42", "ditree=1,2"], planners) == {"ompl-rrt": [42], "ditree": [1, 2]}
    for bad, message in ((["ompl-kpiece=42"], "PLANNER one of"), (["ompl-rrt"], "expected PLANNER=SEED"),
                         (["ompl-rrt=x"], "integers"), (["ompl-rrt=1,1"], "distinct"),
                         (["ompl-rrt=1", "ompl-rrt=2"], "twice")):
        with pytest.raises(ValueError, match=message):
            peers.parse_planner_seeds(bad, planners)


def test_times_are_read_on_the_budgets_clock(peers):
    res = KinodynamicRRT(TINY, UniformControlProposer(), seed=1).plan(Budget(60, 400, "cpu"))
    assert res.success
    cpu_tts, cpu_search = peers.clock_times(res, "cpu")
    wall_tts, _ = peers.clock_times(res, "wall")
    assert cpu_tts == res.stats["cpu_time_to_solution"] and 0 < cpu_tts <= res.stats["cpu_time"]
    assert wall_tts == res.time_to_solution and 0 < cpu_search <= res.stats["cpu_time"]
    # A run saved before the CPU time to solution was recorded has none: an error, never a wall time.
    res.stats.pop("cpu_time_to_solution")
    with pytest.raises(ValueError, match="CPU time"):
        peers.clock_times(res, "cpu")


def test_the_peers_benchmark_saves_compact_runs_and_resumes_them(peers, tmp_path, capsys):
    out = tmp_path / "peers"
    args = ["--planners", "rrt", "--scenarios", "Shapes2", "--seeds", "5", "--budget", "1", "--clock", "cpu",
            "--workers", "1", "--out", str(out)]
    assert peers.main(args) == 0
    capsys.readouterr()
    side = json.loads((out / "runs" / "rrt" / "Shapes2" / "seed5-dgb0.05.json").read_text())
    assert side["arrays"]["compact"] is True and side["params"]["budget_clock"] == "cpu"
    row = json.loads((out / "peers.json").read_text())["runs"][0]
    assert row["clock"] == "cpu" and row["planner"] == "rrt" and row["seed"] == 5
    assert (out / "profile.png").is_file() and (out / "ompl" / "Shapes2.log").is_file()
    assert peers.main(args) == 0  # resumed: nothing planned again
    assert "1 runs already in" in capsys.readouterr().err
    assert peers.main(args + ["--planner-seeds", "rrt=5,6"]) == 0  # seed 6 is new, seed 5 resumed
    assert "1 runs already in" in capsys.readouterr().err
    assert (out / "runs" / "rrt" / "Shapes2" / "seed6-dgb0.05.json").is_file()
    summary = (out / "summary.md").read_text()
    assert "rrt: seeds [5, 6] only" in summary and "CPU seconds" in summary

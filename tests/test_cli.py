import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import SCENARIO_NAMES
from ditree_gym.cli import main


def test_scenarios_table(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    for name in SCENARIO_NAMES:
        assert f"DiTreeAntMaze-{name} " in out


def test_scenarios_json_is_consistent(capsys):
    assert main(["scenarios", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in rows] == SCENARIO_NAMES
    for r in rows:
        assert r["geodesic_lower_bound"] >= r["straight_line"] - 1e-9
        assert r["geodesic_to_goal_region"] < r["geodesic_lower_bound"]
    narrow = next(r for r in rows if r["name"] == "Narrow")
    assert (narrow["rows"], narrow["cols"]) == (6, 11)


@pytest.mark.parametrize("policy", ["navigator", "random"])
def test_rollout_writes_video_figure_and_arrays(tmp_path, policy):
    out = tmp_path / "roll"
    assert main(["rollout", "--scenario", "Narrow", "--policy", policy, "--steps", "12", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 12 and summary["status"] == "running" and summary["policy"] == policy
    for name in summary["files"]:
        assert (out / name).stat().st_size > 1000
    arrays = np.load(out / "rollout.npz")
    assert arrays["snapshots"].shape[0] == 13 and arrays["actions"].shape == (12, 8)


def test_bad_cli_input_exits_with_a_message():
    proc = subprocess.run([sys.executable, "-m", "ditree_gym", "rollout", "--scenario", "Nope"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "unknown scenario 'Nope'" in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "ditree_gym", "rollout", "--steps", "0"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "--steps" in proc.stderr


def test_plan_with_an_hgraph_agent_writes_the_pool_and_the_fused_result(tmp_path, capsys):
    out = tmp_path / "hg"
    argv = ["plan", "--scenario", "Narrow", "--agent", "hgraph-rs", "--proposer", "uniform", "--iterations", "2",
            "--no-video", "--no-progress", "--out", str(out)]
    assert main(argv) == 0
    row = json.loads(capsys.readouterr().out)["results"][0]
    assert row["status"] == "no_pool" and row["solved"] == "0/5" and row["fallback"] is True  # 2 edges solve nothing
    assert row["hgraph_length"] is None and row["best_length"] is None and "no successful candidate" in row["fallback_reason"]
    folder = out / "Narrow"
    assert json.loads((folder / "summary.json").read_text())["candidates"] == 5
    result = json.loads((folder / "hgraph-rs.json").read_text())
    assert result["status"] == "no_pool" and "no successful candidate" in result["fallback_reason"]
    for name in ("hgraph-rs.npz", "hgraph-rs.png", "pool.png", "seed42-dgb0.85-rs0.5.png"):
        assert (folder / name).is_file(), name
    assert not list(folder.glob("*.mp4"))
    assert main(argv) == 0  # a rerun resumes the pool
    capsys.readouterr()
    assert main(argv[:-2] + ["--seed", "3", "--out", str(out)]) == 2
    assert "--seed applies to single-run agents" in capsys.readouterr().err

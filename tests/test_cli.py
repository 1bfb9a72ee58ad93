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

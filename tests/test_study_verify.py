"""A run's recorded cut and the study's verification (issue 33: the study from scratch on any machine).

A CPU-second budget stops a run where the machine's clock says; each run records how many times it
asked (``time_polls``), and :func:`~ditree_gym.budget.reproduction_budget` plans it again to that
exact point. These tests cut real runs with their budget, plan them again to the recorded cut and
compare every bit, and run ``ditree-gym study verify`` on a small study folder planned here.
"""

import json

import numpy as np
import pytest

from ditree_gym import store
from ditree_gym.budget import Budget, reproduction_budget
from ditree_gym.cli import main
from ditree_gym.planners.proposer import proposer_factory
from ditree_gym.planners.results import PlanResult, identity_of
from ditree_gym.planners.rrt import KinodynamicRRT
from ditree_gym.study import verify


def _plan(budget: Budget, seed: int = 42):
    return KinodynamicRRT("Narrow", proposer_factory("flow")[1](1.0), dgb=0.85, seed=seed).plan(budget)


def _same_run(a, b) -> None:
    """Two results of one run: every bit of the path and of the whole tree, and every count."""
    assert a.status == b.status and a.iterations == b.iterations and a.tree_size == b.tree_size
    for name in ("actions", "tree_xy", "tree_parent", "tree_edge_xy", "tree_edge_offsets"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    counts = ("rounds", "edges_kept", "edges_collided", "edges_abandoned", "env_steps", "time_polls")
    assert {k: a.stats[k] for k in counts} == {k: b.stats[k] for k in counts}


def test_a_budget_of_polls_replaces_the_clock_and_is_recorded_only_when_given():
    meter = Budget(polls=3).start()
    assert [meter.out_of_time() for _ in range(4)] == [False, False, True, True] and meter.time_polls == 4
    assert "polls" not in Budget(120.0).as_dict() and "budget_polls" not in Budget(120.0).record()
    assert Budget(iterations=5, polls=7).record()["budget_polls"] == 7
    assert Budget.of(Budget(polls=7).as_dict()) == Budget(polls=7)
    with pytest.raises(ValueError, match="replaces the clock"):
        Budget(seconds=10.0, polls=3)
    with pytest.raises(ValueError, match="positive integer"):
        Budget(polls=0)
    # A run its clock stopped stops at the same poll; any other run gets one more, which it never reaches.
    params = {"budget_seconds": 120.0, "budget_iterations": None, "budget_clock": "cpu"}
    assert reproduction_budget(params, "time", 9) == Budget(clock="cpu", polls=9)
    assert reproduction_budget(params, "goal", 9) == Budget(clock="cpu", polls=10)
    assert reproduction_budget(dict(params, budget_iterations=50), "iterations", 4) == Budget(
        iterations=50, clock="cpu", polls=5)


def test_a_run_its_cpu_budget_cuts_is_planned_again_to_the_same_cut():
    # 1.5 CPU-s is far from enough for Narrow (its candidates need 5-15): the clock cuts the search.
    cut = _plan(Budget(seconds=1.5, clock="cpu"))
    assert cut.status == "time" and not cut.success and cut.stats["time_polls"] == cut.stats["rounds"] + 1
    again = _plan(reproduction_budget(cut.params, cut.status, cut.stats["time_polls"]))
    _same_run(again, cut)
    assert again.params["budget_polls"] == cut.stats["time_polls"] and again.params["budget_seconds"] is None
    # The check can fail: a cut one poll earlier is another tree.
    earlier = _plan(Budget(clock="cpu", polls=cut.stats["time_polls"] - 1))
    assert earlier.stats["rounds"] == cut.stats["rounds"] - 1 and earlier.stats["env_steps"] < cut.stats["env_steps"]


def test_a_success_is_planned_again_identically_and_a_tighter_clock_is_reported_not_hidden():
    found = _plan(Budget(seconds=120.0, clock="cpu"))
    assert found.status == "goal"
    again = _plan(reproduction_budget(found.params, found.status, found.stats["time_polls"]))
    _same_run(again, found)
    assert again.success and len(again.actions) == len(found.actions)
    side = json.loads(json.dumps(again.summary()))
    tts = side["stats"]["cpu_time_to_solution"]
    assert verify.budget_here(side, 120.0) is None
    note = verify.budget_here(side, tts / 2)  # a machine twice as slow as the study's budget allows
    assert note is not None and "run out of time" in note


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory):
    """Narrow's 15 factorial candidates at 1 CPU-s each: every one cut by its clock."""
    root = tmp_path_factory.mktemp("tiny")
    assert main(["study", "factorial", "--scenarios", "Narrow", "--budget", "1", "--out", str(root),
                 "--no-progress"]) == 0
    return root


def test_study_verify_plans_candidates_cut_by_their_budget_again_and_finds_them_identical(tiny_study, tmp_path, capsys):
    capsys.readouterr()
    out = tmp_path / "verify"
    code = main(["study", "verify", "--from", str(tiny_study), "--out", str(out), "--sample", "3", "--pools", "0",
                 "--no-progress"])
    report = json.loads(capsys.readouterr().out)
    assert code == 0 and report["identical"] and len(report["candidates"]) == 3
    assert all(r["status"] == "time" and r["same"] for r in report["candidates"])
    assert json.loads((out / verify.REPORT).read_text()) == report
    # Each replan is a file of its own run: the recorded cut is part of its identity.
    row = report["candidates"][0]
    replan = PlanResult.load(out / row["key"], replay=False)
    saved = PlanResult.load(tiny_study / row["key"], replay=False)
    assert replan.params["budget_polls"] == saved.stats["time_polls"]
    assert identity_of(replan.params) != identity_of(saved.params)


def test_compare_candidate_names_what_differs_between_two_runs(tiny_study):
    folder = tiny_study / "factorial" / "Narrow"
    assert verify.compare_candidate(folder / "seed42-dgb0.85-rs1", folder / "seed42-dgb0.85-rs1") == []
    differ = verify.compare_candidate(folder / "seed42-dgb0.85-rs1", folder / "seed142-dgb0.85-rs1")
    assert any(line.startswith("stats.") or line.startswith("actions") for line in differ)


def test_study_verify_refuses_what_it_cannot_check(tiny_study, tmp_path):
    with pytest.raises(verify.VerifyError, match="no such study folder"):
        verify.verify_study(tmp_path / "nothing", tmp_path / "v")
    with pytest.raises(verify.VerifyError, match="is the study folder verified"):
        verify.verify_study(tiny_study, tiny_study)
    with pytest.raises(verify.VerifyError, match="unknown planned study"):
        verify.verify_study(tiny_study, tmp_path / "v", studies=["table9"])
    with pytest.raises(verify.VerifyError, match="sample must be a count"):
        verify.verify_study(tiny_study, tmp_path / "v", sample=-1)
    # A candidate saved before runs recorded their polls cannot be cut where its clock cut it.
    old = tmp_path / "old"
    (old / "factorial" / "Narrow").mkdir(parents=True)
    (old / "factorial" / "study.json").write_bytes((tiny_study / "factorial" / "study.json").read_bytes())
    saved = store.read(tiny_study / "factorial" / "Narrow" / "seed42-dgb0.85-rs1", "result")
    side = {k: v for k, v in saved.sidecar.items() if k not in ("arrays", "sidecar_sha256")}
    side["stats"] = {k: v for k, v in side["stats"].items() if k != "time_polls"}
    store.write(old / "factorial" / "Narrow" / "seed42-dgb0.85-rs1", saved.arrays, side)
    with pytest.raises(verify.VerifyError, match="records no time polls"):
        verify.verify_study(old, tmp_path / "v", sample=None, pools=0)
    # Refused on the command line too, with the flags that only go with verify named.
    assert main(["study", "verify", "--from", str(tiny_study), "--sample", "some"]) == 2
    assert main(["study", "factorial", "--from", str(tiny_study), "--sample", "2", "--out", str(tmp_path / "t")]) == 2

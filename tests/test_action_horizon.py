"""The action horizon of a run (issue 31): how many actions of each predicted chunk the planner executes
before its next sampler call. Another horizon is another run, recorded in its identity and repeatable
from its seed; the default agents, and the committed guided rows, are unchanged; a bad horizon is named."""

import json
from pathlib import Path

import numpy as np
import pytest

from ditree_gym.agents import make_agent
from ditree_gym.agents.base import RunConfig, RunSpec
from ditree_gym.bench import speed
from ditree_gym.envs.scenarios import get_scenario
from ditree_gym.planners import Budget, UniformControlProposer
from ditree_gym.planners.params import GUIDED_ACTION_HORIZON, GUIDED_EULER_STEPS
from ditree_gym.planners.proposer import proposer_identity, with_action_horizon
from ditree_gym.planners.results import identity_mismatch
from ditree_gym.robots import robot_spec
from ditree_gym.sampler.params import ACTION_HORIZON, CHUNK

ROOT = Path(__file__).resolve().parent.parent


def guided_config(scenario: str, **settings) -> RunConfig:
    """The guided agent's run (seed 42, DGB 0.85, RS 1) with ``settings`` added, as the speed benchmark builds it."""
    return RunConfig("guided", "rrt", scenario, RunSpec(42, 0.85, 1.0), "flow", robot_spec(),
                     tuple(dict(revision=2, guided=True, **settings).items()))


def test_another_horizon_is_recorded_in_params_and_identity_and_is_another_run():
    budget = Budget(iterations=3)
    agent = make_agent("guided")
    default = agent.run_params(get_scenario("Narrow"), agent.candidates()[0], budget)
    four = guided_config("Narrow", action_horizon=4).build().params(budget)
    assert four["action_horizon"] == 4 and four["proposer_identity"]["action_horizon"] == 4
    assert four["proposer_identity"]["euler_steps"] == GUIDED_EULER_STEPS  # the guided steps are kept beside it
    # The default guided run keeps the identity it always had: the sampler's own horizon, not recorded there.
    assert default["action_horizon"] == GUIDED_ACTION_HORIZON == ACTION_HORIZON
    assert "action_horizon" not in default["proposer_identity"]
    assert set(identity_mismatch(four, default)) == {"proposer_identity"}
    # Asking for the sampler's own horizon is the default run itself.
    assert not identity_mismatch(guided_config("Narrow", action_horizon=ACTION_HORIZON).build().params(budget), default)


def test_a_seeded_guided_plan_with_another_horizon_repeats_bit_for_bit():
    budget = Budget(iterations=4)
    first, again = (guided_config("Narrow", action_horizon=4).build().plan(budget) for _ in range(2))
    # One edge at a time and 4 | 64: every sampler call executes exactly 4 env steps (the default: 2).
    assert first.stats["env_steps"] == 4 * first.stats["rounds"] > 0
    assert np.array_equal(first.actions, again.actions) and np.array_equal(first.snapshots, again.snapshots)
    assert np.array_equal(first.tree_xy, again.tree_xy) and first.length == again.length
    counts = [{k: v for k, v in res.stats.items() if "cpu" not in k} for res in (first, again)]
    assert counts[0] == counts[1]
    assert first.replay_identical


def test_a_committed_guided_row_replans_the_same_with_the_default_horizon():
    """A row of ``results/speed``'s ``guided`` arm (made before issue 31), replanned where it stopped:
    the same counts, path steps and length, so the default guided agent is the one that made it."""
    meta = json.loads((ROOT / "results/speed/runs/guided/RandHugeMedium/seed42.json").read_text())
    row = meta["row"]
    assert speed.arm_identity("guided") == {k: v for k, v in meta.items()
                                            if k not in ("config", "row", "sidecar_sha256")}
    again = speed.run_one("RandHugeMedium", 42, "guided", 120.0, 0.85, 1, replay=(row["iterations"], row["rounds"]))
    assert again["success"] and not speed.replan_differences(row, again)
    assert again["env_steps"] == ACTION_HORIZON * again["rounds"]


def test_the_speed_arms_with_another_horizon_say_so_in_their_identity():
    assert "action_horizon" not in speed.arm_identity("guided")  # its committed rows stay reusable
    for arm, h in (("guided-h3", 3), ("guided-h4", 4), ("guided-h8", 8)):
        assert speed.arm_identity(arm) == {"guided_euler_steps": GUIDED_EULER_STEPS, "action_horizon": h}


def test_a_copy_records_its_horizon_and_leaves_the_original():
    uniform = UniformControlProposer()
    eight = with_action_horizon(uniform, 8)
    assert eight.action_horizon == 8 and proposer_identity(eight)["action_horizon"] == 8
    assert uniform.action_horizon == CHUNK and proposer_identity(uniform)["action_horizon"] == CHUNK
    assert proposer_identity(eight) == dict(proposer_identity(uniform), action_horizon=8)
    assert with_action_horizon(uniform, CHUNK) is uniform


@pytest.mark.parametrize("bad", [0, -2, CHUNK + 1, 2.5, 4.0, True, "4", None])
def test_a_bad_horizon_is_named(bad):
    message = rf"action_horizon must be an integer from 1 to its chunk {CHUNK}.*got {bad!r}"
    with pytest.raises(ValueError, match=message):
        with_action_horizon(UniformControlProposer(), bad)


def test_a_bad_horizon_of_a_guided_run_is_named_before_planning():
    message = rf"proposer flow: action_horizon must be an integer from 1 to its chunk {CHUNK}\b"
    with pytest.raises(ValueError, match=message):
        guided_config("Narrow", action_horizon=CHUNK * 2).build()

"""The learned policy alone (agent ``policy-mpc``, ``ditree_gym/planners/mpc.py``): closed loop toward the goal,
restarted from the start on a collision or a timeout, replay-verified; its identity is never a DiTree run's."""

import json

import gymnasium as gym
import numpy as np
import pytest
from conftest import SMALL_MAP, counting_factory

from ditree_gym.agents import AGENTS, Baseline, PolicyMPCAgent, ResultClash, RunConfig, RunSpec, make_agent
from ditree_gym.agents.registry import plan_job, plan_job_of
from ditree_gym.cli import main
from ditree_gym.envs.dynamics import AntDynamics
from ditree_gym.envs.planning import replay
from ditree_gym.envs.scenarios import get_scenario, make_scenario
from ditree_gym.planners import Budget, PlanResult, PresetError, proposer_factory
from ditree_gym.planners.mpc import PolicyMPC
from ditree_gym.planners.params import MPC_TIMEOUT_STEPS
from ditree_gym.planners.results import IDENTITY_KEYS, identity_mismatch
from ditree_gym.robots import as_robot

TINY = make_scenario(SMALL_MAP, (1, 1), (1, 2), name="Tiny")  # the goal one cell along the corridor
WALL = make_scenario(SMALL_MAP, (1, 1), (3, 1), name="Wall")  # the goal straight behind a wall


@pytest.fixture(scope="module")
def flow():
    return proposer_factory("flow")[1](1.0)


class Recording:
    """A proposer that passes every query to ``inner`` and keeps its history and previous action."""

    def __init__(self, inner):
        self.inner, self.queries = inner, []
        self.history, self.chunk, self.action_horizon = inner.history, inner.chunk, inner.action_horizon
        self.name, self.identity = inner.name, inner.identity

    def propose(self, query, rng):
        self.queries.append((query.qpos.copy(), query.qvel.copy(), query.prev_action.copy(), query.target_xy.copy()))
        return self.inner.propose(query, rng)


def attempt_starts(rec: Recording, scenario) -> list[int]:
    """Indices of the queries asked from the start state exactly (rest, no history, zero previous action)."""
    root = AntDynamics().initial_snapshot(scenario.start_xy)
    lay = AntDynamics().layout
    return [i for i, (q, v, prev, _) in enumerate(rec.queries)
            if np.array_equal(q[0], np.tile(root[lay.qpos], (len(q[0]), 1)))
            and np.array_equal(v[0], np.tile(root[lay.qvel], (len(v[0]), 1))) and not prev.any()]


def test_a_success_is_deterministic_and_replays_from_the_start(flow):
    a = PolicyMPC(TINY, flow, seed=42).plan(iterations=200)
    b = PolicyMPC(TINY, flow, seed=42).plan(iterations=200)
    assert a.success and a.status == "goal" and a.replay_identical
    assert np.array_equal(a.actions, b.actions) and a.stats["env_steps"] == b.stats["env_steps"]  # bit for bit
    rep = replay(TINY, a.actions)
    assert rep.status == "goal" and np.array_equal(rep.snapshots, a.snapshots) and rep.length == a.length
    s = a.stats
    assert a.iterations == s["proposer_calls"] <= 200
    assert s["attempts"] == s["collisions"] + s["flips"] + s["timeouts"] + 1
    assert s["env_steps"] >= len(a.actions) and a.tree_size == 1 + s["attempts"] and a.time_to_solution is not None
    assert s["cpu_time_to_solution"] <= s["cpu_time"] and s["nearest_goal_distance"] == 0.0
    assert not np.array_equal(PolicyMPC(TINY, flow, seed=43).plan(iterations=200).actions, a.actions)
    # A live robot is planned for as its scenario is: the same run, the same params (the Ant records no robot key).
    robot = as_robot(TINY)
    c = PolicyMPC(robot, flow, seed=42).plan(iterations=200)
    assert np.array_equal(c.actions, a.actions) and np.array_equal(c.snapshots, a.snapshots)
    assert identity_mismatch(c.params, a.params) == {} and "robot" not in c.params
    assert PolicyMPC(robot, flow, robot="ant").robot is robot


def test_a_collision_restarts_from_the_start_state(flow):
    rec = Recording(flow)
    res = PolicyMPC(WALL, rec, seed=42).plan(iterations=150)
    s = res.stats
    assert not res.success and res.status == "iterations" and s["collisions"] >= 2 and s["attempts"] > 2
    assert s["attempts"] == s["collisions"] + s["flips"] + s["timeouts"] + s["abandoned"]
    starts = attempt_starts(rec, WALL)
    assert starts[0] == 0 and len(starts) == s["attempts"]  # every attempt, and only they, from the start
    assert all(np.array_equal(t[0], WALL.goal_xy) for *_, t in rec.queries)  # DGB 1: every query steers to the goal
    # A failure keeps the valid prefix that came nearest the goal: it replays without a collision.
    rep = replay(WALL, res.actions)
    assert rep.status == "running" and len(res.actions) > 0 and np.array_equal(rep.snapshots, res.snapshots)
    assert np.isclose(np.linalg.norm(rep.xy[-1] - WALL.goal_xy), s["nearest_goal_distance"])
    # The figure's tree: one branch from the start per attempt.
    assert res.tree_size == 1 + s["attempts"] and set(res.tree_parent[1:]) == {0}


def test_a_timeout_restarts_from_the_start_state(flow):
    rec = Recording(flow)
    res = PolicyMPC(TINY, rec, seed=0, timeout_steps=10).plan(iterations=30)
    s = res.stats  # 2 env steps a query: 5 queries an attempt, then back to the start
    assert not res.success and s["timeouts"] == s["attempts"] == 6 and s["longest_attempt"] == 10
    assert attempt_starts(rec, TINY) == [0, 5, 10, 15, 20, 25]
    assert res.params["timeout_steps"] == 10 and res.params["proposer_identity"]["timeout_steps"] == 10


def test_a_time_budget_stops_on_its_clock(flow):
    res = PolicyMPC(WALL, flow, seed=1).plan(Budget(0.5, clock="cpu"))
    assert res.status == "time" and not res.success and 0.5 <= res.stats["cpu_time"] < 5


@pytest.mark.parametrize("make, message", [
    (lambda p: PolicyMPC(TINY, p, timeout_steps=0), "timeout_steps must be a positive integer"),
    (lambda p: PolicyMPC(TINY, p, timeout_steps=2.5), "timeout_steps must be a positive integer"),
    (lambda p: PolicyMPC(TINY, p, timeout_steps=1), "at least the proposer's action horizon"),
    (lambda p: PolicyMPC(TINY, p, seed=-1), "seed must be a non-negative integer"),
    (lambda p: PolicyMPC(TINY, p, robot={"name": "ant", "revision": 2}), "the Ant has revision 1 only"),
    (lambda p: PolicyMPC(TINY, p).plan(iterations=0), "iteration budget must be a positive integer"),
    (lambda p: PolicyMPC(TINY, object()), "not an ActionProposer"),
    (lambda p: PolicyMPCAgent(revision=2), "no planner revision or physics threads \\(revision must be 1"),
    (lambda p: PolicyMPCAgent(physics_threads=4), "physics_threads must be 1"),
    (lambda p: PolicyMPCAgent(timeout_steps=-3), "timeout_steps must be a positive integer"),
    (lambda p: PolicyMPCAgent(rs=1.5), "RS must be a number in \\[0, 1\\]"),
    (lambda p: make_agent("policy-mpc", dgb=0.5), "bad parameters"),
    (lambda p: RunConfig("policy-mpc", "policy-mpc", TINY, RunSpec(42, 0.85, 1.0), "uniform", "ant").build(),
     "steers every query to the goal \\(DGB 1\\)"),
])
def test_bad_input_is_named(flow, make, message):
    with pytest.raises((ValueError, TypeError, PresetError), match=message):
        make(flow)


def test_the_agent_preset_uniform_controls_and_the_command_line(tmp_path, capsys):
    agent = make_agent("policy-mpc")
    assert "policy-mpc" in AGENTS and agent.proposer_name == "flow" and agent.budget.seconds == 120
    assert [c.label for c in agent.candidates()] == ["seed42-dgb1-rs1"] == [agent.reference()] and not agent.pool
    assert agent.timeout_steps == MPC_TIMEOUT_STEPS and agent.config()["planner"] == "policy-mpc"
    # Uniform controls are allowed: random torques in closed loop, a floor under the learned policy.
    res = make_agent("policy-mpc", proposer="uniform", seed=3).plan(TINY, iterations=4)
    assert res.params["proposer"] == "uniform" and res.params["proposer_identity"]["name"] == "uniform"
    assert main(["plan", "--agent", "policy-mpc", "--scenario", "Narrow", "--iterations", "20", "--out", str(tmp_path),
                 "--no-video", "--no-progress"]) == 0
    row = json.loads(capsys.readouterr().out)["results"][0]
    assert row["scenario"] == "Narrow" and (tmp_path / "Narrow" / "seed42-dgb1-rs1.png").is_file()
    assert main(["plan", "--agent", "policy-mpc", "--revision", "2", "--iterations", "1", "--out", str(tmp_path),
                 "--no-progress"]) == 2
    assert "no planner revision" in capsys.readouterr().err


def test_saves_resumes_and_acts_like_a_single_run_agent(tmp_path):
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    agent = PolicyMPCAgent(seed=42)
    res = agent.plan(TINY, iterations=200, out=tmp_path)
    assert res.success and (tmp_path / "Tiny" / "seed42-dgb1-rs1.npz").is_file()
    again = PolicyMPCAgent(seed=42, proposer=counting_factory(calls := []))
    with pytest.raises(ResultClash):  # another proposer: another run under the same name
        again.plan(TINY, iterations=200, out=tmp_path)
    resumed = PolicyMPCAgent(seed=42).plan(TINY, iterations=200, out=tmp_path)
    assert np.array_equal(resumed.actions, res.actions) and resumed.wall_time == res.wall_time  # loaded, not replanned
    assert PlanResult.load(tmp_path / "Tiny" / "seed42-dgb1-rs1", scenario=TINY).stats == res.stats and not calls
    env = Monitor(gym.make("DiTreeAntMaze-Custom", maze_map=SMALL_MAP, start_cell=(1, 1), goal_cell=(1, 2)))
    rewards, lengths = evaluate_policy(agent, env, n_eval_episodes=1, return_episode_rewards=True)
    assert rewards == [1.0] and lengths == [len(res.actions)]


def test_its_identity_is_never_a_ditree_runs(tmp_path):
    sc, budget = get_scenario("Narrow"), Budget(iterations=3)
    mpc = PolicyMPCAgent(proposer="uniform")
    ditree = Baseline(dgb=1.0, proposer="uniform")  # the same seed, DGB, RS and label
    cand = mpc.candidates()[0]
    assert cand.label == ditree.candidates()[0].label
    differ = identity_mismatch(mpc.run_params(sc, cand, budget), ditree.run_params(sc, cand, budget))
    assert "proposer_identity" in differ and "proposer_identity" in IDENTITY_KEYS
    assert mpc.run_params(sc, cand, budget)["planner"] == "policy-mpc"
    ditree.plan(TINY, iterations=1, out=tmp_path)
    with pytest.raises(ResultClash, match="proposer_identity"):  # a DiTree run is never reused as policy MPC ...
        mpc.plan(TINY, iterations=1, out=tmp_path)
    other = tmp_path / "other"
    mpc.plan(TINY, iterations=1, out=other)
    with pytest.raises(ResultClash, match="proposer_identity"):  # ... nor the other way round
        ditree.plan(TINY, iterations=1, out=other)


def test_a_runner_job_plans_the_agents_run_with_its_timeout():
    agent = PolicyMPCAgent(proposer="uniform", timeout_steps=64)
    cand, budget = agent.candidates()[0], Budget(iterations=3)
    job = plan_job_of(agent, get_scenario("Narrow"), cand, budget, "Narrow/x")
    product = plan_job(**job.kwargs)
    params = product.sidecar["params"]
    assert params["timeout_steps"] == 64 and params["agent"] == "policy-mpc"
    assert identity_mismatch(params, agent.run_params(get_scenario("Narrow"), cand, budget)) == {}

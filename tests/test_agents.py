"""Planner agents: presets, pools, resume, Ctrl-C, bad input, SB3-style acting, and the `plan` command."""

import json

import gymnasium as gym
import numpy as np
import pytest
from conftest import SMALL_MAP, counting_factory

from ditree_gym.cli import main
from ditree_gym.envs.planning import replay
from ditree_gym.envs.scenarios import make_scenario
from ditree_gym.agents import AGENTS, Baseline, ClassicalRRT, DGBOnly, Factorial, ResultClash, RSSweep, SeedOnly, make_agent
from ditree_gym.planners import (
    PlanResult,
    PoolResult,
    ProposerUnavailable,
    UniformControlProposer,
    list_presets,
    proposer_factory,
)

TINY = make_scenario(SMALL_MAP, (1, 1), (1, 2), name="Tiny")
SOLVING_SEED = 1  # a seed whose uniform-control run reaches TINY's goal within the budgets used here; the
#                  tests that rely on it assert that success, so a change of the planner shows up as a failure


# ----- presets ---------------------------------------------------------------------------------------

def test_every_agent_has_a_preset_with_the_papers_values():
    assert set(AGENTS) <= set(list_presets())
    agents = {name: make_agent(name, proposer="uniform") for name in AGENTS}
    labels = {name: [c.label for c in a.candidates()] for name, a in agents.items()}
    assert labels["baseline"] == ["seed42-dgb0.85-rs1"]
    assert labels["seed-only"] == [f"seed{s}-dgb0.85-rs1" for s in (42, 142, 242, 342, 442)]
    assert labels["dgb-only"] == ["seed42-dgb0.15-rs1", "seed42-dgb0.5-rs1", "seed42-dgb0.85-rs1"]
    assert len(labels["factorial"]) == 15 and set(labels["factorial"]) >= set(labels["seed-only"]) | set(labels["dgb-only"])
    assert labels["rs-sweep"] == [f"seed42-dgb0.85-rs{r:g}" for r in (0, 0.25, 0.5, 0.75, 1)]
    assert agents["rs-sweep"].reference() == "seed42-dgb0.85-rs0.5" and agents["factorial"].reference() == "seed42-dgb0.85-rs1"
    assert labels["rrt"] == ["seed42-dgb0.05"] and agents["rrt"].proposer_name == "uniform"
    assert make_agent("baseline").proposer_name == "flow"  # the learned sampler by default
    assert agents["baseline"].budget.seconds == 120 and agents["rs-sweep"].budget.seconds == 500
    assert not agents["baseline"].pool and agents["factorial"].pool


def test_preset_values_can_be_overridden():
    agent = make_agent("baseline", proposer="uniform", seed=7, budget=3)
    assert [c.label for c in agent.candidates()] == ["seed7-dgb0.85-rs1"] and agent.budget.seconds == 3


# ----- bad input -------------------------------------------------------------------------------------

@pytest.mark.parametrize("make, error, message", [
    (lambda: make_agent("nope"), KeyError, "unknown agent 'nope'"),
    (lambda: Baseline(dgb=1.2, proposer="uniform"), ValueError, "DGB must be a number in \\[0, 1\\]"),
    (lambda: Baseline(rs=-0.5, proposer="uniform"), ValueError, "RS must be a number in \\[0, 1\\]"),
    (lambda: DGBOnly(dgbs=[0.5, 2.0], proposer="uniform"), ValueError, "DGB"),
    (lambda: RSSweep(rs_values=[0, 1.5], proposer="uniform"), ValueError, "RS"),
    (lambda: RSSweep(baseline_rs=0.3, proposer="uniform"), ValueError, "baseline_rs 0.3 is not one of"),
    (lambda: SeedOnly(seeds=[], proposer="uniform"), ValueError, "seeds must not be empty"),
    (lambda: Factorial(seeds=[-1], proposer="uniform"), ValueError, "seed"),
    (lambda: Baseline(budget=0, proposer="uniform"), ValueError, "positive number of seconds"),
    (lambda: Baseline(iterations=-2, proposer="uniform"), ValueError, "positive integer"),
    (lambda: Baseline(proposer="nope"), KeyError, "unknown proposer 'nope'"),
    (lambda: make_agent("baseline", proposer="uniform", colour=1), ValueError, "bad parameters"),
])
def test_bad_agent_input(make, error, message):
    with pytest.raises(error, match=message):
        make()


def test_bad_plan_input():
    agent = Baseline(proposer="uniform")
    with pytest.raises(ValueError, match="no planning budget"):
        agent.plan(TINY)
    with pytest.raises(ValueError, match="positive number of seconds"):
        agent.plan(TINY, budget=-1)
    with pytest.raises(KeyError, match="unknown scenario 'Nope'"):
        agent.plan("Nope", iterations=1)
    with pytest.raises(TypeError, match="expected a scenario"):
        agent.plan(3.5, iterations=1)
    with pytest.raises(ValueError, match="collision radius"):
        agent.plan(gym.make("DiTreeAntMaze-Narrow", collision_radius=1.0), iterations=1)
    with pytest.raises(RuntimeError, match="call plan\\(\\) first"):
        agent.predict(np.zeros(27))


def test_a_missing_learned_sampler_is_a_clear_error(monkeypatch, tmp_path):
    import ditree_gym.sampler.proposer as flow_proposer
    import ditree_gym.sampler.sampler as flow_sampler

    _, factory = proposer_factory("flow")
    monkeypatch.setattr(flow_sampler, "ASSET_DIR", tmp_path / "no-sampler-here")
    flow_proposer.shipped_sampler.cache_clear()
    try:
        with pytest.raises(ProposerUnavailable, match="could not be loaded.*no sampler checkpoint.*--proposer uniform"):
            factory(0.5)
    finally:
        flow_proposer.shipped_sampler.cache_clear()
    with pytest.raises(ValueError, match="refinement strength"):
        factory(1.5)


# ----- planning, pools, resume -----------------------------------------------------------------------

def test_a_single_agent_plans_names_envs_and_scenarios_alike():
    agent = ClassicalRRT(dgb=0.85, seed=SOLVING_SEED)
    res = agent.plan(gym.make("DiTreeAntMaze-Custom", maze_map=SMALL_MAP, start_cell=(1, 1), goal_cell=(1, 2)), iterations=60)
    assert isinstance(res, PlanResult) and res.success
    p = res.params
    assert (p["agent"], p["seed"], p["dgb"], p["rs"], p["proposer"]) == ("rrt", SOLVING_SEED, 0.85, None, "uniform")
    short = Baseline(proposer="uniform", seed=0).plan("Narrow", iterations=2)
    assert short.params["scenario"] == "Narrow" and short.params["rs"] == 1.0 and short.iterations == 2


def test_rs_reaches_the_proposer_factory():
    calls = []
    pool = RSSweep(proposer=counting_factory(calls), rs_values=[0.0, 0.5], baseline_rs=0.5).plan(TINY, iterations=1)
    assert calls == [0.0, 0.5] and [c.params["rs"] for c in pool.candidates] == [0.0, 0.5]
    assert pool.reference == "seed42-dgb0.85-rs0.5"


def test_a_pool_saves_each_candidate_and_resumes(tmp_path):
    calls = []
    agent = SeedOnly(seeds=[0, 1, 2], proposer=counting_factory(calls))
    pool = agent.plan(TINY, iterations=3, out=tmp_path)
    assert isinstance(pool, PoolResult) and len(pool.candidates) == 3 and len(calls) == 3
    folder = tmp_path / "Tiny"
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["candidates"] == 3 and [r["label"] for r in summary["results"]] == [c.label for c in pool.candidates]
    (folder / "seed1-dgb0.85-rs1.json").unlink()  # as if it had not finished
    calls.clear()
    again = agent.plan(TINY, iterations=3, out=tmp_path)
    assert len(calls) == 1  # only the missing candidate was planned
    for a, b in zip(pool.candidates, again.candidates):
        assert np.array_equal(a.actions, b.actions) and np.array_equal(a.tree_xy, b.tree_xy)
    loaded = PoolResult.load(folder, scenario=TINY)  # each candidate replayed: a custom maze's needs its map
    assert [c.label for c in loaded.candidates] == [c.label for c in pool.candidates] and loaded.agent == "seed-only"
    calls.clear()
    # The whole folder is checked before anything is planned: every clashing candidate is named.
    with pytest.raises(ResultClash, match=r"holds 3 result\(s\) of other runs(.|\n)*seed2-dgb0.85-rs1: budget_iterations: saved 3, now 4"):
        agent.plan(TINY, iterations=4, out=tmp_path)
    assert calls == []


def test_ctrl_c_keeps_the_finished_candidates(tmp_path):
    calls = []

    def factory(rs):
        calls.append(rs)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return UniformControlProposer()

    factory.name = "uniform"
    pool = DGBOnly(proposer=factory).plan(TINY, iterations=2, out=tmp_path)
    assert pool.interrupted and [c.label for c in pool.candidates] == ["seed42-dgb0.15-rs1"]
    assert (tmp_path / "Tiny" / "seed42-dgb0.15-rs1.json").is_file()
    assert not (tmp_path / "Tiny" / "seed42-dgb0.5-rs1.json").exists()
    assert json.loads((tmp_path / "Tiny" / "summary.json").read_text())["interrupted"] is True


def test_a_study_plans_every_scenario(tmp_path):
    other = make_scenario(SMALL_MAP, (3, 1), (3, 2), name="Tiny2")
    results = Baseline(proposer="uniform").study([TINY, other], out=tmp_path, iterations=1, progress=False)
    assert list(results) == ["Tiny", "Tiny2"]
    assert (tmp_path / "Tiny2" / "seed42-dgb0.85-rs1.npz").is_file()


# ----- acting like a stable-baselines3 model ---------------------------------------------------------

def test_evaluate_policy_replays_the_plan():
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    agent = ClassicalRRT(dgb=0.85, seed=SOLVING_SEED)
    res = agent.plan(TINY, iterations=60)
    assert res.success
    env = Monitor(gym.make("DiTreeAntMaze-Custom", maze_map=SMALL_MAP, start_cell=(1, 1), goal_cell=(1, 2)))
    rewards, lengths = evaluate_policy(agent, env, n_eval_episodes=1, return_episode_rewards=True)
    assert rewards == [1.0] and lengths == [len(res.actions)]  # reached the goal exactly when the planner did
    assert replay(TINY, res.actions).success == res.success


def test_a_pool_acts_with_its_best_candidate_and_predict_follows_the_plan():
    pool = SeedOnly(seeds=[0, SOLVING_SEED], dgb=0.85, proposer="uniform").plan(TINY, iterations=40)
    assert [c.success for c in pool.candidates] == [False, True]
    agent_actions = pool.best.actions
    agent = SeedOnly(seeds=[0, SOLVING_SEED], dgb=0.85, proposer="uniform")
    agent.result = pool
    a0, state = agent.predict({"observation": np.zeros(27)})
    a1, state = agent.predict({"observation": np.zeros(27)}, state=state)
    assert np.array_equal(a0, agent_actions[0]) and np.array_equal(a1, agent_actions[1]) and a0.dtype == np.float64
    batch, _ = agent.predict(np.zeros((2, 27)), state=np.array([0, 5]), episode_start=np.array([False, True]))
    assert np.array_equal(batch, agent_actions[[0, 0]])
    done, _ = agent.predict(np.zeros(27), state=np.array([len(agent_actions)]))
    assert np.all(done == 0)  # zero torques once the plan is exhausted


# ----- the `plan` command ----------------------------------------------------------------------------

def test_plan_command_writes_results_figure_and_video(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["plan", "--scenario", "Narrow", "--agent", "rrt", "--iterations", "16", "--out", str(out),
                 "--video-every", "60", "--no-progress"]) == 0  # a few frames: offscreen rendering is slow here
    report = json.loads(capsys.readouterr().out)
    assert report["results"][0]["scenario"] == "Narrow"
    folder = out / "Narrow"
    for name in ("seed42-dgb0.05.npz", "seed42-dgb0.05.json", "seed42-dgb0.05.png", "summary.json"):
        assert (folder / name).stat().st_size > 100, name
    assert len(PlanResult.load(folder / "seed42-dgb0.05").actions) > 0  # so the video has frames
    assert (folder / "seed42-dgb0.05.mp4").stat().st_size > 1000


def test_plan_command_pool_and_errors(tmp_path, capsys):
    out = tmp_path / "pool"
    assert main(["plan", "--scenario", "Narrow", "--agent", "dgb-only", "--proposer", "uniform", "--iterations", "1",
                 "--out", str(out), "--no-video", "--no-progress"]) == 0
    assert json.loads((out / "Narrow" / "summary.json").read_text())["candidates"] == 3
    assert (out / "Narrow" / "pool.png").is_file()
    capsys.readouterr()
    for argv, message in [
        (["plan", "--agent", "nope", "--iterations", "1"], "unknown agent 'nope'"),
        (["plan", "--scenario", "Nope", "--iterations", "1"], "unknown scenario 'Nope'"),
        (["plan", "--agent", "factorial", "--seed", "3", "--iterations", "1"], "--seed applies to single-run agents"),
        (["plan", "--agent", "rrt", "--budget", "0"], "positive number of seconds"),
        (["plan", "--agent", "rrt", "--budget", "-5", "--iterations", "2"], "positive number of seconds"),
    ]:
        assert main(argv + ["--out", str(tmp_path / "x"), "--no-progress"]) == 2
        assert message in capsys.readouterr().err


def test_the_planner_revision_is_an_agent_setting_and_part_of_each_runs_identity(tmp_path):
    """Revision 2 (one edge at a time, planners/params.py) is opt-in: an agent records it, its runs
    are other runs than revision 1's (never reused for them), and OMPL agents' jobs ignore it."""
    from ditree_gym.agents.registry import plan_job, plan_job_of
    from ditree_gym.envs import get_scenario
    from ditree_gym.planners import Budget

    tiny = make_scenario(SMALL_MAP, (1, 1), (1, 2), name="Tiny")
    assert make_agent("baseline").revision == 1 and make_agent("baseline").batch == 16
    fast = make_agent("baseline", proposer="uniform", revision=2, seed=1)
    assert fast.batch == 1 and fast.config()["planner_revision"] == 2
    res = fast.plan(tiny, iterations=300, out=tmp_path)
    assert res.params["planner_revision"] == 2 and res.params["batch"] == 1
    with pytest.raises(ResultClash, match="planner_revision: saved 2, now None"):
        make_agent("baseline", proposer="uniform", seed=1).plan(tiny, iterations=300, out=tmp_path)
    with pytest.raises(ValueError, match="revision 2 grows one edge at a time"):
        make_agent("baseline", revision=2, batch=4)
    with pytest.raises(ValueError, match="revision must be one of"):
        make_agent("baseline", revision=3)
    agent = make_agent("ompl-rrt")
    job = plan_job_of(agent, get_scenario("Narrow"), agent.candidates()[0], Budget(None, 5, "cpu"), "Narrow/x")
    assert job.identity["params"]["planner_revision"] is None and plan_job(**job.kwargs)[1]["params"]["agent"] == "ompl-rrt"


@pytest.mark.parametrize("name, overrides, attribute, value", [
    ("ompl-syclop-rrt", {"decomposition": "single"}, "decomposition", "single"),
    ("ompl-kpiece", {}, "planner", "KPIECE1"),
    ("policy-mpc", {"timeout_steps": 77, "proposer": "uniform"}, "timeout_steps", 77),
    ("baseline", {"physics_threads": 2, "proposer": "uniform"}, "physics_threads", 2),
    ("factorial", {"revision": 2, "edge_steps": 40, "proposer": "uniform", "seeds": (1,), "dgbs": (0.5,)},
     "edge_steps", 40),
    ("guided", {"proposer": "uniform"}, "guided", True),
])
def test_every_agent_setting_reaches_the_worker(name, overrides, attribute, value):
    """A study job carries the run's RunConfig: the worker builds the planner from the value the driver
    built (pickled, as a process or Ray worker receives it), every setting included."""
    import pickle

    from ditree_gym.agents.registry import plan_job_of
    from ditree_gym.envs import get_scenario
    from ditree_gym.planners import Budget

    agent = make_agent(name, **overrides)
    job = plan_job_of(agent, get_scenario("Narrow"), agent.candidates()[0], Budget(iterations=2), "Narrow/x")
    config = pickle.loads(pickle.dumps(job.kwargs))["config"]
    worker = config.build()  # what plan_job builds in the worker
    driver = agent.run_config(get_scenario("Narrow"), agent.candidates()[0]).build()
    assert getattr(worker, attribute) == getattr(driver, attribute) == value
    assert worker.params(Budget(iterations=2))["agent"] == name


def test_a_worker_refuses_a_planner_that_is_not_the_drivers_run():
    """The worker states its planner's identity before any work: a config that lost a setting on the
    way is an error naming what differs, never a run of something else saved under the run's name."""
    from dataclasses import replace

    from ditree_gym.agents.registry import plan_job, plan_job_of
    from ditree_gym.envs import get_scenario
    from ditree_gym.planners import Budget

    agent = make_agent("baseline", proposer="uniform", revision=2)
    job = plan_job_of(agent, get_scenario("Narrow"), agent.candidates()[0], Budget(iterations=2), "Narrow/x")
    lost = replace(job.kwargs["config"], settings=(("revision", 1),))
    with pytest.raises(RuntimeError, match="not the run the driver asked for.*planner_revision"):
        plan_job(**dict(job.kwargs, config=lost))

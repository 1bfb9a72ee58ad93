"""The car's learning chain: its demonstrations (Minari), its conditioning and warm start, its training
and the shipped car sampler planning through the agents unchanged."""

import json

import numpy as np
import pytest

from ditree_gym.envs.scenarios import get_scenario
from ditree_gym.robots.car import CarSpec, car_rollout
from ditree_gym.sampler.car import (CAR_ACTION_HORIZON, CAR_CHUNK, CAR_HINDSIGHT_MIN, CarConditioning, car_condition,
                                    car_condition_size, car_warm_start)
from ditree_gym.sampler.sampler import FlowSampler, SamplerLoadError

SPEC = CarSpec()


def _rotated(angle, shift):
    """A batch of car queries and the same queries rotated by ``angle`` and shifted by ``shift`` (world)."""
    rng = np.random.default_rng(3)
    qpos = np.concatenate([rng.uniform(-3, 3, (5, 1, 2)), rng.uniform(-np.pi, np.pi, (5, 1, 1))], axis=2)
    qvel = np.concatenate([rng.uniform(0, 3, (5, 1, 1)), rng.uniform(-1, 1, (5, 1, 1)), rng.uniform(-0.4, 0.4, (5, 1, 1))], 2)
    prev = rng.uniform(-2, 2, (5, 2))
    target = rng.uniform(-4, 4, (5, 2))
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -s], [s, c]])
    q2 = qpos.copy()
    q2[..., :2] = qpos[..., :2] @ rot.T + shift
    q2[..., 2] += angle
    return (qpos, qvel, prev, target), (q2, qvel, prev, target @ rot.T + shift)


def test_conditioning_ignores_where_the_car_is_and_which_way_it_faces():
    a, b = _rotated(1.1, np.array([2.0, -5.0]))
    fa, fb = car_condition(*a), car_condition(*b)
    assert fa.shape == (5, car_condition_size()) == (5, 8) and fa.dtype == np.float32
    assert np.allclose(fa, fb, atol=1e-5)
    # the target straight ahead at 1 m: direction (1, 0), squashed distance tanh(1)
    q = np.zeros((1, 1, 3))
    f = car_condition(q, np.zeros((1, 1, 3)), np.zeros((1, 2)), np.array([[1.0, 0.0]]))
    assert np.allclose(f[0, 5:], [1.0, 0.0, np.tanh(1.0)], atol=1e-6)
    with pytest.raises(ValueError, match=r"\(B, H, 3\)"):
        car_condition(np.zeros((1, 1, 15)), np.zeros((1, 1, 14)), np.zeros((1, 2)), np.zeros((1, 2)))
    with pytest.raises(ValueError, match="prev_action"):
        car_condition(q, np.zeros((1, 1, 3)), np.zeros((1, 8)), np.zeros((1, 2)))


def test_warm_start_is_pursuit_with_shrinking_noise_in_bounds():
    qpos, qvel = np.zeros((3, 3)), np.zeros((3, 3))
    target = np.array([[2.0, 0.0], [0.0, 2.0], [-2.0, 0.0]])
    std = np.array([2.0, 0.5])
    a = car_warm_start(qpos, qvel, target, np.random.default_rng(0), std)
    assert a.shape == (3, CAR_CHUNK, 2)
    assert np.array_equal(a, car_warm_start(qpos, qvel, target, np.random.default_rng(0), std))
    assert np.all(a >= SPEC.action_low) and np.all(a <= SPEC.action_high)
    # without noise the car drives toward each target: closer after the chunk than at the start
    calm = car_warm_start(qpos, qvel, target, np.random.default_rng(0), std, sigma0=0.0)
    ends = np.stack([car_rollout(np.zeros(6), calm[row], SPEC)[-1, :2] for row in range(3)])
    gap = np.linalg.norm(ends - target, axis=1)
    assert gap[0] < 1.5 and gap[1] < 2.0  # straight ahead: well on its way; to the left: closer
    assert car_rollout(np.zeros(6), calm[2], SPEC)[-1, 2] > 1.0  # behind: turning round (toward the left, its side)
    # the noise shrinks over the chunk: late actions deviate less from the noiseless law than early ones
    noisy = np.stack([car_warm_start(qpos[:1], qvel[:1], target[:1], np.random.default_rng(k), std)[0] for k in range(40)])
    calm0 = car_warm_start(qpos[:1], qvel[:1], target[:1], np.random.default_rng(0), std, sigma0=0.0)[0]
    assert np.abs(noisy[:, 0, 1] - calm0[0, 1]).mean() > np.abs(noisy[:, -1, 1] - calm0[-1, 1]).mean()


def test_the_shipped_car_sampler_is_the_cars_with_ditrees_settings():
    from ditree_gym.planners.proposer import sampler_folder

    sampler = FlowSampler.load(sampler_folder("car"))
    assert sampler.robot == "car" and sampler.history == 1 and sampler.chunk == CAR_CHUNK == 64
    assert sampler.action_horizon == CAR_ACTION_HORIZON == 8 and sampler.euler_steps == 1
    assert sampler.net.config["cond_dim"] == car_condition_size() and sampler.net.config["action_dim"] == 2
    assert isinstance(sampler.conditioning, CarConditioning)
    # the Ant's shipped sampler is still the Ant's
    ant = FlowSampler.load()
    assert ant.robot == "ant" and ant.history == 3 and ant.action_horizon == 2 and ant.euler_steps == 2


def test_car_proposals_are_seeded_and_in_the_cars_bounds():
    from ditree_gym.planners.proposer import build_proposer, proposer_factory

    robot = SPEC.build(get_scenario("Narrow"))
    for rs in (1.0, 0.5, 0.0):
        proposer = build_proposer(proposer_factory("flow")[1], rs, "car")
        assert proposer.history == 1 and proposer.action_horizon == 8 and proposer.steps == 1
        hist = np.tile(robot.features(robot.start_state()[None]), (4, 1, 1))
        query = robot.proposal_query(hist, np.zeros((4, 2)), np.tile(robot.scenario.goal_xy, (4, 1)))
        out = proposer.propose(query, np.random.default_rng(1))
        assert out.shape == (4, 64, 2) and np.all(out >= SPEC.action_low) and np.all(out <= SPEC.action_high)
        assert np.array_equal(out, proposer.propose(query, np.random.default_rng(1)))
        assert proposer.identity["checkpoint"] != build_proposer(proposer_factory("flow")[1], rs).identity["checkpoint"]


def test_a_sampler_of_an_unknown_robot_or_another_feature_size_is_refused(tmp_path):
    from ditree_gym.planners.proposer import sampler_folder

    src = sampler_folder("car")
    for name, edit in (("unknown", {"robot": "boat"}), ("history", {"history": 3})):
        folder = tmp_path / name
        folder.mkdir()
        (folder / "flow.pt").write_bytes((src / "flow.pt").read_bytes())
        meta = json.loads((src / "flow.json").read_text()) | edit
        (folder / "flow.json").write_text(json.dumps(meta))
        with pytest.raises(SamplerLoadError, match="boat|history 3"):
            FlowSampler.load(folder)
    # the car's weights under an Ant record (no robot entry): 8 features where the Ant's have 98
    folder = tmp_path / "as-ant"
    folder.mkdir()
    (folder / "flow.pt").write_bytes((src / "flow.pt").read_bytes())
    meta = {k: v for k, v in json.loads((src / "flow.json").read_text()).items() if k not in ("robot", "history")}
    (folder / "flow.json").write_text(json.dumps(meta))
    with pytest.raises(SamplerLoadError, match="conditioning features"):
        FlowSampler.load(folder)


@pytest.mark.parametrize("agent, edges", [("baseline", 1000), ("guided", 300)])  # measured: solved at 1,000 and 300
def test_the_agents_plan_the_car_with_its_sampler_and_replay(agent, edges):
    from ditree_gym.agents import make_agent

    a = make_agent(agent, robot="car", progress=False)
    res = a.plan("Narrow", iterations=edges)
    assert res.success and res.replay_identical
    robot = SPEC.build(get_scenario("Narrow"))
    rep = robot.replay(res.actions)
    assert rep.status == "goal" and np.array_equal(rep.snapshots, res.snapshots)
    assert res.params["robot"]["name"] == "car" and res.params["proposer_identity"]["numerics"].startswith("portable")
    # a seed and an edge budget fix the run
    again = make_agent(agent, robot="car", progress=False).plan("Narrow", iterations=edges)
    assert np.array_equal(again.actions, res.actions)


# ----- demonstrations and training ---------------------------------------------------------------
@pytest.fixture(scope="module")
def car_dataset(tmp_path_factory):
    """A real car recording, small: 2 mazes of 2 episodes of up to 200 steps."""
    import os

    from ditree_gym.datasets import record

    root = tmp_path_factory.mktemp("car-data")
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root / "minari")
    try:
        assert record.main(["--robot", "car", "--transitions", "600", "--episode-steps", "200", "--episodes-per-chunk",
                            "2", "--workers", "1", "--out", str(root / "run"), "--dataset-id", "ditree/car-tiny-v0",
                            "--card", str(root / "card.md")]) == 0
        yield "ditree/car-tiny-v0", root
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def test_car_demonstrations_are_the_true_dynamics_and_resume(car_dataset):
    import minari

    from ditree_gym.datasets import car, record

    dataset_id, root = car_dataset
    chunks = sorted((root / "run" / "chunks").glob("chunk_*.npz"))
    stamps = [c.stat().st_mtime_ns for c in chunks]
    args = ["--robot", "car", "--transitions", "600", "--episode-steps", "200", "--episodes-per-chunk", "2",
            "--workers", "1", "--out", str(root / "run"), "--dataset-id", dataset_id]
    assert record.main(args) == 0 and [c.stat().st_mtime_ns for c in chunks] == stamps  # resumed: nothing redone
    again = car.record_chunk(0, 0, str(root / "again"), 200, 2)
    assert np.array_equal(np.load(again)["states"], np.load(chunks[0])["states"])  # chunk 0 is (seed, 0)'s alone
    dataset = minari.load_dataset(dataset_id)
    summary = json.loads((root / "run" / "summary.json").read_text())
    assert dataset.total_steps == summary["transitions"] >= 600 and summary["robot"] == "car"
    for ep in dataset.iterate_episodes():
        states, actions = ep.observations["observation"], ep.actions
        assert states.shape == (len(actions) + 1, 6) and actions.shape[1] == 2
        assert np.all(actions >= SPEC.action_low) and np.all(actions <= SPEC.action_high)
        # the recorded states are the bicycle model's from the first one, bit for bit
        assert np.array_equal(car_rollout(states[0], actions, SPEC), states[1:])
        assert ep.infos["invalid"].shape == (len(actions) + 1,)
    assert "Dataset card" in (root / "card.md").read_text()
    with pytest.raises(SystemExit):
        record.main(["--robot", "car", "--expert", "x", "--out", str(root / "bad")])


def test_car_training_examples_and_a_resumed_training_export_a_car_sampler(car_dataset, tmp_path):
    import torch

    from ditree_gym.sampler import train
    from ditree_gym.sampler.car import load_car_demonstrations

    dataset_id, _ = car_dataset
    demos = load_car_demonstrations(dataset_id, progress=False)
    assert demos.maps.shape == (len(demos.states), 20, 20) and len(demos.starts) > 0
    assert np.all(demos.starts + CAR_CHUNK <= demos.episode_end[demos.starts])
    batch = demos.batch(demos.starts[:8], np.random.default_rng(0))
    assert batch["cond"].shape == (8, 8) and batch["actions"].shape == (8, CAR_CHUNK, 2)
    i = demos.starts[0]
    assert np.array_equal(batch["actions"][0], demos.actions[i:i + CAR_CHUNK].astype(np.float32))
    later = demos.states[i + CAR_HINDSIGHT_MIN:demos.episode_end[i] + 1, :2]
    dist = np.tanh(np.linalg.norm(later - demos.states[i, :2], axis=1))
    assert np.min(np.abs(dist - batch["cond"][0, -1])) < 1e-5

    args = ["--robot", "car", "--dataset-id", dataset_id, "--out", str(tmp_path / "run"), "--batch", "16",
            "--width", "32", "--blocks", "1", "--checkpoint-every", "2", "--threads", "1"]
    assert train.main(args + ["--steps", "2"]) == 0
    assert torch.load(tmp_path / "run" / "train_state.pt", weights_only=False)["step"] == 2
    assert train.main(args + ["--steps", "4", "--export", str(tmp_path / "art")]) == 0
    # training flushes denormals to zero (process-wide CPU flags) and must undo it: the rest of the
    # process (numpy, MuJoCo, every later test) computes with subnormals again
    assert (np.array([5e-324]) * np.array([1.0]))[0] > 0
    sampler = FlowSampler.load(tmp_path / "art")
    assert sampler.robot == "car" and sampler.meta["training"]["steps"] == 4 and sampler.action_horizon == 8


def test_an_agent_made_without_a_robot_plans_the_robot_of_the_env_it_is_given():
    """The issue's done-when: both envs plan with ``make_agent("guided")``."""
    import gymnasium as gym

    from ditree_gym.agents import make_agent

    for env_id, robot in (("DiTreeAntMaze-Shapes2", "ant"), ("DiTreeCarMaze-Shapes2", "car")):
        env = gym.make(env_id)
        agent = make_agent("guided", progress=False)
        res = agent.plan(env, iterations=24 if robot == "ant" else 300)
        assert agent.robot.name == robot and res.params.get("robot", {"name": "ant"})["name"] == robot
        if robot == "car":  # the car solves Shapes2 in 300 guided edges (measured: 14 nodes); its plan drives the env
            assert res.success
            obs, _ = env.reset()
            for t in range(len(res.actions)):
                action, _ = agent.predict(obs)
                obs, reward, terminated, truncated, info = env.step(action)
            assert terminated and info["success"]
    # an agent made for the Ant refuses the car's env, naming both
    with pytest.raises(ValueError, match="made for the ant.*environment of the car"):
        make_agent("guided", robot="ant", progress=False).plan(gym.make("DiTreeCarMaze-Narrow"), iterations=5)


@pytest.mark.parametrize("name", ["baseline", "seed-only", "dgb-only", "factorial", "rs-sweep", "rrt", "guided",
                                  "guided-seeds", "ompl-rrt", "ompl-kpiece", "ompl-est", "policy-mpc",
                                  "hgraph-factorial", "hgraph-guided", "hgraph-rs"])
def test_every_agent_plans_the_car_unchanged(name):
    """Each registered agent (the Syclop ones need their side environment: tests/test_car_cli.py) on the
    car, a short budget each: every run is the car's, and every success replays to the goal."""
    from ditree_gym.agents import make_agent
    from ditree_gym.hybrid.result import HybridResult
    from ditree_gym.planners.results import PoolResult

    if name.startswith("ompl-"):
        pytest.importorskip("ompl")
    agent = make_agent(name, robot="car", progress=False)
    res = agent.plan("Narrow", budget=0.8 if name.startswith(("ompl-", "policy")) else None,
                     iterations=None if name.startswith(("ompl-", "policy")) else 40)
    robot = SPEC.build(get_scenario("Narrow"))
    if isinstance(res, HybridResult):
        runs = agent.pool_result.candidates
        assert res.length <= min([c.length for c in runs if c.success], default=np.inf) + 1e-9 or not res.success
    else:
        runs = res.candidates if isinstance(res, PoolResult) else [res]
    assert runs and all(r.params["robot"]["name"] == "car" for r in runs)
    for r in runs:
        if r.success:
            rep = robot.replay(r.actions)
            assert rep.status == "goal" and np.array_equal(rep.snapshots, r.snapshots)
    if isinstance(res, HybridResult) and res.success:
        assert robot.replay(res.actions).status == "goal"

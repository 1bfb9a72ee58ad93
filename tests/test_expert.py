"""Tests of the goal-reaching Ant expert (``ditree_gym.expert``): loader, observation, one episode."""

from __future__ import annotations

import json
import os
import shutil

import mujoco
import numpy as np
import pytest
import torch

from ditree_gym.expert.goal_env import (
    GOAL_OBS_RADIUS,
    OBS_DIM,
    AntGoalEnv,
    expert_observation,
    is_flipped,
    load_ant_model,
    reset_ant,
    step_ant,
)
from ditree_gym.expert.policy import ASSET_DIR, ExpertLoadError, ExpertPolicy
from ditree_gym.params import FRAME_SKIP


@pytest.fixture(scope="module")
def expert() -> ExpertPolicy:
    return ExpertPolicy.load()


def _yawed_qpos(yaw: float, xy=(1.0, -2.0)) -> np.ndarray:
    qpos = load_ant_model().qpos0.copy()
    qpos[:2] = xy
    qpos[3:7] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
    return qpos


def test_shipped_artifact_is_safe_and_small():
    sd = torch.load(os.path.join(ASSET_DIR, "policy.pt"), weights_only=True)
    assert all(isinstance(v, torch.Tensor) for v in sd.values())
    size = sum(os.path.getsize(os.path.join(ASSET_DIR, n)) for n in ("policy.pt", "expert.json"))
    assert size < 5e6
    meta = json.load(open(os.path.join(ASSET_DIR, "expert.json")))
    assert len(meta["obs_normalization"]["mean"]) == OBS_DIM
    assert meta["training"]["seed"] == 0 and meta["training"]["steps_done"] > 0


def test_predict_single_and_batch(expert):
    env = AntGoalEnv()
    obs, _ = env.reset(seed=5)
    act, state = expert.predict(obs)
    assert act.shape == (8,) and state is None
    assert np.all(np.abs(act) <= 1.0)
    batch = np.stack([obs, obs * 0.5, obs + 0.1, 100.0 * obs])  # includes out-of-distribution input
    acts, _ = expert.predict(batch)
    assert acts.shape == (4, 8) and np.all(np.abs(acts) <= 1.0)
    np.testing.assert_allclose(acts[0], act, atol=1e-6)  # batching does not change the answer
    stoch, _ = expert.predict(batch, deterministic=False)
    assert stoch.shape == (4, 8) and np.all(np.abs(stoch) <= 1.0)
    with pytest.raises(ValueError):
        expert.predict(obs[:-1])


def test_missing_file_errors(tmp_path):
    with pytest.raises(ExpertLoadError, match="not found"):
        ExpertPolicy.load(str(tmp_path))
    shutil.copy(os.path.join(ASSET_DIR, "expert.json"), tmp_path / "expert.json")
    with pytest.raises(ExpertLoadError, match="not found"):
        ExpertPolicy.load(str(tmp_path))


def test_corrupt_files_error(tmp_path):
    for n in ("policy.pt", "expert.json"):
        shutil.copy(os.path.join(ASSET_DIR, n), tmp_path / n)
    ExpertPolicy.load(str(tmp_path))  # the copy itself loads
    raw = (tmp_path / "policy.pt").read_bytes()
    (tmp_path / "policy.pt").write_bytes(raw[: len(raw) // 2])  # truncated weights
    with pytest.raises(ExpertLoadError, match="corrupt expert weights"):
        ExpertPolicy.load(str(tmp_path))
    (tmp_path / "policy.pt").write_bytes(raw)
    (tmp_path / "expert.json").write_text("{not json")
    with pytest.raises(ExpertLoadError, match="corrupt expert description"):
        ExpertPolicy.load(str(tmp_path))


def test_mismatched_architecture_errors(tmp_path):
    for n in ("policy.pt", "expert.json"):
        shutil.copy(os.path.join(ASSET_DIR, n), tmp_path / n)
    meta = json.load(open(tmp_path / "expert.json"))
    meta["architecture"]["pi"] = [64, 64]
    (tmp_path / "expert.json").write_text(json.dumps(meta))
    with pytest.raises(ExpertLoadError, match="does not match"):
        ExpertPolicy.load(str(tmp_path))


def test_observation_rotation_yaw_90():
    # Torso yawed +90 deg (facing world +y); a goal along world +y is straight ahead.
    qpos, qvel = _yawed_qpos(np.pi / 2), np.zeros(14)
    d = 1.5  # below GOAL_OBS_RADIUS: no squashing
    obs = expert_observation(qpos, qvel, qpos[:2] + [0.0, d])
    assert obs.shape == (OBS_DIM,) and obs.dtype == np.float32
    np.testing.assert_allclose(obs[27:], [d, 0.0], atol=1e-6)
    # Facing +y, world -x is on the ant's left (heading-frame +y) and world +x on its right.
    obs = expert_observation(qpos, qvel, qpos[:2] + [-d, 0.0])
    np.testing.assert_allclose(obs[27:], [0.0, d], atol=1e-6)
    obs = expert_observation(qpos, qvel, qpos[:2] + [d, 0.0])
    np.testing.assert_allclose(obs[27:], [0.0, -d], atol=1e-6)
    # Far goals keep their direction at GOAL_OBS_RADIUS.
    obs = expert_observation(qpos, qvel, qpos[:2] + [0.0, 7.0])
    np.testing.assert_allclose(obs[27:], [GOAL_OBS_RADIUS, 0.0], atol=1e-6)
    # Proprioception is qpos[2:15] then qvel, unchanged.
    qvel = np.arange(14.0)
    obs = expert_observation(qpos, qvel, [0.0, 0.0])
    np.testing.assert_allclose(obs[:13], qpos[2:15], atol=1e-6)
    np.testing.assert_allclose(obs[13:27], qvel, atol=1e-6)


def test_observation_batch_matches_single():
    rng = np.random.default_rng(0)
    qpos = np.stack([_yawed_qpos(y, xy) for y, xy in zip(rng.uniform(-3, 3, 5), rng.normal(size=(5, 2)))])
    qvel, goals = rng.normal(size=(5, 14)), rng.normal(size=(5, 2)) * 3
    batch = expert_observation(qpos, qvel, goals)
    assert batch.shape == (5, OBS_DIM)
    for i in range(5):
        np.testing.assert_allclose(batch[i], expert_observation(qpos[i], qvel[i], goals[i]), atol=1e-6)


def test_env_uses_frame_skip_and_flip_rule():
    env = AntGoalEnv()
    assert env.dt == pytest.approx(0.01 * FRAME_SKIP)
    q = _yawed_qpos(0.0)
    q[3:7] = [0.0, 1.0, 0.0, 0.0]  # upside down: 180 deg about x
    assert is_flipped(q) and not is_flipped(_yawed_qpos(1.0))


def test_short_episode_reaches_goal_3_units(expert):
    model = load_ant_model()
    data = mujoco.MjData(model)
    reset_ant(model, data, np.random.default_rng(7), yaw=0.0)
    goal = data.qpos[:2] + 3.0 * np.array([np.cos(2.0), np.sin(2.0)])  # ahead-left, needs a turn
    for _ in range(300):  # 15 s simulated, ~4x the expected walking time
        step_ant(model, data, expert.act(data.qpos, data.qvel, goal))
        assert not is_flipped(data.qpos)
        if np.linalg.norm(goal - data.qpos[:2]) < 0.5:
            break
    assert np.linalg.norm(goal - data.qpos[:2]) < 0.5


def test_same_physics_as_gymnasium_ant():
    # The expert's simulator must be gymnasium's Ant (ant.xml, frame skip FRAME_SKIP) step for step.
    import gymnasium as gym

    env = gym.make("Ant-v5", frame_skip=FRAME_SKIP).unwrapped
    env.reset(seed=0)
    model = load_ant_model()
    data = mujoco.MjData(model)
    reset_ant(model, data, np.random.default_rng(3))
    env.set_state(data.qpos.copy(), data.qvel.copy())
    rng = np.random.default_rng(4)
    for _ in range(20):
        a = rng.uniform(-1, 1, 8)
        env.step(a)
        step_ant(model, data, a)
    np.testing.assert_allclose(env.data.qpos, data.qpos, atol=1e-9)
    np.testing.assert_allclose(env.data.qvel, data.qvel, atol=1e-9)

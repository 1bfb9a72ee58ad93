import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

from conftest import SCENARIO_NAMES
from ditree_gym.envs.maze import MazeError
from ditree_gym.envs.validity import torso_up_z
from ditree_gym.params import CONTROL_DT, MAX_EPISODE_STEPS, SUCCESS_RADIUS


def test_every_scenario_is_registered_once():
    ids = [i for i in gym.registry if i.startswith("DiTreeAntMaze-")]
    assert sorted(ids) == sorted([f"DiTreeAntMaze-{n}" for n in SCENARIO_NAMES] + ["DiTreeAntMaze-Custom"])
    assert gym.spec("DiTreeAntMaze-Shapes2").max_episode_steps == MAX_EPISODE_STEPS
    env = gym.make("DiTreeAntMaze-Shapes2").unwrapped
    assert env.ant_env.dt == pytest.approx(CONTROL_DT) and env.metadata["render_fps"] == round(1 / CONTROL_DT)


def test_make_prints_no_warning():
    code = ("import warnings; warnings.simplefilter('always'); import gymnasium as gym, ditree_gym; "
            "env = gym.make('DiTreeAntMaze-Shapes2'); env.reset(seed=0); env.step(env.action_space.sample())")
    proc = subprocess.run([sys.executable, "-W", "always", "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == "" and proc.stdout == ""


@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_make_reset_step_render(name):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make(f"DiTreeAntMaze-{name}", render_mode="rgb_array", width=96, height=96)
    scenario = env.unwrapped.scenario
    obs, info = env.reset(seed=1)
    assert obs["observation"].shape == (27,)
    assert np.array_equal(obs["achieved_goal"], scenario.start_xy)  # exact start, no reset noise
    assert np.array_equal(obs["desired_goal"], scenario.goal_xy)
    assert info["success"] is False and info["collision"] is False
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(np.zeros(8, dtype=np.float32))
    assert env.observation_space.contains(obs) and reward == 0.0 and not terminated
    frame = env.render()
    assert frame.shape == (96, 96, 3) and frame.dtype == np.uint8 and frame.std() > 5
    env.close()


def _gymnasium_check(env):
    from gymnasium.utils.env_checker import check_env

    # Velocities are unbounded, so the Box bounds are infinite as in gymnasium's own Ant: the
    # checker's remark on that is expected, any other warning fails the test.
    warnings.filterwarnings("ignore", message=".*Box observation space (minimum|maximum) value is .*infinity")
    check_env(env, skip_render_check=True)


def _sb3_check(env):
    from stable_baselines3.common.env_checker import check_env

    check_env(env, warn=True)


@pytest.mark.parametrize("checker", [_gymnasium_check, _sb3_check], ids=["gymnasium", "stable-baselines3"])
@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_check_env(name, checker):
    env = gym.make(f"DiTreeAntMaze-{name}")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        checker(env.unwrapped)
    env.close()


@pytest.mark.parametrize("mode", ["rgb_array", "depth_array"])
def test_gymnasium_render_checker(mode):
    # check_env's own render pass also opens "human" mode, which needs a display: check the
    # offscreen modes directly with the same checker.
    from gymnasium.utils.passive_env_checker import env_render_passive_checker

    env = gym.make("DiTreeAntMaze-Narrow", render_mode=mode, width=64, height=64)
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env_render_passive_checker(env.unwrapped)
    frame = env.render()
    assert frame.shape[:2] == (64, 64)
    env.close()


def test_custom_scenario_through_gym_make(small_map):
    env = gym.make("DiTreeAntMaze-Custom", maze_map=small_map, start_cell=(1, 1), goal_cell=(3, 1))
    obs, _ = env.reset(seed=0)
    assert np.allclose(obs["achieved_goal"], [-4, 4]) and np.allclose(obs["desired_goal"], [-4, -4])


@pytest.mark.parametrize(
    "kwargs, error, message",
    [
        ({}, ValueError, "no scenario"),
        ({"scenario": "Nope"}, KeyError, "unknown scenario"),
        ({"maze_map": [[1, 1, 1], [1, 0, 1], [1, 1, 1]]}, ValueError, "needs all of"),
        ({"maze_map": [[1, 1, 1], [1, 0, 0], [1, 1, 1]], "start_cell": (1, 1), "goal_cell": (1, 2)}, MazeError, "not closed"),
        ({"scenario": "Narrow", "camera": "side"}, ValueError, "camera"),
        ({"scenario": "Narrow", "reward_type": "shaped"}, ValueError, "reward_type"),
        ({"scenario": "Narrow", "position_noise": 1.0}, ValueError, "position_noise"),
        ({"scenario": "Narrow", "render_mode": "video"}, ValueError, "render_mode"),
        ({"scenario": "Narrow", "success_radius": 0.0}, ValueError, "success_radius"),
        ({"scenario": "Narrow", "collision_radius": -1.0}, ValueError, "collision_radius"),
    ],
)
def test_bad_arguments(kwargs, error, message):
    from ditree_gym.envs.ant_maze import DiTreeAntMazeEnv

    with pytest.raises(error, match=message):
        DiTreeAntMazeEnv(**kwargs)


def test_bad_action_and_reset_options():
    env = gym.make("DiTreeAntMaze-Narrow").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(7))
    with pytest.raises(ValueError, match="options"):
        env.reset(options={"goal_cell": (1, 1)})


def test_position_noise_is_seeded_and_bounded():
    env = gym.make("DiTreeAntMaze-Narrow", position_noise=0.5).unwrapped
    a, _ = env.reset(seed=3)
    b, _ = env.reset(seed=3)
    c, _ = env.reset(seed=4)
    assert np.array_equal(a["achieved_goal"], b["achieved_goal"]) and np.array_equal(a["desired_goal"], b["desired_goal"])
    assert not np.array_equal(a["achieved_goal"], c["achieved_goal"])
    s = env.scenario
    assert np.abs(a["achieved_goal"] - s.start_xy).max() <= 0.5 and np.abs(a["desired_goal"] - s.goal_xy).max() <= 0.5
    env.reset(seed=3)
    assert np.array_equal(env.validity.goal_xy, a["desired_goal"])


def _place(env, xy=None, quat=None):
    """Move the ant's torso (keeping everything else) and return the env for stepping."""
    base = env.unwrapped
    snap = base.get_snapshot()
    q = snap[base.layout.qpos]
    if xy is not None:
        q[:2] = xy
    if quat is not None:
        q[3:7] = quat
    snap[base.layout.qpos] = q
    base.set_snapshot(snap)
    return base


def test_success_terminates_with_reward():
    env = gym.make("DiTreeAntMaze-Narrow")
    env.reset(seed=0)
    goal = env.unwrapped.goal
    _place(env, xy=goal - np.array([SUCCESS_RADIUS * 0.5, 0.0]))  # the cell to the west is free
    _, reward, terminated, truncated, info = env.step(np.zeros(8))
    assert info["success"] and terminated and not truncated and reward == 1.0
    assert info["distance_to_goal"] < SUCCESS_RADIUS


def test_wall_collision_terminates():
    env = gym.make("DiTreeAntMaze-Narrow")
    env.reset(seed=0)
    s = env.unwrapped.scenario
    # 1.0 unit from the wall above the start cell: inside the 1.2 collision disk.
    _place(env, xy=s.start_xy + np.array([0.0, 1.0]))
    _, reward, terminated, _, info = env.step(np.zeros(8))
    assert info["collision"] and not info["flip"] and not info["success"] and terminated and reward == 0.0


def test_collision_can_be_non_terminal():
    env = gym.make("DiTreeAntMaze-Narrow", terminate_on_collision=False)
    env.reset(seed=0)
    _place(env, xy=env.unwrapped.scenario.start_xy + np.array([0.0, 1.0]))
    _, _, terminated, _, info = env.step(np.zeros(8))
    assert info["collision"] and not terminated


def test_flip_is_a_collision():
    env = gym.make("DiTreeAntMaze-Shapes")
    env.reset(seed=0)
    upside_down = np.array([0.0, 1.0, 0.0, 0.0])  # 180 degrees about x
    assert torso_up_z(upside_down) == -1.0
    _place(env, quat=upside_down)
    _, _, terminated, _, info = env.step(np.zeros(8))
    assert info["flip"] and info["collision"] and terminated


def test_dense_reward():
    env = gym.make("DiTreeAntMaze-Narrow", reward_type="dense")
    env.reset(seed=0)
    _, reward, _, _, info = env.step(np.zeros(8))
    assert reward == pytest.approx(np.exp(-info["distance_to_goal"]))

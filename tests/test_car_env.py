"""The car as Gymnasium environments (``ditree_gym/envs/car_maze.py``): registration, spaces, episode
end and rewards, bit-for-bit agreement with the car robot, the planning wrapper, the checkers and the
numpy top-view renderer."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

from conftest import SCENARIO_NAMES
from ditree_gym.envs.car_maze import CarPlanningWrapper, DiTreeCarMazeEnv
from ditree_gym.envs.planning import PlanningWrapper
from ditree_gym.envs.registration import CAR_MAX_EPISODE_STEPS
from ditree_gym.params import CONTROL_DT, MAX_EPISODE_STEPS
from ditree_gym.robots.car import CAR_LAYOUT, CarSpec, car_rollout

SPEC = CarSpec()


@pytest.fixture(scope="module")
def narrow_plan():
    """The CarTracker's actions on Narrow (the geodesic at the car's collision radius) and its propagation."""
    env = gym.make("DiTreeCarMaze-Narrow")
    robot = env.unwrapped.robot
    route = robot.scenario.geodesic_path(robot.collision_radius)
    prop = robot.tracker().track(robot.start_state(), route, robot, 5000, np.random.default_rng(0))
    assert prop.status == "goal"
    return prop


def test_every_scenario_is_registered_for_the_car_with_the_ants_time_limit():
    ids = [i for i in gym.registry if i.startswith("DiTreeCarMaze-")]
    assert sorted(ids) == sorted([f"DiTreeCarMaze-{n}" for n in SCENARIO_NAMES] + ["DiTreeCarMaze-Custom"])
    ant = [i for i in gym.registry if i.startswith("DiTreeAntMaze-")]
    assert len(ant) == len(ids)  # the Ant's ids are unchanged by the shared table
    spec = gym.spec("DiTreeCarMaze-Shapes2")
    assert spec.entry_point == "ditree_gym.envs.car_maze:DiTreeCarMazeEnv" and spec.kwargs == {"scenario": "Shapes2"}
    # the same simulated time as the Ant's limit (500 s)
    assert spec.max_episode_steps == CAR_MAX_EPISODE_STEPS == round(MAX_EPISODE_STEPS * CONTROL_DT / SPEC.dt)
    env = gym.make("DiTreeCarMaze-Shapes2")
    assert env.unwrapped.metadata["render_fps"] == 50 and env.unwrapped.metadata["revision"] == 1


def test_spaces_reset_and_custom_maze():
    env = gym.make("DiTreeCarMaze-Boxes")
    assert env.action_space == gym.spaces.Box(np.array([-10.0, -2.0]), np.array([10.0, 2.0]), dtype=np.float64)
    obs, info = env.reset(seed=0)
    base = env.unwrapped
    assert set(obs) == {"observation", "achieved_goal", "desired_goal"} and obs["observation"].shape == (6,)
    np.testing.assert_array_equal(obs["observation"], base.robot.start_state())
    assert obs["observation"][2] == np.radians(45)  # DiTree's start heading on Boxes
    np.testing.assert_array_equal(obs["achieved_goal"], base.scenario.start_xy)
    np.testing.assert_array_equal(obs["desired_goal"], base.scenario.goal_xy)
    assert base.scenario.maze.scale == 1.0 and env.observation_space.contains(obs)
    assert info == {"success": False, "collision": False, "flip": False,
                    "distance_to_goal": pytest.approx(np.linalg.norm(base.scenario.goal_xy - base.scenario.start_xy))}
    custom = gym.make("DiTreeCarMaze-Custom", maze_map=[[1, 1, 1, 1, 1], [1, 0, 0, 0, 1], [1, 1, 1, 1, 1]],
                      start_cell=(1, 1), goal_cell=(1, 3))
    obs, _ = custom.reset(seed=0)
    np.testing.assert_array_equal(obs["observation"], [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # 1 m cells
    np.testing.assert_array_equal(obs["desired_goal"], [1.0, 0.0])


def test_tracker_plan_replayed_in_the_env_is_the_robots_bit_for_bit(narrow_plan):
    env = gym.make("DiTreeCarMaze-Narrow")
    robot = env.unwrapped.robot
    ref = robot.propagate(robot.start_state(), narrow_plan.actions)
    obs, _ = env.reset(seed=0)
    states, rewards = [], []
    for t, a in enumerate(narrow_plan.actions):
        obs, reward, terminated, truncated, info = env.step(a)
        states.append(obs["observation"])
        rewards.append(reward)
        if terminated or truncated:
            break
    states = np.array(states)
    assert terminated and not truncated and info["success"] and not info["collision"]
    assert t == ref.event_step == len(narrow_plan.actions) - 1
    assert states.tobytes() == ref.snapshots.tobytes() == narrow_plan.snapshots.tobytes()
    assert rewards[-1] == 1.0 and set(rewards[:-1]) == {0.0}
    assert info["distance_to_goal"] <= SPEC.success_radius


def test_collision_terminates_unless_asked_not_to():
    env = gym.make("DiTreeCarMaze-Narrow")
    env.reset(seed=0)
    base = env.unwrapped
    s = base.robot.start_state()
    s[1] += 0.38  # the start cell's top wall is 0.5 m above: the discs (0.1 m) along the heading reach 0.48
    s[2] = np.pi / 2  # pointing up: the front disc reaches 0.38 + 0.175 > 0.5
    base.set_snapshot(s)
    _, reward, terminated, _, info = env.step(np.zeros(2))
    assert info["collision"] and not info["success"] and not info["flip"] and terminated and reward == 0.0
    env = gym.make("DiTreeCarMaze-Narrow", terminate_on_collision=False)
    env.reset(seed=0)
    env.unwrapped.set_snapshot(s)
    _, _, terminated, _, info = env.step(np.zeros(2))
    assert info["collision"] and not terminated


def test_dense_reward_and_clipped_actions():
    env = gym.make("DiTreeCarMaze-Narrow", reward_type="dense")
    env.reset(seed=0)
    obs, reward, _, _, info = env.step(np.array([50.0, -7.0]))  # acts as the bounds (10, -2)
    assert reward == pytest.approx(np.exp(-info["distance_to_goal"]))
    start = env.unwrapped.robot.start_state()
    np.testing.assert_array_equal(obs["observation"], car_rollout(start, np.array([[10.0, -2.0]]), SPEC)[0])


@pytest.mark.parametrize("kwargs, error, message", [
    ({}, ValueError, "no scenario"),
    ({"scenario": "Nope"}, KeyError, "unknown scenario"),
    ({"scenario": "Narrow", "render_mode": "human"}, ValueError, "render_mode"),
    ({"scenario": "Narrow", "reward_type": "shaped"}, ValueError, "reward_type"),
    ({"scenario": "Narrow", "width": 0}, ValueError, "width"),
    ({"scenario": "Narrow", "terminate_on_collision": "no"}, TypeError, "terminate_on_collision"),
    ({"scenario": "Narrow", "car": "car"}, TypeError, "CarSpec"),
])
def test_bad_arguments(kwargs, error, message):
    with pytest.raises(error, match=message):
        DiTreeCarMazeEnv(**kwargs)


def test_bad_action_and_reset_options():
    env = gym.make("DiTreeCarMaze-Narrow").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(8))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([0.0, np.nan]))
    with pytest.raises(ValueError, match="options"):
        env.reset(options={"goal_cell": (1, 1)})


# ----- the checkers, as test_envs.py runs them on the Ant -----------------------------------------

def test_gymnasium_check_env_with_render_checks():
    from gymnasium.utils.env_checker import check_env

    env = gym.make("DiTreeCarMaze-Shapes2", width=64, height=64)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)  # render checks included: the only mode, rgb_array, needs no display
    # Expected remarks: x, y, psi are unbounded (as the Ant's velocities), and the action box is
    # DiTree's physical [-10, 10] x [-2, 2], not a normalised [-1, 1] one.
    other = [str(w.message) for w in caught
             if "infinity" not in str(w.message) and "symmetric and normalized" not in str(w.message)]
    assert not other, other


def test_stable_baselines3_check_env():
    from stable_baselines3.common.env_checker import check_env

    env = gym.make("DiTreeCarMaze-Shapes2")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, warn=True)
    # SB3's advisories: a [-1, 1] action box (the car keeps DiTree's physical bounds) and float32
    # actions (the car's are float64, so that a planner's float64 actions lie in the space exactly).
    other = [str(w.message) for w in caught if "symmetric and normalized" not in str(w.message)
             and "dtype float64, we recommend using np.float32" not in str(w.message)]
    assert not other, other


def test_gymnasium_render_checker():
    from gymnasium.utils.passive_env_checker import env_render_passive_checker

    env = gym.make("DiTreeCarMaze-Shapes2", render_mode="rgb_array", width=64, height=48)
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env_render_passive_checker(env.unwrapped)
    assert env.render().shape == (48, 64, 3)


# ----- the planning wrapper ------------------------------------------------------------------------

def test_planning_wrapper_saves_restores_and_propagates_exactly():
    env = CarPlanningWrapper(gym.make("DiTreeCarMaze-Shapes2"))
    assert isinstance(env, PlanningWrapper)
    with pytest.raises(TypeError, match="DiTreeAntMazeEnv"):
        PlanningWrapper(gym.make("DiTreeCarMaze-Shapes2"))  # the Ant's wrapper refuses the car
    with pytest.raises(TypeError, match="DiTreeCarMazeEnv"):
        CarPlanningWrapper(gym.make("DiTreeAntMaze-Shapes2"))
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    acts = rng.uniform([-10, -2], [10, 2], size=(2, 30, 2))
    acts[:, :, 0] = np.abs(acts[:, :, 0]) * 0.2  # slow: stay clear of the walls for 30 steps
    for a in acts[0, :10]:
        env.step(a)
    saved = env.get_state()
    assert saved.shape == (6,) and env.unwrapped.layout == CAR_LAYOUT
    first = [env.step(a)[0]["observation"] for a in acts[1]]
    env.set_state(saved)
    again = [env.step(a)[0]["observation"] for a in acts[1]]
    assert np.array_equal(first, again)
    np.testing.assert_array_equal(env.qpos(saved), saved[:3])
    np.testing.assert_array_equal(env.qvel(saved), saved[3:4])
    robot = env.robot
    prop = env.propagate(saved, acts[1])
    assert prop.snapshots.tobytes() == np.array(first)[: len(prop)].tobytes()
    starts = np.stack([saved, robot.start_state()])
    batch = env.propagate_batch(starts, acts)
    for b, (s, a) in zip(batch, zip(starts, acts)):
        ref = robot.propagate(s, a)
        assert b.status == ref.status and b.snapshots.tobytes() == ref.snapshots.tobytes()
    np.testing.assert_array_equal(env.goal_xy, env.scenario.goal_xy)
    assert env.local_map_of(saved).shape == (20, 20) and env.local_map_of(starts).shape == (2, 20, 20)
    assert env.geodesic_lower_bound == env.scenario.geodesic_lower_bound(robot.collision_radius)
    assert env.bounds.shape == (2, 2)


# ----- rendering -----------------------------------------------------------------------------------

def test_top_view_frames_and_a_video_with_the_ants_video_writer(tmp_path, narrow_plan):
    from ditree_gym.render import plot_trajectories, render_snapshots, write_video

    env = gym.make("DiTreeCarMaze-Narrow", render_mode="rgb_array", width=320, height=192)
    env.reset(seed=0)
    first = env.render()
    assert first.shape == (192, 320, 3) and first.dtype == np.uint8 and first.std() > 5
    shown = narrow_plan.snapshots[::60]
    frames = render_snapshots(env, shown)  # the Ant's frame helper: get/set_snapshot and render
    assert len(frames) == len(shown) and all(f.shape == (192, 320, 3) for f in frames)
    assert not np.array_equal(frames[0], frames[-1])
    np.testing.assert_array_equal(env.unwrapped.state, env.unwrapped.robot.start_state())  # restored
    # the trail grows: the last frame has more trail pixels than the first
    trail = np.array(env.unwrapped._renderer.TRAIL, dtype=np.uint8)
    counts = [int((f == trail).all(axis=-1).sum()) for f in frames]
    assert counts[-1] > counts[0]
    # the car's outline (orange) is drawn where the car is
    body = np.array(env.unwrapped._renderer.BODY, dtype=np.uint8)
    assert all((f == body).all(axis=-1).any() for f in frames)
    path = write_video(tmp_path / "car.mp4", frames, fps=env.unwrapped.metadata["render_fps"], progress=False)
    assert path.exists() and path.stat().st_size > 1000
    gif = write_video(tmp_path / "car.gif", frames[:3], fps=10, progress=False)
    assert gif.stat().st_size > 100
    # the Ant's figures draw the car's maze with its goal radius (render.py's success_radius seam)
    import matplotlib.pyplot as plt

    fig = plot_trajectories(env.unwrapped.scenario, {"tracker": narrow_plan.xy}, highlight="tracker",
                            path=tmp_path / "car.png", success_radius=SPEC.success_radius)
    goal = [p for p in fig.axes[0].patches if getattr(p, "radius", None) is not None]
    assert [p.radius for p in goal] == [SPEC.success_radius]
    plt.close(fig)
    assert (tmp_path / "car.png").stat().st_size > 1000

import imageio.v3 as iio
import numpy as np
import pytest

from ditree_gym.envs.dynamics import smooth_random_actions
from ditree_gym.envs.planning import PlanningWrapper
from ditree_gym.envs.scenarios import get_scenario
from ditree_gym.render import plot_trajectories, render_snapshots, write_rollout_video, write_video


@pytest.fixture(scope="module")
def rollout():
    import gymnasium as gym

    env = PlanningWrapper(gym.make("DiTreeAntMaze-Narrow"))
    env.reset(seed=0)
    result = env.propagate(env.get_state(), smooth_random_actions(np.random.default_rng(0), 30))
    return result


@pytest.mark.parametrize("camera", ["top", "follow"])
def test_video_of_a_state_sequence(tmp_path, rollout, camera):
    path = write_rollout_video(tmp_path / f"{camera}.mp4", "Narrow", rollout.snapshots, camera=camera, width=128, height=96)
    frames = np.stack(list(iio.imiter(path)))
    assert frames.shape[0] == len(rollout) and frames.shape[1:3] == (96, 128)
    assert frames.std() > 5  # not a blank image
    assert not list(tmp_path.glob(".*"))  # no temporary file left behind


def test_video_of_an_action_sequence(tmp_path, rollout):
    from ditree_gym.render import write_actions_video

    path = write_actions_video(tmp_path / "actions.mp4", "Narrow", rollout.actions, width=64, height=64)
    assert len(list(iio.imiter(path))) == len(rollout) + 1


def test_top_camera_sees_the_whole_maze_and_follow_camera_moves(rollout):
    from ditree_gym.envs.ant_maze import DiTreeAntMazeEnv

    top = DiTreeAntMazeEnv("Narrow", render_mode="rgb_array", camera="top", width=96, height=96)
    top.reset(seed=0)
    first, last = render_snapshots(top, rollout.snapshots[[0, -1]])
    # From above the maze stays put; only the small ant moves.
    assert np.mean(np.abs(first.astype(int) - last.astype(int)) > 30) < 0.05
    follow = DiTreeAntMazeEnv("Narrow", render_mode="rgb_array", camera="follow", width=96, height=96)
    follow.reset(seed=0)
    moved = rollout.snapshots.copy()[[0, 0]]
    moved[1, 1] += 4.0  # the ant one cell further east: the tracking view shifts
    a, b = render_snapshots(follow, moved)
    assert np.mean(np.abs(a.astype(int) - b.astype(int)) > 30) > 0.05


def test_rendering_needs_rgb_array():
    from ditree_gym.envs.ant_maze import DiTreeAntMazeEnv

    env = DiTreeAntMazeEnv("Narrow")
    with pytest.raises(ValueError, match="rgb_array"):
        render_snapshots(env, np.zeros((1, env.layout.size)))
    with pytest.raises(ValueError, match="no frames"):
        write_video("/tmp/never.mp4", [])


def test_figure_of_trajectories(tmp_path, rollout):
    scenario = get_scenario("Narrow")
    fig = plot_trajectories(scenario, {"a": rollout.xy, "geodesic": scenario.geodesic_path()}, highlight="geodesic",
                            path=tmp_path / "fig.png")
    image = iio.imread(tmp_path / "fig.png")
    assert image.ndim == 3 and image.shape[0] > 200
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert labels == ["start", "goal", "a", "geodesic"]
    with pytest.raises(KeyError, match="highlight"):
        plot_trajectories(scenario, {"a": rollout.xy}, highlight="b")
    with pytest.raises(ValueError, match=r"\(T, 2\)"):
        plot_trajectories(scenario, [np.zeros((4, 3))])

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


# ----- videos: the ant, its trail, H-Graph and comparison videos, the command -----------------------

def _orange(img):
    """Pixels of the ant's colour (and its marker's): vivid orange, nothing else in a frame has it."""
    r, g, b = (img[..., k].astype(int) for k in range(3))
    return (r > 190) & (g > 50) & (g < 170) & (b < 90)


def _blue(img):
    r, g, b = (img[..., k].astype(int) for k in range(3))
    return (b > 170) & (r < 90) & (g < 130)


def _near(mask, col_row, radius):
    rows, cols = np.ogrid[: mask.shape[0], : mask.shape[1]]
    return mask & ((cols - col_row[0]) ** 2 + (rows - col_row[1]) ** 2 <= radius**2)


def _dense(waypoints, step=0.25):
    """Points every ``step`` units along a polyline."""
    seg = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    s = np.concatenate([[0], np.cumsum(seg)])
    t = np.arange(0, s[-1], step)
    return np.stack([np.interp(t, s, waypoints[:, 0]), np.interp(t, s, waypoints[:, 1])], axis=1)


def test_the_ant_and_its_trail_are_visible():
    """At a known torso position the ant (orange, with its marker disk in the whole-maze view)
    covers a set area around the projected position in both views, MuJoCo's segmentation render
    finds the ant's own geoms there in the follow view, and the trail walked so far is drawn (and
    nothing of the path ahead)."""
    import mujoco

    from ditree_gym.envs.dynamics import AntDynamics
    from ditree_gym.render import TrajectoryRenderer

    scenario = get_scenario("Narrow")
    path = _dense(scenario.geodesic_path())
    k = len(path) // 2
    torso = path[k]
    snapshot = AntDynamics().initial_snapshot(torso)
    with TrajectoryRenderer(scenario, height=240) as r:
        frame = r.frame(snapshot, path[: k + 1], "visibility")
        assert frame.shape[:2] == r.frame_shape
        ant = _orange(frame)
        # Whole-maze view: at least the marker's disk (radius >= 10 px) of orange around the torso.
        at = r.project(np.r_[torso, 0.0])
        near = _near(ant, at, r.marker_radius() * r.maze.px_per_unit + 3).sum()
        assert near >= 0.6 * np.pi * 10**2, near
        # ... and the orange is the ant's: at the start or the goal (other colours' anti-aliased
        # edges aside) next to none.
        for elsewhere in (scenario.start_xy, scenario.goal_xy):
            assert _near(ant, r.project(np.r_[elsewhere, 0.0]), 12).sum() < 10
        # Follow view: centred on the ant, which covers a set area there.
        f_at = r.project(np.r_[torso, 0.0], "follow")
        assert abs(f_at[0] - (r.maze.width + r.gap + r.follow.width / 2)) < 1
        assert _near(ant, f_at, 1.5 * r.follow.px_per_unit).sum() >= 150
        # Segmentation: the ant's own geoms (not our marker) are what the follow view sees there.
        rend = r.follow.renderer
        rend.enable_segmentation_rendering()
        try:
            r.follow.update(r._env.data)
            seg = rend.render()
        finally:
            rend.disable_segmentation_rendering()
        model = r._env.model
        geom = seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM
        ids = np.where(geom, seg[..., 0], 0)
        is_ant = geom & (np.asarray(model.body_rootid)[np.asarray(model.geom_bodyid)[ids]] != 0)
        centre = r.follow.project(np.r_[torso, 0.0])
        assert _near(is_ant, centre, 1.5 * r.follow.px_per_unit).sum() >= 150
        # Trail: blue under (nearly) every point walked, none along the path still ahead.
        blue = _blue(frame)
        walked = path[: k - 8 : 3]  # the last few points lie under the ant's marker
        hits = [_near(blue, r.project(np.r_[p, 0.0]), 2.5).any() for p in walked]
        assert np.mean(hits) > 0.9, np.mean(hits)
        ahead = path[k + 12 :: 3]
        assert not any(_near(blue, r.project(np.r_[p, 0.0]), 1.5).any() for p in ahead)


def test_plan_video_mp4_and_gif(tmp_path, rollout):
    from ditree_gym.render import _frame_indices, write_plan_video

    mp4 = write_plan_video(tmp_path / "plan.mp4", "Narrow", rollout.snapshots, agent="test", every=7, height=96)
    frames = np.stack(list(iio.imiter(mp4)))
    assert len(frames) == len(_frame_indices(len(rollout.snapshots), 7)) == 6  # 31 states: 0, 7, ..., 28, 30
    assert frames.shape[1] % 8 == 0 and frames.shape[2] % 8 == 0
    gif = write_plan_video(tmp_path / "plan.gif", "Narrow", rollout.snapshots, every=10, height=96, follow=False)
    assert iio.imread(gif, index=None).shape[0] == 4
    assert not list(tmp_path.glob(".*"))


@pytest.fixture(scope="module")
def walk():
    """31 states of the ant standing at points 0.25 units apart along Narrow's first corridor (east)."""
    from ditree_gym.envs.dynamics import AntDynamics, snapshot_xy

    start = get_scenario("Narrow").start_xy
    dyn = AntDynamics()
    snaps = np.stack([dyn.initial_snapshot(start + [0.25 * i, 0.0]) for i in range(31)])
    return snaps, snapshot_xy(snaps), np.zeros((30, 8))


def test_hybrid_video_marks_bridges_when_passed(walk):
    from ditree_gym.hybrid.result import HybridResult
    from ditree_gym.render import BRIDGE_PASSED_RGBA, TrajectoryRenderer, bridge_steps, hybrid_frames

    snaps, xy, actions = walk
    route = [{"candidate": 0, "start": 0, "stop": 12, "steps": 12}, {"candidate": 1, "start": 9, "stop": 30, "steps": 18}]
    result = HybridResult(actions=actions, snapshots=snaps, length=7.5, status="goal",
                          fallback=False, fallback_reason="", source="hgraph", route=route, labels=["a", "b"])
    assert bridge_steps(route) == [12]
    frames = list(hybrid_frames("Narrow", result, {"a": xy + [0, 0.5], "b": xy - [0, 0.5]}, every=6,
                                height=200, follow=False))
    with TrajectoryRenderer("Narrow", height=200, follow=False) as r:
        at = r.project(np.r_[xy[12], 0.0])
    red = [(f[..., 0] > 200) & (f[..., 1] < 60) & (f[..., 2] < 60) for f in frames]
    before, after = _near(red[0], at, 4).sum(), _near(red[-1], at, 4).sum()  # states 0 and 30
    assert before < after and after >= 20, (before, after)
    assert BRIDGE_PASSED_RGBA[3] == 1.0


def test_comparison_video_is_a_synchronised_grid(tmp_path, rollout):
    from ditree_gym.render import write_comparison_video

    short = rollout.snapshots[:11]
    path = write_comparison_video(tmp_path / "cmp.mp4", "Narrow", {"long": rollout.snapshots, "short": short},
                                  every=10, height=96)
    frames = np.stack(list(iio.imiter(path)))
    assert len(frames) == 4  # states 0, 10, 20, 30 of the longer one; the shorter stays at its end
    assert frames.shape[2] > 1.8 * frames.shape[1] - 60  # two panels side by side
    with pytest.raises(ValueError, match="nothing to compare"):
        write_comparison_video(tmp_path / "none.mp4", "Narrow", {})


def _saved_plan(stem, walk, seed):
    """A failed run saved in full: ``walk``'s zero torques replayed in Narrow (a saved file's states must be its
    actions' replay, which every load checks), as many states as ``walk``."""
    from ditree_gym.planners.results import PlanResult
    from ditree_gym.robots import robot_spec

    scenario = get_scenario("Narrow")
    rep = robot_spec(None).build(scenario).replay(walk[2])
    res = PlanResult(success=False, status="iterations", snapshots=rep.snapshots, actions=walk[2], length=rep.length,
                     wall_time=0.1, time_to_solution=None, iterations=1, tree_size=1, time_breakdown={},
                     params={"scenario": "Narrow", "agent": "test", "seed": seed, "dgb": 0.5, "rs": 1,
                             "problem": scenario.identity()})
    res.save(stem)
    return res


def test_video_command_from_saved_results(tmp_path, walk, capsys):
    import json

    from ditree_gym.cli import main

    for seed in (1, 2):
        _saved_plan(tmp_path / "runs" / f"seed{seed}", walk, seed)
    assert main(["video", str(tmp_path / "runs" / "seed1.json"), "--out", str(tmp_path / "one.gif"), "--every", "10",
                 "--height", "96"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["frames"] == 4 and report["frames_per_s"] > 0
    assert iio.imread(tmp_path / "one.gif", index=None).shape[0] == 4
    # --compare of failed results needs --all; then one grid of both.
    assert main(["video", "--compare", str(tmp_path / "runs"), "--every", "15", "--height", "96"]) == 2
    assert "--all" in capsys.readouterr().err
    assert main(["video", "--compare", str(tmp_path / "runs"), "--all", "--every", "15", "--height", "96"]) == 0
    assert json.loads(capsys.readouterr().out)["frames"] == 3
    assert len(list(iio.imiter(tmp_path / "runs" / "compare.mp4"))) == 3
    assert main(["video", str(tmp_path / "nothing")]) == 2
    assert "no saved result" in capsys.readouterr().err


def test_hybrid_artifacts_write_the_hgraph_video(tmp_path, walk):
    from types import SimpleNamespace

    from ditree_gym.hybrid.plots import write_hybrid_artifacts
    from ditree_gym.hybrid.result import HybridResult

    snaps, xy, actions = walk
    route = [{"candidate": 0, "label": "a", "start": 0, "stop": 12, "steps": 12},
             {"candidate": 1, "label": "b", "start": 9, "stop": 30, "steps": 18}]
    result = HybridResult(actions=actions, snapshots=snaps, length=7.5, status="goal", fallback=False,
                          fallback_reason="", source="hgraph", route=route, labels=["a", "b"], n_candidates=2,
                          n_successful=2, best_individual=8.0)
    pool = [SimpleNamespace(label="a", xy=xy + [0, 0.3], success=True),
            SimpleNamespace(label="b", xy=xy - [0, 0.3], success=True)]
    written = write_hybrid_artifacts(get_scenario("Narrow"), result, pool, tmp_path, name="hg", video_every=10)
    mp4 = tmp_path / "Narrow" / "hg.mp4"
    assert mp4 in written and len(list(iio.imiter(mp4))) == 4

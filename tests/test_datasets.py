import json

import numpy as np
import pytest

from ditree_gym.datasets.mazegen import STYLES, generate_maze, is_test_map, sample_maze_spec, benchmark_maps
from ditree_gym.datasets.navigator import MazeNavigator
from ditree_gym.envs.maze import MazeMap


def _components(walls):
    m = MazeMap.parse(walls)
    free = [tuple(c) for c in m.free_cells()]
    return all(m.shortest_cell_path(free[0], c) is not None for c in free[1:])


def test_generated_mazes_are_closed_connected_and_never_a_test_map():
    rng = np.random.default_rng(0)
    styles = set()
    for _ in range(40):
        spec = sample_maze_spec(rng)
        styles.add(spec["style"])
        walls = generate_maze(rng, **spec)
        assert walls.shape == (spec["rows"], spec["cols"]) and set(np.unique(walls)) <= {0, 1}
        assert walls[0].all() and walls[-1].all() and walls[:, 0].all() and walls[:, -1].all()
        assert 0.2 < 1 - walls.mean() < 0.95  # neither solid nor empty
        assert _components(walls)
        assert not is_test_map(walls)
    assert styles == set(STYLES)


def test_the_test_maps_are_recognised_in_any_orientation():
    maps = benchmark_maps()
    assert len(maps) == 7
    assert all(is_test_map(m) for m in maps)
    assert is_test_map(maps[0][::-1]) and is_test_map(maps[1].T)
    changed = maps[2].copy()
    r, c = np.argwhere(~changed)[0]
    changed[r, c] = True
    assert not is_test_map(changed)


def test_generation_is_seeded_and_checks_arguments():
    a = generate_maze(np.random.default_rng(5), 15, 15)
    b = generate_maze(np.random.default_rng(5), 15, 15)
    assert np.array_equal(a, b)
    with pytest.raises(ValueError, match="style"):
        generate_maze(np.random.default_rng(0), 9, 9, style="caves")
    with pytest.raises(ValueError, match="at least 5"):
        generate_maze(np.random.default_rng(0), 4, 9)
    with pytest.raises(ValueError, match="loop_fraction"):
        generate_maze(np.random.default_rng(0), 9, 9, loop_fraction=2.0)


class _Towards:
    """A stand-in policy that records the targets it is given."""

    def __init__(self):
        self.targets = []

    def act(self, qpos, qvel, target):
        self.targets.append(np.array(target))
        return np.zeros(8)


def test_string_pulling_and_pure_pursuit():
    hall = np.ones((7, 9), dtype=int)
    hall[1:-1, 1:-1] = 0
    maze = MazeMap.parse(hall)
    nav = MazeNavigator(maze, _Towards(), np.random.default_rng(0))
    start = maze.cell_to_xy((1, 1))
    route = nav.plan(start, (5, 7))
    # An open hall is crossed in a straight line, not along the staircase of cell centres.
    assert len(route) == 2 and np.allclose(route[0], start) and np.allclose(route[-1], maze.cell_to_xy((5, 7)))
    qpos = np.zeros(15)
    qpos[:2] = start + [0.0, -0.5]  # off the line: the carrot lies on the line, 0.8 units ahead
    nav.act(qpos, np.zeros(14), noise=False)
    target = nav.target
    direction = (route[1] - route[0]) / np.linalg.norm(route[1] - route[0])
    offset = target - route[0]
    assert abs(offset[0] * direction[1] - offset[1] * direction[0]) < 1e-9
    foot = route[0] + np.dot(qpos[:2] - route[0], direction) * direction
    assert np.linalg.norm(target - foot) == pytest.approx(nav.config.carrot_distance)
    corridor = MazeMap.parse([[1, 1, 1, 1, 1], [1, 0, 0, 0, 1], [1, 1, 1, 0, 1], [1, 0, 0, 0, 1], [1, 1, 1, 1, 1]])
    bend = MazeNavigator(corridor, _Towards(), np.random.default_rng(1)).plan(corridor.cell_to_xy((1, 1)), (3, 1))
    # Around walls the route keeps its corners (a shortcut would cross the wall).
    assert len(bend) >= 4
    with pytest.raises(ValueError, match="cannot be reached"):
        MazeNavigator(corridor, _Towards(), np.random.default_rng(1)).plan(corridor.cell_to_xy((1, 1)), (0, 0))


def test_detours_never_aim_at_a_walled_off_pocket():
    import dataclasses

    from ditree_gym.datasets.navigator import NavigatorConfig

    # Row 1 is the corridor; cell (3, 2) is free but sealed off, two cells from the route.
    pocket = MazeMap.parse([[1] * 6, [1, 0, 0, 0, 0, 1], [1, 1, 1, 1, 1, 1], [1, 1, 0, 1, 1, 1], [1] * 6])
    always = dataclasses.replace(NavigatorConfig(), detour_prob=1.0)
    for seed in range(20):
        route = MazeNavigator(pocket, _Towards(), np.random.default_rng(seed), always).plan(pocket.cell_to_xy((1, 1)), (1, 4))
        assert np.all(pocket.xy_to_cell(route)[:, 0] == 1)  # every waypoint stays in the corridor


def test_a_stalled_ant_gets_a_kick_of_noise():
    hall = np.ones((5, 7), dtype=int)
    hall[1:-1, 1:-1] = 0
    maze = MazeMap.parse(hall)
    nav = MazeNavigator(maze, _Towards(), np.random.default_rng(0))
    nav.plan(maze.cell_to_xy((1, 1)), (3, 5))
    qpos = np.zeros(15)
    qpos[:2] = maze.cell_to_xy((1, 1))
    actions = [nav.act(qpos, np.zeros(14), noise=False) for _ in range(nav.config.stall_steps + 5)]
    # The stand-in policy answers zeros; without a stall the navigator adds nothing ...
    assert all(not a.any() for a in actions[: nav.config.stall_steps])
    # ... and once the ant has not moved for stall_steps steps, the action noise is switched on.
    assert all(a.any() for a in actions[nav.config.stall_steps + 1:])


def test_short_navigation_in_an_easy_maze_reaches_its_goal():
    from ditree_gym.datasets.episodes import navigate
    from ditree_gym.expert import ExpertPolicy

    corridor = MazeMap.parse([[1] * 7, [1, 0, 0, 0, 0, 0, 1], [1, 1, 1, 1, 1, 0, 1], [1, 0, 0, 0, 0, 0, 1], [1] * 7])
    ep = navigate(corridor, (1, 1), (3, 1), ExpertPolicy.load(), np.random.default_rng(0), max_steps=800, noise=False,
                  random_yaw=False)
    assert ep.status == "goal" and ep.goals_reached == 1
    assert np.linalg.norm(ep.xy[-1] - corridor.cell_to_xy((3, 1))) <= 1.8
    assert ep.qpos.shape == (len(ep) + 1, 15) and ep.actions.shape == (len(ep), 8) and ep.invalid.shape == (len(ep),)


def test_recorded_sample_has_the_schema_and_resumes(tmp_path, monkeypatch):
    import minari

    from ditree_gym.datasets import record

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    args = ["--transitions", "150", "--episode-steps", "60", "--episodes-per-chunk", "2", "--workers", "1",
            "--out", str(tmp_path / "run"), "--dataset-id", "ditree/sample-v0", "--card", str(tmp_path / "card.md")]
    assert record.main(args) == 0
    chunks = sorted((tmp_path / "run" / "chunks").glob("chunk_*.npz"))
    assert len(chunks) >= 2
    stamps = [c.stat().st_mtime_ns for c in chunks]
    first = np.load(chunks[0])["qpos"]
    assert record.main(args) == 0  # a rerun resumes: nothing is recorded again
    assert [c.stat().st_mtime_ns for c in chunks] == stamps
    # Chunk 0 depends on (seed, 0) only: recording it again gives the same data.
    again = record.record_chunk(0, 0, str(tmp_path / "again"), 60, 2)
    assert np.array_equal(np.load(again)["qpos"], first)

    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    dataset = minari.load_dataset("ditree/sample-v0")
    assert dataset.total_steps == summary["transitions"] >= 150
    assert dataset.total_episodes == summary["episodes"] == 2 * len(chunks)
    ep = next(iter(dataset.iterate_episodes()))
    T = len(ep.actions)
    assert ep.actions.shape == (T, 8) and ep.rewards.shape == (T,)
    assert ep.observations["observation"].shape == (T + 1, 27)
    assert ep.observations["achieved_goal"].shape == ep.observations["desired_goal"].shape == (T + 1, 2)
    assert ep.infos["qpos"].shape == (T + 1, 15) and ep.infos["qvel"].shape == (T + 1, 14)
    assert ep.infos["waypoint"].shape == (T + 1, 2) and ep.infos["invalid"].shape == (T + 1,)
    assert np.array_equal(ep.observations["achieved_goal"], ep.infos["qpos"][:, :2])
    assert np.array_equal(ep.observations["observation"][:, :13], ep.infos["qpos"][:, 2:])
    mazes = np.load(tmp_path / "minari" / "ditree" / "sample-v0" / "mazes.npz")
    walls = mazes[f"maze_{int(ep.infos['maze_id'][0])}"]
    assert not is_test_map(walls) and walls[0].all()
    # Every recorded state lies in a free cell of its maze.
    cells = MazeMap.parse(walls).xy_to_cell(ep.infos["qpos"][:, :2])
    assert not walls[cells[:, 0], cells[:, 1]].any()
    card = (tmp_path / "card.md").read_text()
    assert f"| transitions | {summary['transitions']:,} |" in card and "python -m ditree_gym.datasets.record" in card

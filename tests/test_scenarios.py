import numpy as np
import pytest

from conftest import SCENARIO_NAMES
from ditree_gym.envs.maze import MazeError
from ditree_gym.envs.scenarios import get_scenario, load_scenarios, make_scenario


def test_the_fifteen_benchmark_scenarios_load_in_table_order():
    table = load_scenarios()
    assert list(table) == SCENARIO_NAMES
    for s in table.values():
        assert not s.maze.walls[s.start_cell] and not s.maze.walls[s.goal_cell]
        assert s.maze.walls[0].all() and s.maze.walls[-1].all()


def test_scenario_cells_match_the_shared_table():
    s = get_scenario("Shapes2")
    assert s.start_cell == (15, 10) and s.goal_cell == (10, 18) and s.maze.name == "shapes"
    assert s.maze.shape == (21, 24)
    assert np.allclose(s.start_xy, [-6.0, -20.0]) and np.allclose(s.goal_xy, [26.0, 0.0])
    assert get_scenario("DiTreeAntMaze-Shapes2") is s


def test_unknown_scenario_names_the_known_ones():
    with pytest.raises(KeyError, match="unknown scenario 'shapes2'; did you mean 'Shapes2'"):
        get_scenario("shapes2")
    with pytest.raises(TypeError):
        get_scenario(3)


@pytest.mark.parametrize(
    "start, goal, message",
    [
        ((0, 0), (1, 1), "start_cell \\(0, 0\\) is a wall"),
        ((1, 1), (2, 1), "goal_cell \\(2, 1\\) is a wall"),
        ((9, 1), (1, 1), "outside the 5 x 5 map"),
        ((1, -1), (1, 1), "outside"),
        ((1, 1), (1, 1), "same cell"),
        ((1.5, 1), (1, 3), "integers"),
        ("ab", (1, 3), "pair of integers"),
        ((1, 1, 1), (1, 3), "pair of integers"),
    ],
)
def test_bad_start_or_goal_is_rejected(small_map, start, goal, message):
    with pytest.raises(MazeError, match=message):
        make_scenario(small_map, start, goal)


def test_unreachable_goal_is_rejected(small_map):
    small_map[2][3] = 1
    with pytest.raises(MazeError, match="cannot be reached"):
        make_scenario(small_map, (1, 1), (3, 1))


def test_custom_scenario(small_map):
    s = make_scenario(small_map, (1, 1), (3, 1), name="L")
    assert s.name == "L" and s.start_cell == (1, 1)
    assert s.straight_line_distance == pytest.approx(8.0)

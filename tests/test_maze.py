import math

import numpy as np
import pytest

from ditree_gym.envs.maze import MazeError, MazeMap
from ditree_gym.params import LOCAL_MAP_SIZE


def test_parse_list_array_and_csv_agree(small_map, tmp_path):
    csv_path = tmp_path / "m.csv"
    csv_path.write_text("\n".join(",".join(str(v) for v in row) for row in small_map) + "\n")
    a = MazeMap.parse(small_map)
    b = MazeMap.parse(np.array(small_map))
    c = MazeMap.parse(csv_path)
    assert a.shape == (5, 5)
    assert np.array_equal(a.walls, b.walls) and np.array_equal(a.walls, c.walls)
    assert c.name == "m"
    assert a.walls[0, 0] and not a.walls[1, 1]


@pytest.mark.parametrize(
    "bad, message",
    [
        ([[1, 1, 1], [1, 0], [1, 1, 1]], "ragged"),
        ([[1, 1, 1], [1, 2, 1], [1, 1, 1]], "only 0"),
        ([[1, 1, 1], [1, "x", 1], [1, 1, 1]], "only 0"),
        ([[1, 1, 1], [1, 0.5, 1], [1, 1, 1]], "only 0"),
        ([[1, 1, 1], [0, 0, 1], [1, 1, 1]], "not closed"),
        ([[1, 1, 1, 1], [1, 0, 0, 1], [1, 1, 0, 1]], "not closed"),
        ([[1, 1, 1], [1, 1, 1], [1, 1, 1]], "no free cell"),
        ([], "empty"),
        ([[1, 1], [1, 1]], "cannot hold"),
        (np.zeros((2, 3, 3)), "2-D"),
        (42, "list of rows"),
    ],
)
def test_bad_maps_are_rejected_with_the_reason(bad, message):
    with pytest.raises(MazeError, match=message):
        MazeMap.parse(bad)


def test_missing_csv_is_named(tmp_path):
    with pytest.raises(MazeError, match="does not exist"):
        MazeMap.parse(tmp_path / "nope.csv")


def test_bad_scale():
    with pytest.raises(MazeError, match="scale"):
        MazeMap.parse([[1, 1, 1], [1, 0, 1], [1, 1, 1]], scale=-1)


def test_cell_xy_convention_matches_gymnasium_robotics(small_map):
    from gymnasium_robotics.envs.maze.maze_v4 import Maze

    ours = MazeMap.parse(small_map)
    theirs = Maze(small_map, 4.0, 0.5)
    for r, c in [(1, 1), (1, 3), (3, 1), (2, 3)]:
        assert np.allclose(ours.cell_to_xy((r, c)), theirs.cell_rowcol_to_xy(np.array([r, c])))
        assert tuple(ours.xy_to_cell(ours.cell_to_xy((r, c)))) == (r, c)
    cells = np.array([[1, 1], [3, 3], [2, 3]])
    assert np.array_equal(ours.xy_to_cell(ours.cell_to_xy(cells)), cells)


def test_bounds_are_inside_the_border(small_map):
    m = MazeMap.parse(small_map)
    assert np.allclose(m.bounds, [[-6, -6], [6, 6]])
    assert m.extent == (-10, 10, -10, 10)


def test_disk_clearance_is_exact_distance_to_walls(small_map):
    m = MazeMap.parse(small_map)
    centre = m.cell_to_xy((1, 1))  # walls on the left, top and bottom at distance 2
    assert math.isclose(float(m.disk_clearance(centre, 5.0)), 2.0)
    # Towards the bottom-right corner of cell (1, 2): the wall cell (2, 2) is below; (2, 1) too.
    p = m.cell_to_xy((1, 2)) + np.array([0.0, -1.5])
    assert math.isclose(float(m.disk_clearance(p, 5.0)), 0.5)
    # Near the convex corner of wall (2, 2) seen from cell (1, 3)/(2, 3): distance to the corner point.
    corner = np.array([m.cell_to_xy((2, 2))[0] + 2, m.cell_to_xy((2, 2))[1] + 2])
    q = corner + np.array([0.6, 0.8])
    assert math.isclose(float(m.disk_clearance(q, 5.0)), 1.0)
    assert m.disk_collides(q, 1.01) and not m.disk_collides(q, 0.99)
    # Inside a wall the clearance is 0; the result is capped at the radius asked for.
    assert float(m.disk_clearance(m.cell_to_xy((0, 0)), 1.2)) == 0.0
    assert float(m.disk_clearance(centre, 1.2)) == 1.2
    batch = m.disk_collides(np.stack([centre, q, m.cell_to_xy((0, 0))]), 1.2)
    assert batch.tolist() == [False, True, True]


def test_shortest_cell_path(small_map):
    m = MazeMap.parse(small_map)
    assert m.shortest_cell_path((1, 1), (3, 1)) == [(1, 1), (1, 2), (1, 3), (2, 3), (3, 3), (3, 2), (3, 1)]
    walled = [row[:] for row in small_map]
    walled[2][3] = 1
    assert MazeMap.parse(walled).shortest_cell_path((1, 1), (3, 1)) is None


def test_local_map_world_and_heading_frames(small_map):
    m = MazeMap.parse(small_map)
    xy = m.cell_to_xy((1, 1))
    world = m.local_map(xy)
    assert world.shape == (LOCAL_MAP_SIZE, LOCAL_MAP_SIZE) and world.dtype == np.float32
    half = LOCAL_MAP_SIZE // 2
    # Axis 0 is +x (east): free corridor continues east, a wall lies west (beyond 2 units).
    assert world[half:, half].sum() == 0 and world[:half, half][:4].all()
    # Axis 1 is +y (north): the border wall is 2 units north.
    assert world[half, -1] == 1 and world[half, half + 3] == 0 and world[half, half + 4] == 1
    # Facing north (yaw = 90 degrees), "forward" is +y, so the wall appears ahead at 2 units.
    north = m.local_map(xy, math.pi / 2)
    assert north[half + 3, half] == 0 and north[half + 4, half] == 1
    # and "left" is -x (west), where the wall is: the world map rotated by 90 degrees.
    assert np.array_equal(north, np.rot90(world, k=-1))
    batch = m.local_map(np.stack([xy, xy]), np.array([0.0, math.pi / 2]))
    assert np.array_equal(batch[0], world) and np.array_equal(batch[1], north)

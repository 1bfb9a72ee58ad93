"""Homotopy study tools in ditree_gym.metrics: obstacles, anchors, h-signatures, discrete Fréchet, spread.

Every maze here is drawn by hand so that the expected obstacles and classes can be read off the map.
"""

import numpy as np
import pytest
import similaritymeasures

from ditree_gym.envs.maze import MazeMap
from ditree_gym.metrics import (
    discrete_frechet,
    free_obstacles,
    frechet_spread,
    h_signature,
    homotopy_classes,
    obstacle_anchor,
    obstacle_anchors,
)

# One pillar at cell (2, 2) inside a ring corridor. With the default scale 4 the pillar's centre is
# the world origin, the start cell (2, 1) is at (-4, 0) and the goal cell (2, 3) at (4, 0), so the
# pillar's +x ray runs straight through the goal.
PILLAR = [
    [1, 1, 1, 1, 1],
    [1, 0, 0, 0, 1],
    [1, 0, 1, 0, 1],
    [1, 0, 0, 0, 1],
    [1, 1, 1, 1, 1],
]

# Two pillars, A at (2, 2) -> (-4, 0) and B at (2, 4) -> (4, 0); start (2, 1), goal (2, 5) -> (8, 0).
TWO_PILLARS = [
    [1, 1, 1, 1, 1, 1, 1],
    [1, 0, 0, 0, 0, 0, 1],
    [1, 0, 1, 0, 1, 0, 1],
    [1, 0, 0, 0, 0, 0, 1],
    [1, 1, 1, 1, 1, 1, 1],
]


def route(maze, cells, per_cell=20):
    """A dense (T, 2) path through the centres of ``cells``, ``per_cell`` points per step."""
    centres = maze.cell_to_xy(np.array(cells))
    pieces = [np.linspace(a, b, per_cell, endpoint=False) for a, b in zip(centres[:-1], centres[1:])]
    return np.concatenate(pieces + [centres[-1:]], axis=0)


def pillar_routes(maze):
    above = route(maze, [(2, 1), (1, 1), (1, 2), (1, 3), (2, 3)])
    below = route(maze, [(2, 1), (3, 1), (3, 2), (3, 3), (2, 3)])
    # Above to the goal, on around below back to the start, then above to the goal again: one
    # extra clockwise turn around the pillar.
    loop = route(maze, [(2, 1), (1, 1), (1, 2), (1, 3), (2, 3), (3, 3), (3, 2), (3, 1),
                        (2, 1), (1, 1), (1, 2), (1, 3), (2, 3)])
    return above, below, loop


# ----- obstacles and anchors -----------------------------------------------------------------
def test_single_pillar_is_one_obstacle_with_its_centre_as_anchor():
    maze = MazeMap.parse(PILLAR)
    obstacles = free_obstacles(maze.walls)
    assert len(obstacles) == 1
    assert obstacles[0].tolist() == [[2, 2]]
    assert np.allclose(obstacle_anchors(maze), [[0.0, 0.0]])


def test_wall_touching_border_is_not_an_obstacle():
    walls = MazeMap.parse([
        [1, 1, 1, 1, 1, 1, 1],
        [1, 0, 0, 1, 0, 0, 1],  # a spur (1, 3)-(2, 3) hanging from the top border
        [1, 0, 0, 1, 0, 0, 1],
        [1, 0, 0, 0, 0, 0, 1],
        [1, 0, 0, 0, 1, 0, 1],  # a free-standing pillar (4, 4)
        [1, 0, 1, 0, 0, 0, 1],  # a stub (5, 2) standing on the bottom border
        [1, 1, 1, 1, 1, 1, 1],
    ]).walls
    assert [o.tolist() for o in free_obstacles(walls)] == [[[4, 4]]]
    # Cut the spur off the border and its lower cell becomes an obstacle of its own.
    detached = walls.copy()
    detached[1, 3] = False
    assert [o.tolist() for o in free_obstacles(detached)] == [[[2, 3]], [[4, 4]]]


def test_diagonal_wall_cells_are_two_obstacles():
    walls = np.array(MazeMap.parse([
        [1, 1, 1, 1, 1, 1],
        [1, 0, 0, 0, 0, 1],
        [1, 0, 1, 0, 0, 1],
        [1, 0, 0, 1, 0, 1],
        [1, 0, 0, 0, 0, 1],
        [1, 1, 1, 1, 1, 1],
    ]).walls)
    obstacles = free_obstacles(walls)
    assert [o.tolist() for o in obstacles] == [[[2, 2]], [[3, 3]]]


def test_edge_connected_cells_form_one_obstacle_and_obstacles_come_by_first_cell():
    walls = MazeMap.parse([
        [1, 1, 1, 1, 1, 1, 1],
        [1, 0, 0, 0, 0, 0, 1],
        [1, 0, 1, 0, 1, 0, 1],
        [1, 0, 0, 0, 1, 0, 1],
        [1, 0, 1, 1, 1, 0, 1],
        [1, 0, 0, 0, 0, 0, 1],
        [1, 1, 1, 1, 1, 1, 1],
    ]).walls
    obstacles = free_obstacles(walls)
    # A lone cell and an L of five edge-connected cells, each listed row-major, the lone cell first
    # because its first cell (2, 2) comes before the L's (2, 4).
    assert [o.tolist() for o in obstacles] == [[[2, 2]], [[2, 4], [3, 4], [4, 2], [4, 3], [4, 4]]]
    assert all(o.dtype.kind == "i" and o.shape[1] == 2 for o in obstacles)


def test_map_whose_walls_all_touch_the_border_has_no_obstacle(small_map):
    maze = MazeMap.parse(small_map)
    assert free_obstacles(maze.walls) == []
    assert obstacle_anchors(maze).shape == (0, 2)


def test_anchor_of_a_u_shaped_obstacle_lies_inside_its_walls():
    maze = MazeMap.parse([
        [1, 1, 1, 1, 1, 1, 1],
        [1, 0, 0, 0, 0, 0, 1],
        [1, 0, 1, 0, 1, 0, 1],
        [1, 0, 1, 0, 1, 0, 1],
        [1, 0, 1, 1, 1, 0, 1],
        [1, 0, 0, 0, 0, 0, 1],
        [1, 1, 1, 1, 1, 1, 1],
    ])
    (cells,) = free_obstacles(maze.walls)
    # The centroid of the U falls in its free cavity, cell (3, 3): the anchor must not.
    assert maze.xy_to_cell(maze.cell_to_xy(cells.mean(axis=0))).tolist() == [3, 3]
    anchor = obstacle_anchor(cells, maze)
    cell = maze.xy_to_cell(anchor)
    assert maze.walls[cell[0], cell[1]]
    assert cell.tolist() in cells.tolist()
    assert np.allclose(anchor, maze.cell_to_xy(cell))  # a cell centre, not a point near an edge


# ----- h-signature ---------------------------------------------------------------------------
def test_the_two_ways_around_a_pillar_have_different_signatures():
    maze = MazeMap.parse(PILLAR)
    anchors, goal = obstacle_anchors(maze), maze.cell_to_xy((2, 3))
    above, below, _ = pillar_routes(maze)
    s_above, s_below = h_signature(above, anchors, goal), h_signature(below, anchors, goal)
    assert s_above != s_below
    # Above-then-back-below is one clockwise turn around the pillar.
    assert s_above[0] - s_below[0] == -1


def test_same_route_with_small_jitter_keeps_its_signature():
    maze = MazeMap.parse(PILLAR)
    anchors, goal = obstacle_anchors(maze), maze.cell_to_xy((2, 3))
    above, below, _ = pillar_routes(maze)
    rng = np.random.default_rng(3)
    for path in (above, below):
        reference = h_signature(path, anchors, goal)
        for _ in range(20):
            # 0.3-unit jitter: far below the 2-unit half-width of the pillar, but it makes the
            # dense path wiggle across the ray near the goal, several times per draw.
            jittered = path + rng.normal(scale=0.3, size=path.shape)
            assert h_signature(jittered, anchors, goal) == reference


def test_closing_to_the_goal_removes_the_dependence_on_where_the_path_ends():
    maze = MazeMap.parse(PILLAR)
    anchors, goal = obstacle_anchors(maze), maze.cell_to_xy((2, 3))
    above, _, _ = pillar_routes(maze)
    end_high = np.vstack([above[:-1], goal + [0.0, 0.05]])
    end_low = np.vstack([above[:-1], goal + [0.0, -0.05]])
    assert h_signature(end_high, anchors) != h_signature(end_low, anchors)
    assert h_signature(end_high, anchors, goal) == h_signature(end_low, anchors, goal)


def test_a_loop_around_the_pillar_changes_the_signature():
    maze = MazeMap.parse(PILLAR)
    anchors, goal = obstacle_anchors(maze), maze.cell_to_xy((2, 3))
    above, below, loop = pillar_routes(maze)
    s_loop = h_signature(loop, anchors, goal)
    assert s_loop != h_signature(above, anchors, goal)
    assert s_loop != h_signature(below, anchors, goal)
    assert s_loop[0] - h_signature(above, anchors, goal)[0] == -1  # one more clockwise turn


def test_sign_convention_counter_clockwise_is_positive():
    anchor = np.array([[0.5, -0.25]])
    ccw = np.array([[2.0, -2.0], [2.0, 2.0], [-2.0, 2.0], [-2.0, -2.0], [2.0, -2.0]]) + anchor
    assert h_signature(ccw, anchor) == (1,)
    assert h_signature(ccw[::-1], anchor) == (-1,)
    assert h_signature(np.vstack([ccw, ccw[1:]]), anchor) == (2,)
    # The same loop moved off the anchor winds around nothing.
    assert h_signature(ccw + [10.0, 0.0], anchor) == (0,)


@pytest.mark.parametrize(
    "path, expected",
    [
        ([[1, -1], [1, 0], [1, 1]], 1),           # passes through a vertex on the ray: once
        ([[1, 1], [1, 0]], -1),                   # ends on the ray from above: on-ray is below
        ([[1, -1], [1, 0]], 0),                   # ends on it from below: no crossing yet
        ([[1, 1], [1, 0], [1, -1]], -1),          # same, downward
        ([[1, -1], [1, 0], [2, -1]], 0),          # touches the ray from below and turns back
        ([[1, 1], [1, 0], [2, 1]], 0),            # touches it from above and turns back
        ([[1, -1], [1, 0], [3, 0], [3, 1]], 1),   # runs along the ray, then leaves upward
        ([[1, -1], [1, 0], [3, 0], [3, -1]], 0),  # runs along the ray, then back down
        ([[-1, -1], [-1, 1]], 0),                 # crosses the line left of the anchor
        ([[-1, -1], [3, 1]], 1),                  # a slanted segment meeting the line at x = 1
        ([[-3, -1], [1, 1]], 0),                  # a slanted segment meeting it at x = -1
    ],
)
def test_vertices_on_the_ray_follow_the_half_open_rule(path, expected):
    assert h_signature(np.array(path, dtype=float), np.zeros((1, 2))) == (expected,)


def test_signature_has_one_entry_per_pillar_and_tells_which_side_of_each():
    maze = MazeMap.parse(TWO_PILLARS)
    anchors, goal = obstacle_anchors(maze), maze.cell_to_xy((2, 5))
    assert np.allclose(anchors, [[-4.0, 0.0], [4.0, 0.0]])
    above = route(maze, [(2, 1), (1, 1), (1, 2), (1, 3), (1, 4), (1, 5), (2, 5)])
    below = route(maze, [(2, 1), (3, 1), (3, 2), (3, 3), (3, 4), (3, 5), (2, 5)])
    between = route(maze, [(2, 1), (1, 1), (1, 2), (1, 3), (2, 3), (3, 3), (3, 4), (3, 5), (2, 5)])
    s = {name: h_signature(p, anchors, goal) for name, p in
         (("above", above), ("below", below), ("between", between))}
    assert all(len(v) == 2 for v in s.values())
    # "between" passes over pillar A like "above" and under pillar B like "below".
    assert s["between"][0] == s["above"][0] != s["below"][0]
    assert s["between"][1] == s["below"][1] != s["above"][1]
    assert h_signature(above, np.zeros((0, 2)), goal) == ()


def test_homotopy_classes_group_equal_signatures_in_order_of_first_index():
    maze = MazeMap.parse(TWO_PILLARS)
    anchors, goal = obstacle_anchors(maze), maze.cell_to_xy((2, 5))
    above = route(maze, [(2, 1), (1, 1), (1, 2), (1, 3), (1, 4), (1, 5), (2, 5)])
    below = route(maze, [(2, 1), (3, 1), (3, 2), (3, 3), (3, 4), (3, 5), (2, 5)])
    between = route(maze, [(2, 1), (1, 1), (1, 2), (1, 3), (2, 3), (3, 3), (3, 4), (3, 5), (2, 5)])
    wobbly_above = above + np.random.default_rng(0).normal(scale=0.2, size=above.shape)
    paths = [below, above, between, wobbly_above, below[::2]]
    assert homotopy_classes(paths, anchors, goal) == [[0, 4], [1, 3], [2]]
    assert homotopy_classes(paths, np.zeros((0, 2)), goal) == [[0, 1, 2, 3, 4]]


def test_bad_shapes_are_rejected():
    with pytest.raises(ValueError, match="xy"):
        h_signature(np.zeros((5, 3)), np.zeros((1, 2)))
    with pytest.raises(ValueError, match="anchors"):
        h_signature(np.zeros((5, 2)), np.zeros(2))
    with pytest.raises(ValueError, match="non-empty"):
        discrete_frechet(np.zeros((0, 2)), np.zeros((3, 2)))


# ----- discrete Fréchet ----------------------------------------------------------------------
@pytest.mark.parametrize("n, m", [(1, 1), (1, 7), (7, 1), (2, 50), (50, 2), (37, 113), (113, 37), (80, 80)])
def test_discrete_frechet_matches_similaritymeasures_on_random_curves(n, m):
    rng = np.random.default_rng(1000 * n + m)
    p = np.cumsum(rng.normal(size=(n, 2)), axis=0)
    q = np.cumsum(rng.normal(size=(m, 2)), axis=0) + rng.normal(size=2)
    assert discrete_frechet(p, q) == pytest.approx(similaritymeasures.frechet_dist(p, q), rel=1e-12)


def test_discrete_frechet_is_symmetric_and_zero_only_for_identical_curves():
    rng = np.random.default_rng(7)
    p, q = rng.normal(size=(60, 2)), rng.normal(size=(45, 2))
    assert discrete_frechet(p, q) == discrete_frechet(q, p)
    assert discrete_frechet(p, p) == 0.0
    assert discrete_frechet(p, q) > 0.0


def test_discrete_frechet_is_order_aware_and_exact_on_hand_cases():
    # Same point set, walked the other way: the walkers must start at opposite ends.
    assert discrete_frechet([[0, 0], [1, 0]], [[1, 0], [0, 0]]) == pytest.approx(1.0)
    # One vertex against a curve: the farthest vertex of the curve.
    assert discrete_frechet([[0, 0]], [[3, 4], [0, 1], [-1, 0]]) == pytest.approx(5.0)
    # An excursion in the middle of one curve is paid in full.
    assert discrete_frechet([[0, 0], [1, 0], [2, 0]], [[0, 0], [1, 2], [2, 0]]) == pytest.approx(2.0)


def test_discrete_frechet_on_long_curves_of_different_lengths():
    # q is p lifted by h with every vertex repeated 1 to 3 times: coupling each copy with its source
    # costs exactly h, and the first pair alone already costs h, so the distance is h.
    rng = np.random.default_rng(11)
    p = np.cumsum(rng.normal(size=(1500, 2)), axis=0) * 0.1
    h = 0.37
    q = np.repeat(p + [0.0, h], rng.integers(1, 4, size=len(p)), axis=0)
    assert len(q) > 2 * len(p) - 200
    assert discrete_frechet(p, q) == pytest.approx(h, rel=1e-12)
    assert discrete_frechet(q, p) == pytest.approx(h, rel=1e-12)


# ----- spread --------------------------------------------------------------------------------
def test_frechet_spread_on_a_hand_computed_pool():
    # Horizontal lines sampled at the same x: the Fréchet distance between two is their offset.
    x = np.linspace(0.0, 10.0, 11)
    line = lambda y: np.stack([x, np.full_like(x, y)], axis=1)  # noqa: E731
    paths = [line(0.0), line(1.0), line(3.0), line(50.0), line(0.0) + [0.0, 7.0], line(7.5)]
    classes = [[0, 1, 2], [3], [4, 5]]
    # Class {0, 1, 2}: pairs 1, 3, 2 -> mean 2; class {4, 5}: 0.5; the singleton is left out.
    # Per class / best length 10, averaged over the two classes: (0.2 + 0.05) / 2.
    assert frechet_spread(paths, classes, best_length=10.0) == pytest.approx(0.125)


def test_frechet_spread_is_none_without_a_class_of_two():
    paths = [np.zeros((3, 2)), np.ones((4, 2))]
    assert frechet_spread(paths, [[0], [1]], best_length=5.0) is None
    assert frechet_spread(paths, [], best_length=5.0) is None
    with pytest.raises(ValueError, match="best_length"):
        frechet_spread(paths, [[0, 1]], best_length=0.0)

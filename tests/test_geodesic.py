"""Tests of the clearance-aware geodesic lower bound (ditree_gym.envs.geodesic)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from ditree_gym.envs.geodesic import geodesic_path, segment_clearance
from ditree_gym.params import COLLISION_RADIUS, GEODESIC_ARC_SAMPLES, MAZE_SCALE

MAZE_DIR = Path(__file__).resolve().parents[1] / "envs" / "mazes"
MAZE_FILES = sorted(MAZE_DIR.glob("*.csv"))
R = COLLISION_RADIUS
S = MAZE_SCALE
# Chords between arc samples sit this far from the corner; the returned path is clear by it.
R_EFF = R * math.cos(math.pi / (4 * GEODESIC_ARC_SAMPLES))


def grid(text: str) -> np.ndarray:
    """A wall grid from rows of 0/1 characters, row 0 on top."""
    return np.array([[ch == "1" for ch in line.split()] for line in text.strip().splitlines()])


def centre(walls: np.ndarray, cell) -> np.ndarray:
    """Centre of cell (row, col): (2,), maze units, world."""
    h, w = walls.shape
    return np.array([(cell[1] + 0.5) * S - w * S / 2, h * S / 2 - (cell[0] + 0.5) * S])


def vertex(walls: np.ndarray, row: int, col: int) -> np.ndarray:
    """Grid vertex at the top-left of cell (row, col): (2,), maze units, world."""
    h, w = walls.shape
    return np.array([col * S - w * S / 2, h * S / 2 - row * S])


def polyline_length(xy: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())


def load(path: Path) -> np.ndarray:
    return np.loadtxt(path, delimiter=",", dtype=int).astype(bool)


def cell_path_length(walls: np.ndarray, start, goal, radius: float = R) -> float:
    """Shortest 8-connected path through free cell centres whose every segment is clear by ``radius``.

    A feasible path for the disk, so an upper bound on its geodesic; inf when there is none.
    """
    free = np.argwhere(~walls)
    index = {tuple(c): k for k, c in enumerate(free)}
    i, j = [], []
    for k, (r, c) in enumerate(free):
        for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
            other = index.get((r + dr, c + dc))
            if other is not None:
                i.append(k)
                j.append(other)
    i, j = np.array(i), np.array(j)
    xy = np.array([centre(walls, c) for c in free])
    clear = segment_clearance(walls, xy[i], xy[j], S) >= radius
    i, j = i[clear], j[clear]
    graph = coo_matrix((np.linalg.norm(xy[i] - xy[j], axis=1), (i, j)), shape=(len(free),) * 2).tocsr()
    return float(dijkstra(graph, directed=False, indices=index[tuple(start)])[index[tuple(goal)]])


def test_straight_open_corridor_is_the_straight_distance():
    walls = grid("""
        1 1 1 1 1 1 1 1 1
        1 0 0 0 0 0 0 0 1
        1 1 1 1 1 1 1 1 1
    """)
    start, goal = centre(walls, (1, 1)), centre(walls, (1, 7))
    length, path = geodesic_path(walls, start, goal)
    assert length == pytest.approx(6 * S, abs=1e-12)
    np.testing.assert_allclose(path, [start, goal])


def _l_corridor_length(start, goal, corner, radius):
    """Two tangents and the arc between them, for a path wrapping ``corner`` counter-clockwise."""
    a, b = start - corner, goal - corner
    da, db = np.linalg.norm(a), np.linalg.norm(b)
    span = (math.atan2(b[1], b[0]) - math.atan2(a[1], a[0])) % (2 * math.pi)
    wrap = span - math.acos(radius / da) - math.acos(radius / db)
    assert wrap > 0
    return math.sqrt(da**2 - radius**2) + math.sqrt(db**2 - radius**2) + radius * wrap


def test_l_corridor_wraps_one_convex_corner_like_the_analytic_path():
    walls = grid("""
        1 1 1 1 1
        1 0 0 0 1
        1 0 1 1 1
        1 0 1 1 1
        1 1 1 1 1
    """)
    start, goal = centre(walls, (1, 3)), centre(walls, (3, 1))
    corner = vertex(walls, 2, 2)  # top-left corner of wall cell (2, 2), the only convex corner in play
    exact = _l_corridor_length(start, goal, corner, R)
    length, path = geodesic_path(walls, start, goal)
    # A lower bound, and no lower than the same path for the disk the chords allow.
    assert length <= exact + 1e-9
    assert length >= _l_corridor_length(start, goal, corner, R_EFF) - 1e-9
    assert exact - length <= math.pi / 2 * R * (1 - math.cos(math.pi / (4 * GEODESIC_ARC_SAMPLES)))
    # The path's bends lie on the corner's arc, and its polyline is the length reported.
    np.testing.assert_allclose(np.linalg.norm(path[1:-1] - corner, axis=1), R)
    assert polyline_length(path) == pytest.approx(length, rel=1e-12)
    # More samples converge on the analytic length.
    fine, _ = geodesic_path(walls, start, goal, arc_samples=512)
    assert fine == pytest.approx(exact, abs=1e-5)


@pytest.mark.parametrize("text, start, goal", [
    ("""
        1 1 1 1
        1 0 1 1
        1 1 0 1
        1 1 1 1
    """, (1, 1), (2, 2)),
    ("""
        1 1 1 1 1 1 1
        1 0 0 0 1 1 1
        1 0 0 0 1 1 1
        1 1 1 1 0 0 1
        1 1 1 1 0 0 1
        1 1 1 1 1 1 1
    """, (1, 1), (4, 5)),
])
def test_diagonal_pinch_blocks_the_disk(text, start, goal):
    walls = grid(text)
    length, path = geodesic_path(walls, centre(walls, start), centre(walls, goal))
    assert length == math.inf
    assert path.shape == (0, 2)


def test_start_or_goal_in_collision_raises():
    walls = grid("""
        1 1 1 1 1
        1 0 0 0 1
        1 1 1 1 1
    """)
    free = centre(walls, (1, 2))
    near_wall = centre(walls, (1, 1)) + np.array([0.0, S / 2 - (R - 0.1)])  # 1.1 units from the top wall
    with pytest.raises(ValueError, match="start"):
        geodesic_path(walls, near_wall, free)
    with pytest.raises(ValueError, match="goal"):
        geodesic_path(walls, free, centre(walls, (0, 2)))  # inside a wall cell
    with pytest.raises(ValueError, match="start"):
        geodesic_path(walls, np.array([100.0, 0.0]), free)  # outside the map


def test_segment_clearance_is_exact():
    walls = grid("""
        0 0 0 0 0
        0 0 0 0 0
        0 0 1 0 0
        0 0 0 0 0
        0 0 0 0 0
    """)
    # Wall cell (2, 2) spans x, y in [-2, 2]; the outside of the map starts at |x| or |y| = 10.
    p = np.array([[-5.0, 3.0], [-5.0, 0.0], [3.0, 4.0], [0.0, 9.5], [2.0, 2.0], [-3.0, 5.0]])
    q = np.array([[5.0, 3.0], [5.0, 0.0], [3.0, 4.0], [0.0, 9.5], [4.0, 4.0], [5.0, -3.0]])
    expected = [1.0, 0.0, math.hypot(1.0, 2.0), 0.5, 0.0, 0.0]
    np.testing.assert_allclose(segment_clearance(walls, p, q), expected, atol=1e-12)

    # Random segments against dense sampling: the exact minimum is never above the sampled one,
    # and sampling every 1e-3 of the way cannot overshoot it by more than that step.
    maze = load(MAZE_DIR / "random_large.csv")
    rng = np.random.default_rng(1)
    h, w = maze.shape
    lo, hi = np.array([-w * S / 2, -h * S / 2]), np.array([w * S / 2, h * S / 2])
    p, q = rng.uniform(lo, hi, (200, 2)), rng.uniform(lo, hi, (200, 2))
    q = p + (q - p) * rng.uniform(0, 0.3, (200, 1))  # short ones, so that many stay clear
    exact = segment_clearance(maze, p, q)
    t = np.linspace(0.0, 1.0, 1001)
    pts = (p[:, None, :] + t[None, :, None] * (q - p)[:, None, :]).reshape(-1, 2)
    sampled = segment_clearance(maze, pts, pts).reshape(200, -1).min(axis=1)
    steps = np.linalg.norm(q - p, axis=1) / 1000
    assert np.all(exact <= sampled + 1e-12)
    assert np.all(sampled - exact <= steps / 2 + 1e-12)
    assert (exact > 0).sum() > 50 and (exact == 0).sum() > 20


def _pairs(walls: np.ndarray, count: int, seed: int):
    free = np.argwhere(~walls)
    rng = np.random.default_rng(seed)
    return [tuple(map(tuple, free[rng.choice(len(free), 2, replace=False)])) for _ in range(count)]


@pytest.mark.parametrize("path", MAZE_FILES, ids=lambda p: p.stem)
def test_real_mazes_bound_between_straight_line_and_cell_path(path):
    walls = load(path)
    for a, b in _pairs(walls, 6, seed=len(path.stem)):
        start, goal = centre(walls, a), centre(walls, b)
        length, route = geodesic_path(walls, start, goal)
        upper = cell_path_length(walls, a, b)
        if math.isinf(upper):
            assert length == math.inf
            continue
        assert np.linalg.norm(goal - start) - 1e-9 <= length <= upper + 1e-9
        # The returned route is what was measured, and the disk the chords allow can follow it.
        np.testing.assert_allclose(route[[0, -1]], [start, goal])
        assert polyline_length(route) == pytest.approx(length, rel=1e-12)
        assert segment_clearance(walls, route[:-1], route[1:]).min() >= R_EFF - 1e-9


@pytest.mark.parametrize("path", MAZE_FILES, ids=lambda p: p.stem)
def test_real_mazes_bound_is_tight(path):
    """A route planned for a disk just large enough to make its chords clear by R is a feasible
    path for radius R, hence an upper bound; the lower bound must sit just below it."""
    walls = load(path)
    inflated = R / math.cos(math.pi / (4 * GEODESIC_ARC_SAMPLES))
    for a, b in _pairs(walls, 3, seed=7):
        start, goal = centre(walls, a), centre(walls, b)
        length, _ = geodesic_path(walls, start, goal)
        upper, route = geodesic_path(walls, start, goal, radius=inflated)
        if math.isinf(length):
            assert math.isinf(upper)
            continue
        assert segment_clearance(walls, route[:-1], route[1:]).min() >= R - 1e-9
        assert length <= upper + 1e-9
        assert upper - length <= 0.05


@pytest.mark.parametrize("path", MAZE_FILES, ids=lambda p: p.stem)
def test_swapping_start_and_goal_gives_the_same_length(path):
    walls = load(path)
    for a, b in _pairs(walls, 4, seed=3):
        forward, _ = geodesic_path(walls, centre(walls, a), centre(walls, b))
        backward, _ = geodesic_path(walls, centre(walls, b), centre(walls, a))
        assert forward == pytest.approx(backward, rel=1e-12, abs=0)


def test_benchmark_scenario_queries_from_a_cold_cache():
    # Speed is measured by `ditree-gym scenarios`, not asserted here (no timed tests).
    assert len(MAZE_FILES) == 7
    for name, a, b in (("random_huge", (21, 11), (15, 3)), ("shapes", (2, 2), (19, 19))):
        walls = load(MAZE_DIR / f"{name}.csv")
        # A radius no other test uses, so that no cached graph is reused.
        radius = R * (1 - 1e-7)
        length, _ = geodesic_path(walls, centre(walls, a), centre(walls, b), radius=radius)
        assert np.linalg.norm(centre(walls, b) - centre(walls, a)) < length <= cell_path_length(walls, a, b)

"""Scenarios: a maze plus start and goal cells. The 15 benchmark scenarios are rows of ``envs/scenarios.csv``.

A :class:`Scenario` is the one object every layer passes around (environment, planners,
figures, studies); custom scenarios are built with :func:`make_scenario` from any map
:class:`~ditree_gym.envs.maze.MazeMap.parse` accepts.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import hashlib
import math
from dataclasses import dataclass

import numpy as np

from ditree_gym._resources import data_dir
from ditree_gym.envs.maze import Cell, MapLike, MazeError, MazeMap
from ditree_gym.params import COLLISION_RADIUS, ENV_REVISION, MAZE_SCALE, SUCCESS_RADIUS


@dataclass(frozen=True, eq=False)
class Scenario:
    """A planning problem: ``maze``, ``start_cell`` and ``goal_cell`` as (row, col), row 0 at the top."""

    name: str
    maze: MazeMap
    start_cell: Cell
    goal_cell: Cell
    paper_name: str = ""

    def __post_init__(self):
        for label in ("start_cell", "goal_cell"):
            cell = getattr(self, label)
            try:
                r, c = (int(v) for v in cell)
            except (TypeError, ValueError):
                raise MazeError(f"scenario {self.name!r}: {label} must be a (row, col) pair of integers, got {cell!r}") from None
            if (r, c) != tuple(cell):
                raise MazeError(f"scenario {self.name!r}: {label} must hold integers, got {cell!r}")
            h, w = self.maze.shape
            if not (0 <= r < h and 0 <= c < w):
                raise MazeError(f"scenario {self.name!r}: {label} {(r, c)} is outside the {h} x {w} map")
            if self.maze.walls[r, c]:
                raise MazeError(f"scenario {self.name!r}: {label} {(r, c)} is a wall cell")
            object.__setattr__(self, label, (r, c))
        if self.start_cell == self.goal_cell:
            raise MazeError(f"scenario {self.name!r}: start and goal are the same cell {self.start_cell}")
        if self.maze.shortest_cell_path(self.start_cell, self.goal_cell) is None:
            raise MazeError(f"scenario {self.name!r}: goal {self.goal_cell} cannot be reached from start {self.start_cell}")

    @functools.cached_property
    def fingerprint(self) -> str:
        """Hex SHA-256 of what defines the problem: the wall grid, the cell scale, start and goal cells.

        Two scenarios with the same fingerprint are the same planning problem whatever their names;
        saved results record it, and resume matches on it (never on the name alone).
        """
        walls = np.ascontiguousarray(self.maze.walls, dtype=np.uint8)
        h = hashlib.sha256()
        h.update(repr((walls.shape, float(self.maze.scale), self.start_cell, self.goal_cell)).encode())
        h.update(walls.tobytes())
        return h.hexdigest()

    def identity(self) -> dict:
        """What a saved result is matched on for this problem: name, fingerprint, cells and the env revision."""
        return {"scenario": self.name, "fingerprint": self.fingerprint, "start_cell": list(self.start_cell),
                "goal_cell": list(self.goal_cell), "env_revision": ENV_REVISION}

    @property
    def start_xy(self) -> np.ndarray:
        """Start cell centre, (2,), maze units, world."""
        return self.maze.cell_to_xy(self.start_cell)

    @property
    def goal_xy(self) -> np.ndarray:
        """Goal cell centre, (2,), maze units, world."""
        return self.maze.cell_to_xy(self.goal_cell)

    @property
    def straight_line_distance(self) -> float:
        """Euclidean start-to-goal distance, maze units."""
        return float(np.linalg.norm(self.goal_xy - self.start_xy))

    def geodesic_lower_bound(self, radius: float | None = None) -> float:
        """Shortest path length of the robot's centre among walls inflated by ``radius``, maze units.

        No collision-free trajectory of a disk of that radius is shorter; every reported length
        is compared with it. Cached per scenario and radius. ``radius`` None: the Ant's
        ``COLLISION_RADIUS``, only in the Ant's mazes (scale ``MAZE_SCALE``); another scale must
        give its robot's (``robot.collision_radius``, a disk inscribed in the robot), a ValueError
        otherwise (the Ant's 1.2 units is no bound for another robot).
        """
        return _geodesic_cached(self, self._radius(radius))[0]

    def geodesic_path(self, radius: float | None = None) -> np.ndarray:
        """Waypoints of that shortest path, (K, 2), maze units, world (``radius`` as above)."""
        return _geodesic_cached(self, self._radius(radius))[1].copy()

    def _radius(self, radius: float | None) -> float:
        if radius is not None:
            return float(radius)
        if float(self.maze.scale) != MAZE_SCALE:
            raise ValueError(f"scenario {self.name!r} has {self.maze.scale:g}-unit cells, not the Ant's {MAZE_SCALE:g}: "
                             f"give the robot's collision radius (robot.collision_radius) for its geodesic")
        return float(COLLISION_RADIUS)

    def __repr__(self) -> str:
        h, w = self.maze.shape
        return f"Scenario({self.name!r}, maze={self.maze.name!r} {h}x{w}, start={self.start_cell}, goal={self.goal_cell})"


@functools.lru_cache(maxsize=None)
def _geodesic_cached(scenario: Scenario, radius: float) -> tuple[float, np.ndarray]:
    from ditree_gym.envs.geodesic import geodesic_path

    length, path = geodesic_path(scenario.maze.walls, scenario.start_xy, scenario.goal_xy, radius=radius, scale=scenario.maze.scale)
    path.setflags(write=False)
    return float(length), path


def make_scenario(
    maze_map: MapLike,
    start_cell: Cell,
    goal_cell: Cell,
    *,
    name: str | None = None,
    scale: float = MAZE_SCALE,
) -> Scenario:
    """A custom scenario. ``maze_map``: list of lists, (H, W) array of 0/1, CSV path or MazeMap.

    ``name`` (results and output folders are named after it) defaults to ``"Custom-"`` and the first
    10 hex digits of the scenario's :attr:`~Scenario.fingerprint`: different problems get different
    names, the same problem the same name in every run.

    Raises :class:`~ditree_gym.envs.maze.MazeError` naming the problem: ragged or non-binary
    map, map not closed by walls, start or goal in a wall or outside the map, start equal to goal,
    goal not reachable from the start; a ValueError or TypeError for a ``name`` that cannot name a folder.
    """
    if name is not None:
        if not isinstance(name, str):
            raise TypeError(f"scenario name must be a string, got {type(name).__name__} {name!r}")
        # The name becomes an output folder: it must be one path component.
        if not name.strip() or name in (".", "..") or any(sep in name for sep in ("/", "\\", "\0")):
            raise ValueError(f"scenario name must be a non-empty folder name without path separators, got {name!r}")
    scenario = Scenario(name or "Custom", MazeMap.parse(maze_map, scale=scale), start_cell, goal_cell, paper_name=name or "Custom")
    if name is None:
        # A single shared default ("Custom") made two different custom problems write into the same
        # output folders; the content-derived one is shared only by the same problem (or, at 40 bits
        # of SHA-256, by a chance that is negligible for the custom problems of one study).
        default = f"Custom-{scenario.fingerprint[:10]}"
        scenario = dataclasses.replace(scenario, name=default, paper_name=default)
    return scenario


_COLUMNS = ("env_name", "paper_name", "maze", "start_row", "start_col", "goal_row", "goal_col")


@functools.lru_cache(maxsize=1)
def load_scenarios() -> dict[str, Scenario]:
    """The benchmark scenarios of ``envs/scenarios.csv``, by name, in table order."""
    folder = data_dir("envs")
    table = folder / "scenarios.csv"
    mazes: dict[str, MazeMap] = {}
    scenarios: dict[str, Scenario] = {}
    with table.open(newline="") as fh:
        reader = csv.DictReader(fh)
        missing = set(_COLUMNS) - set(reader.fieldnames or ())
        if missing:
            raise MazeError(f"{table}: missing columns {sorted(missing)}")
        for line, row in enumerate(reader, start=2):
            name = row["env_name"].strip()
            if name in scenarios:
                raise MazeError(f"{table}:{line}: scenario {name!r} appears twice")
            maze_name = row["maze"].strip()
            if maze_name not in mazes:
                mazes[maze_name] = MazeMap.parse(folder / "mazes" / f"{maze_name}.csv", name=maze_name)
            try:
                start = (int(row["start_row"]), int(row["start_col"]))
                goal = (int(row["goal_row"]), int(row["goal_col"]))
            except ValueError as err:
                raise MazeError(f"{table}:{line}: start/goal cells must be integers ({err})") from None
            scenarios[name] = Scenario(name, mazes[maze_name], start, goal, paper_name=row["paper_name"].strip())
    return scenarios


def get_scenario(scenario: "str | Scenario") -> Scenario:
    """A benchmark scenario by name (``"Shapes2"``; the ``"DiTreeAntMaze-"`` prefix is accepted too)."""
    if isinstance(scenario, Scenario):
        return scenario
    if not isinstance(scenario, str):
        raise TypeError(f"expected a scenario name or a Scenario, got {type(scenario).__name__}")
    table = load_scenarios()
    key = scenario.removeprefix("DiTreeAntMaze-")
    if key not in table:
        close = [n for n in table if n.lower() == key.lower()]
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise KeyError(f"unknown scenario {scenario!r}{hint} Known: {', '.join(table)}")
    return table[key]


def scenario_summary(scenario: Scenario, robot=None) -> dict:
    """One row of facts for listings: name, map size, cells, distances (maze units).

    ``robot``: a live :class:`~ditree_gym.robots.base.Robot` of ``scenario`` whose
    ``collision_radius`` and ``success_radius`` the distances use; None: the Ant's
    (``COLLISION_RADIUS``, ``SUCCESS_RADIUS``), only in the Ant's mazes (:meth:`Scenario.geodesic_lower_bound`).

    ``geodesic_lower_bound`` runs to the goal *point*. A trajectory already succeeds within
    ``SUCCESS_RADIUS`` of it. With 4-unit cells, a 1.2 disk and a 1.8 radius, the segment from the
    goal cell's centre to any collision-free point within 1.8 of it is itself collision-free (wall
    faces lie 2 away, wall corners 2.83), so by the triangle inequality no successful trajectory is
    shorter than ``geodesic_to_goal_region`` = the bound minus the success radius.
    """
    h, w = scenario.maze.shape
    bound = scenario.geodesic_lower_bound(None if robot is None else robot.collision_radius)
    success = SUCCESS_RADIUS if robot is None else robot.success_radius
    finite = math.isfinite(bound)
    return {
        "name": scenario.name,
        "maze": scenario.maze.name,
        "rows": h,
        "cols": w,
        "start_cell": scenario.start_cell,
        "goal_cell": scenario.goal_cell,
        "straight_line": round(scenario.straight_line_distance, 3),
        "geodesic_lower_bound": round(bound, 3) if finite else None,
        "geodesic_to_goal_region": round(max(0.0, bound - success), 3) if finite else None,
    }

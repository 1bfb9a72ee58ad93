"""Maze maps as plain data, and the pure geometry the planners need from them.

A maze is a binary grid of cells, row 0 at the top, ``1`` a wall and ``0`` free, each cell
``scale`` units wide. World coordinates follow gymnasium-robotics' AntMaze: the origin is the
centre of the map, x grows with the column and y grows upward, so cell ``(row, col)`` has its
centre at ``x = (col + 0.5) s - W s / 2`` and ``y = H s / 2 - (row + 0.5) s``.

Everything here is a pure function of the map (no MuJoCo), which keeps validity checks, local
maps and bounds cheap enough to call on every propagated state.
"""

from __future__ import annotations

import csv
import math
from collections import deque
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Mapping, Sequence, Union

import numpy as np

from ditree_gym.checks import check_number, check_positive_int
from ditree_gym.params import LOCAL_MAP_RESOLUTION, LOCAL_MAP_SIZE, MAZE_SCALE

MapLike = Union["MazeMap", np.ndarray, Sequence[Sequence[int]], str, PathLike]
Cell = tuple[int, int]


class MazeError(ValueError):
    """A maze map or a start/goal cell that cannot define a scenario."""


def _read_csv(path: Path) -> list[list[str]]:
    if not path.is_file():
        raise MazeError(f"maze map file {str(path)!r} does not exist")
    # UTF-8 whatever the locale, so a map reads the same everywhere; a binary file's decode error (and
    # the csv module's, e.g. for a NUL byte) would otherwise surface without the file's name.
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            rows = [[v.strip() for v in row] for row in csv.reader(fh) if any(v.strip() for v in row)]
    except UnicodeDecodeError as err:
        raise MazeError(f"maze map file {str(path)!r} is not a text CSV file (byte {err.start} is not UTF-8)") from None
    except csv.Error as err:
        raise MazeError(f"maze map file {str(path)!r} is not a readable CSV file ({err})") from None
    except OSError as err:
        raise MazeError(f"maze map file {str(path)!r} cannot be read ({err.strerror or err})") from None
    if not rows:
        raise MazeError(f"maze map file {str(path)!r} is empty")
    return rows


def _parse_grid(source, where: str) -> np.ndarray:
    """Turn a list of lists, array or CSV path into a validated (H, W) bool wall grid."""
    if isinstance(source, (str, PathLike)):
        where = f"maze map {str(source)!r}"
        source = _read_csv(Path(source))
    if isinstance(source, Mapping):
        # Iterating a dict yields its keys: {"111": ..., "101": ...} would be read as rows of its keys.
        raise MazeError(f"{where}: expected a list of rows, an array or a CSV path, got a {type(source).__name__} "
                        "(a mapping's keys are not the rows of a map)")
    if isinstance(source, (set, frozenset)):
        raise MazeError(f"{where}: expected a list of rows, an array or a CSV path, got a {type(source).__name__} "
                        "(a set has no row order)")
    if isinstance(source, np.ndarray):
        if source.ndim != 2:
            raise MazeError(f"{where}: expected a 2-D grid, got an array of shape {source.shape}")
        rows = source.tolist()
    else:
        try:
            raw = list(source)
        except TypeError:
            raise MazeError(f"{where}: expected a list of rows, an array or a CSV path, got {type(source).__name__}") from None
        rows = []
        for i, r in enumerate(raw):
            if isinstance(r, (Mapping, set, frozenset)):  # same reason: their iteration order is not a row
                raise MazeError(f"{where}: row {i} is a {type(r).__name__}, not a sequence of cells")
            try:
                rows.append(list(r))
            except TypeError:
                raise MazeError(f"{where}: row {i} is a {type(r).__name__}, not a sequence of cells") from None
    if not rows or not rows[0]:
        raise MazeError(f"{where}: the map is empty")
    widths = {len(r) for r in rows}
    if len(widths) != 1:
        lengths = [len(r) for r in rows]
        bad = next(i for i, n in enumerate(lengths) if n != lengths[0])
        raise MazeError(f"{where}: ragged map, row 0 has {lengths[0]} cells but row {bad} has {lengths[bad]}")
    grid = np.zeros((len(rows), widths.pop()), dtype=bool)
    for i, row in enumerate(rows):
        for j, v in enumerate(row):
            try:
                value = float(v)
            except (TypeError, ValueError):
                value = math.nan
            if value not in (0.0, 1.0):
                raise MazeError(f"{where}: cell ({i}, {j}) is {v!r}; a map holds only 0 (free) and 1 (wall)")
            grid[i, j] = value == 1.0
    if grid.shape[0] < 3 or grid.shape[1] < 3:
        raise MazeError(f"{where}: a map of shape {grid.shape} cannot hold a free cell inside its walls")
    border = np.concatenate([grid[0], grid[-1], grid[:, 0], grid[:, -1]])
    if not border.all():
        h, w = grid.shape
        open_cells = [(i, j) for i in range(h) for j in range(w) if (i in (0, h - 1) or j in (0, w - 1)) and not grid[i, j]]
        raise MazeError(f"{where}: the map is not closed by walls; border cells {open_cells[:5]} are free")
    if grid.all():
        raise MazeError(f"{where}: the map has no free cell")
    return grid


@dataclass(frozen=True, eq=False)
class MazeMap:
    """A validated maze: ``walls`` (H, W) bool, True = wall, row 0 at the top; ``scale`` units per cell.

    Build one with :meth:`MazeMap.parse` from a list of lists, an array or a CSV path.
    """

    walls: np.ndarray
    scale: float = MAZE_SCALE
    name: str = "custom"
    _padded: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        walls = np.array(self.walls, dtype=bool)
        walls.setflags(write=False)
        object.__setattr__(self, "walls", walls)
        # One ring of extra wall around the map, so that neighbour look-ups never index outside it.
        padded = np.pad(walls, 1, constant_values=True)
        padded.setflags(write=False)
        object.__setattr__(self, "_padded", padded)

    @classmethod
    def parse(cls, source: MapLike, *, scale: float = MAZE_SCALE, name: str | None = None) -> "MazeMap":
        """Validate ``source`` (list of lists, (H, W) array, CSV path or MazeMap) into a MazeMap.

        Raises :class:`MazeError` naming the problem for a ragged or non-binary map, or one not
        closed by walls.
        """
        if isinstance(source, MazeMap):
            return source
        if not (isinstance(scale, (int, float)) and scale > 0 and math.isfinite(scale)):
            raise MazeError(f"maze scale must be a positive number of units per cell, got {scale!r}")
        if name is None:
            name = Path(source).stem if isinstance(source, (str, PathLike)) else "custom"
        return cls(_parse_grid(source, "maze map"), float(scale), name)

    # ----- shape and coordinates -------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        """(rows H, columns W)."""
        return self.walls.shape  # type: ignore[return-value]

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """The whole map (walls included) as (xmin, xmax, ymin, ymax), maze units, world frame."""
        h, w = self.shape
        return (-w * self.scale / 2, w * self.scale / 2, -h * self.scale / 2, h * self.scale / 2)

    def cell_to_xy(self, cells) -> np.ndarray:
        """Cell centres. ``cells``: (2,) or (N, 2) integer (row, col) -> (2,) or (N, 2) xy, maze units, world."""
        rc = np.asarray(cells, dtype=float)
        h, w = self.shape
        x = (rc[..., 1] + 0.5) * self.scale - w * self.scale / 2
        y = h * self.scale / 2 - (rc[..., 0] + 0.5) * self.scale
        return np.stack([x, y], axis=-1)

    def xy_to_cell(self, xy) -> np.ndarray:
        """The cell holding each point. ``xy``: (2,) or (N, 2), maze units, world -> int (row, col), same leading shape.

        Points outside the map get indices outside ``[0, H) x [0, W)``.
        """
        p = np.asarray(xy, dtype=float)
        h, w = self.shape
        col = np.floor((p[..., 0] + w * self.scale / 2) / self.scale).astype(np.int64)
        row = np.floor((h * self.scale / 2 - p[..., 1]) / self.scale).astype(np.int64)
        return np.stack([row, col], axis=-1)

    def is_wall_cell(self, cell: Cell) -> bool:
        """Whether ``cell`` (row, col) is a wall; cells outside the map count as walls."""
        r, c = int(cell[0]), int(cell[1])
        return bool(self._padded[r + 1, c + 1]) if -1 <= r <= self.shape[0] and -1 <= c <= self.shape[1] else True

    def free_cells(self) -> np.ndarray:
        """All free cells as an (N, 2) int array of (row, col), row-major order."""
        return np.argwhere(~self.walls)

    @property
    def bounds(self) -> np.ndarray:
        """Box that holds every free cell, ``[[xmin, ymin], [xmax, ymax]]``, maze units, world.

        RRT steering targets are sampled uniformly in it (the paper's "uniform random state in the
        maze bounds"); with a closed map it is the inside of the border walls.
        """
        free = self.free_cells()
        lo_rc, hi_rc = free.min(axis=0), free.max(axis=0)
        top_left = self.cell_to_xy(lo_rc) + np.array([-0.5, 0.5]) * self.scale
        bottom_right = self.cell_to_xy(hi_rc) + np.array([0.5, -0.5]) * self.scale
        return np.array([[top_left[0], bottom_right[1]], [bottom_right[0], top_left[1]]])

    # ----- graph over cells ------------------------------------------------------------------
    def shortest_cell_path(self, start: Cell, goal: Cell) -> list[Cell] | None:
        """Breadth-first shortest 4-connected path of free cells from ``start`` to ``goal`` (both included).

        None when the goal cannot be reached. With cells 4 units wide and the ant's 1.2-unit disk,
        moving between the centres of 4-adjacent free cells is always collision-free, so this is
        also the disk robot's reachability test.
        """
        start, goal = (int(start[0]), int(start[1])), (int(goal[0]), int(goal[1]))
        parent: dict[Cell, Cell | None] = {start: None}
        queue = deque([start])
        while queue:
            cell = queue.popleft()
            if cell == goal:
                path = [cell]
                while parent[path[-1]] is not None:
                    path.append(parent[path[-1]])  # type: ignore[arg-type]
                return path[::-1]
            r, c = cell
            for nxt in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
                if nxt not in parent and not self.is_wall_cell(nxt):
                    parent[nxt] = cell
                    queue.append(nxt)
        return None

    # ----- state validity and perception -----------------------------------------------------
    def disk_clearance(self, xy, radius: float) -> np.ndarray:
        """Distance from each point to the nearest wall cell, capped at ``radius`` (0 inside a wall).

        ``xy``: (..., 2), maze units, world -> (...,) maze units. Only walls within ``radius`` can
        matter, so only the neighbouring cells within ``ceil(radius / scale)`` are examined.
        """
        p = np.asarray(xy, dtype=float)
        flat = p.reshape(-1, 2)
        cells = self.xy_to_cell(flat)
        h, w = self.shape
        reach = int(math.ceil(radius / self.scale))
        best = np.full(len(flat), float(radius))
        x0_map, y0_map = -w * self.scale / 2, h * self.scale / 2
        for dr in range(-reach, reach + 1):
            for dc in range(-reach, reach + 1):
                r, c = cells[:, 0] + dr, cells[:, 1] + dc
                inside = (r >= -1) & (r <= h) & (c >= -1) & (c <= w)
                wall = np.ones(len(flat), dtype=bool)
                wall[inside] = self._padded[r[inside] + 1, c[inside] + 1]
                xmin = x0_map + c * self.scale
                ymax = y0_map - r * self.scale
                dx = np.maximum(np.maximum(xmin - flat[:, 0], 0.0), flat[:, 0] - (xmin + self.scale))
                dy = np.maximum(np.maximum((ymax - self.scale) - flat[:, 1], 0.0), flat[:, 1] - ymax)
                d = np.where(wall, np.hypot(dx, dy), np.inf)
                np.minimum(best, d, out=best)
        return best.reshape(p.shape[:-1])

    def disk_collides(self, xy, radius: float) -> np.ndarray:
        """Whether a disk of ``radius`` centred at each point overlaps a wall. ``xy``: (..., 2), maze units, world -> (...,) bool."""
        return self.disk_clearance(xy, radius) < radius

    def local_map(
        self,
        xy,
        yaw=None,
        size: int = LOCAL_MAP_SIZE,
        resolution: float = LOCAL_MAP_RESOLUTION,
        *,
        heading=None,
    ) -> np.ndarray:
        """Occupancy grid around the robot: 1.0 where the cell centre lies in a wall (or off the map).

        ``xy``: (2,) or (N, 2) robot centre, maze units, world. ``yaw``: None, scalar or (N,) radians;
        or instead ``heading``: ``(cos yaw, sin yaw)``, scalars or (N,) each (the planner passes
        :func:`ditree_gym.numerics.heading` of the torso quaternion: no trigonometry, the same bits
        on every machine).
        Returns (size, size) or (N, size, size) float32. Index ``[i, j]`` is the point
        ``((i + 0.5 - size/2) * resolution, (j + 0.5 - size/2) * resolution)`` in the robot frame:
        axis 0 along the robot's heading (forward), axis 1 to its left. With ``yaw=None`` the frame
        is the world's (axis 0 = +x, axis 1 = +y). The default covers 10 x 10 units (see ``params``).

        ``size`` must be a positive integer, ``resolution`` a positive finite number, ``xy`` and the
        yaw or heading finite: a ValueError names the argument otherwise (a NaN position would read as
        off the map, all walls, and a zero resolution as one cell repeated).
        """
        size = check_positive_int("local_map size", size)
        resolution = check_number("local_map resolution", resolution, "a positive number of maze units")
        if not (math.isfinite(resolution) and resolution > 0):
            raise ValueError(f"local_map resolution must be a positive finite number of maze units, got {resolution!r}")
        p = np.asarray(xy, dtype=float)
        if p.ndim not in (1, 2) or p.shape[-1] != 2:
            raise ValueError(f"local_map xy must have shape (2,) or (N, 2), got {p.shape}")
        if not np.isfinite(p).all():
            raise ValueError(f"local_map xy must be finite, got {p.tolist() if p.size <= 8 else 'a NaN or inf entry'}")
        single = p.ndim == 1
        p = p.reshape(-1, 2)
        offsets = (np.arange(size) + 0.5 - size / 2) * resolution
        fwd, left = np.meshgrid(offsets, offsets, indexing="ij")  # (size, size)
        if heading is not None:
            if yaw is not None:
                raise ValueError("give the robot's yaw or its heading (cos, sin), not both")
            cos, sin = (np.broadcast_to(np.asarray(v, dtype=float), (len(p),)) for v in heading)
        elif yaw is None:
            cos, sin = np.ones(len(p)), np.zeros(len(p))
        else:
            theta = np.broadcast_to(np.asarray(yaw, dtype=float), (len(p),))
            cos, sin = np.cos(theta), np.sin(theta)
        if not (np.isfinite(cos).all() and np.isfinite(sin).all()):
            raise ValueError(f"local_map {'heading' if heading is not None else 'yaw'} must be finite")
        wx = p[:, 0, None, None] + cos[:, None, None] * fwd - sin[:, None, None] * left
        wy = p[:, 1, None, None] + sin[:, None, None] * fwd + cos[:, None, None] * left
        cells = self.xy_to_cell(np.stack([wx, wy], axis=-1))
        h, w = self.shape
        r = np.clip(cells[..., 0], -1, h) + 1
        c = np.clip(cells[..., 1], -1, w) + 1
        occ = self._padded[r, c].astype(np.float32)
        return occ[0] if single else occ

"""State validity and the goal region: when is an Ant state a collision, and when has it arrived.

DiTree's collision model, kept as named parameters: the ant is a disk of ``collision_radius``
against the walls, and a flip (torso z-axis pointing below the horizon) counts as a collision.
The goal is reached when the torso centre is within ``success_radius`` of the goal point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ditree_gym.envs.maze import MazeMap
from ditree_gym.params import COLLISION_RADIUS, FLIP_UP_Z, SUCCESS_RADIUS

#: Codes of :meth:`StateValidity.classify`, also the ``status`` of a propagation.
VALID, COLLISION, FLIP = 0, 1, 2


def torso_up_z(quat) -> np.ndarray:
    """z-component of the torso's up axis. ``quat``: (..., 4) MuJoCo (w, x, y, z) -> (...,), 1 = upright, -1 = upside down."""
    q = np.asarray(quat, dtype=float)
    return 1.0 - 2.0 * (q[..., 1] ** 2 + q[..., 2] ** 2)


def torso_yaw(quat) -> np.ndarray:
    """Heading of the torso about world z, radians. ``quat``: (..., 4) MuJoCo (w, x, y, z) -> (...,)."""
    q = np.asarray(quat, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@dataclass(frozen=True)
class StateValidity:
    """Collision, flip and goal tests for one maze and one goal.

    Arguments: ``maze``; ``goal_xy`` (2,), maze units, world; ``collision_radius`` (units, the
    ant's disk); ``success_radius`` (units); ``flip_up_z`` (the torso-up z below which the ant has
    flipped).
    """

    maze: MazeMap
    goal_xy: np.ndarray
    collision_radius: float = COLLISION_RADIUS
    success_radius: float = SUCCESS_RADIUS
    flip_up_z: float = FLIP_UP_Z
    _clear: tuple = field(init=False, repr=False, compare=False)
    _cells: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        goal = np.asarray(self.goal_xy, dtype=float).reshape(2)
        object.__setattr__(self, "goal_xy", goal)
        for label in ("collision_radius", "success_radius"):
            value = getattr(self, label)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{label} must be a positive number of maze units, got {value!r}")
        if not -1.0 <= self.flip_up_z <= 1.0:
            raise ValueError(f"flip_up_z is a cosine and must lie in [-1, 1], got {self.flip_up_z!r}")
        object.__setattr__(self, "_clear", _clear_boxes(self.maze, float(self.collision_radius)))
        free, walls8, _, _ = self._clear
        # Python lists: the box test reads one cell per call, where a numpy index costs more than the test.
        object.__setattr__(self, "_cells", (free.tolist(), walls8.tolist()))

    def disk_collides(self, xy) -> np.ndarray:
        """:meth:`MazeMap.disk_collides` with this collision radius: the same answer per point, faster.

        A disk inside a free cell can only reach walls among the cell's 8 neighbours (cells are
        wider than the disk), whose distances from a point are those to the cell's edges (a side
        neighbour) and corners (a diagonal one). Computed that way, a distance farther than a
        margin (:data:`CLEAR_MARGIN`, a billion times any rounding of these few operations) from
        the radius decides the point; a point within the margin of the radius, in a wall cell or off
        the map goes through :meth:`MazeMap.disk_collides` itself (elementwise, so a subset gets the
        bits it would get in the whole batch). ``tests/test_speed_equivalence.py`` compares the two.
        A batch whose bounding box is clear of the walls (:meth:`_box_clear`) is answered at once.
        """
        p = np.asarray(xy, dtype=float)
        flat = p.reshape(-1, 2)
        if self._box_clear(flat):
            return np.zeros(p.shape[:-1], dtype=bool)
        free, walls8, x0, y0 = self._clear
        maze, s = self.maze, self.maze.scale
        h, w = maze.shape
        cells = maze.xy_to_cell(flat)
        inside = (cells[:, 0] >= 0) & (cells[:, 0] < h) & (cells[:, 1] >= 0) & (cells[:, 1] < w)
        r, c = np.clip(cells[:, 0], 0, h - 1), np.clip(cells[:, 1], 0, w - 1)
        u = flat[:, 0] - (x0 + c * s)  # offset from the cell's left edge
        v = (y0 - r * s) - flat[:, 1]  # offset from the cell's top edge
        nb = walls8[r, c]  # (N, 8) walls: left, right, top, bottom, top-left, top-right, bottom-left, bottom-right
        su, sv = s - u, s - v
        d2 = np.where(nb[:, 0], u * u, np.inf)
        np.minimum(d2, np.where(nb[:, 1], su * su, np.inf), out=d2)
        np.minimum(d2, np.where(nb[:, 2], v * v, np.inf), out=d2)
        np.minimum(d2, np.where(nb[:, 3], sv * sv, np.inf), out=d2)
        np.minimum(d2, np.where(nb[:, 4], u * u + v * v, np.inf), out=d2)
        np.minimum(d2, np.where(nb[:, 5], su * su + v * v, np.inf), out=d2)
        np.minimum(d2, np.where(nb[:, 6], u * u + sv * sv, np.inf), out=d2)
        np.minimum(d2, np.where(nb[:, 7], su * su + sv * sv, np.inf), out=d2)
        rad = float(self.collision_radius)
        far, near = (rad + CLEAR_MARGIN) ** 2, (rad - CLEAR_MARGIN) ** 2
        ok = inside & free[r, c] & (u >= 0) & (u <= s) & (v >= 0) & (v <= s)
        out = ok & (d2 < near)
        undecided = ~ok | ((d2 >= near) & (d2 <= far))
        if undecided.any():
            out[undecided] = maze.disk_collides(flat[undecided], rad)
        return out.reshape(p.shape[:-1])

    def classify(self, qpos7) -> np.ndarray:
        """VALID / COLLISION / FLIP per state. ``qpos7``: (..., >=7) torso xyz + quaternion -> (...,) int.

        A flip is reported as FLIP even when the disk also touches a wall. A batch with no flip whose
        torso positions are clear by the box test (:meth:`_box_clear`) is all VALID at once.
        """
        q = np.asarray(qpos7, dtype=float)
        flipped = torso_up_z(q[..., 3:7]) < self.flip_up_z
        if not flipped.any() and self._box_clear(q[..., :2].reshape(-1, 2)):
            return np.full(flipped.shape, VALID)  # the dtype np.where gives below
        codes = np.where(self.disk_collides(q[..., :2]), COLLISION, VALID)
        return np.where(flipped, FLIP, codes)

    def _box_clear(self, flat: np.ndarray) -> bool:
        """True when no point of ``flat`` (N, 2), maze units, world, can collide, decided on the
        points' bounding box (:meth:`_rect_clear`) or, when the box spans cells (the ant crossing a
        cell edge) and there are at most :data:`POINTWISE_MAX` points, on each point's own. False
        decides nothing (the caller tests each point). A few consecutive physics sub-steps move the ant
        a fraction of a cell, so their box is usually clear, and this costs two reductions instead of
        the per-point test's forty array operations (an in-plan call of two env steps judges ten poses).
        """
        if not len(flat):
            return False
        (xlo, ylo), (xhi, yhi) = flat.min(axis=0).tolist(), flat.max(axis=0).tolist()
        clear = self._rect_clear(xlo, ylo, xhi, yhi)
        if clear is None and len(flat) <= POINTWISE_MAX:
            return all(self._rect_clear(x, y, x, y) for x, y in flat.tolist())
        return bool(clear)

    def _rect_clear(self, xlo: float, ylo: float, xhi: float, yhi: float) -> bool | None:
        """Whether the rectangle [xlo, xhi] x [ylo, yhi], maze units, world, is clear: it lies in one
        free cell and is farther than the radius plus twice :data:`CLEAR_MARGIN` from each wall among
        the cell's 8 neighbours (walls beyond them are a cell width away, farther than the radius:
        :func:`_clear_boxes` leaves no cell free otherwise). Every point in it is then clear by more
        than the band in which :meth:`disk_collides` could answer otherwise, so True is that method's
        answer for every point in it. None: the rectangle spans cells; False: anything else (near a
        wall, in a wall cell, off the map, NaN)."""
        maze = self.maze
        s, (h, w) = maze.scale, maze.shape
        left, top = -w * s / 2, h * s / 2
        if not (left < xlo and xhi < -left and -top < ylo and yhi < top):  # off the map, or NaN
            return False
        c, r = math.floor((xlo - left) / s), math.floor((top - yhi) / s)
        if c != math.floor((xhi - left) / s) or r != math.floor((top - ylo) / s):
            return None
        if not (0 <= r < h and 0 <= c < w):
            return False
        free, walls8 = self._cells
        if not free[r][c]:
            return False
        u0, u1 = xlo - (left + c * s), xhi - (left + c * s)  # the rectangle's offsets from the cell's left edge
        v0, v1 = (top - r * s) - yhi, (top - r * s) - ylo  # and from its top edge
        su, sv = s - u1, s - v1  # its distances from the right and bottom edges
        need = float(self.collision_radius) + 2 * CLEAR_MARGIN
        need2 = need * need
        wl, wr, wt, wb, wtl, wtr, wbl, wbr = walls8[r][c]
        return not ((wl and u0 < need) or (wr and su < need) or (wt and v0 < need) or (wb and sv < need)
                    or (wtl and u0 * u0 + v0 * v0 < need2) or (wtr and su * su + v0 * v0 < need2)
                    or (wbl and u0 * u0 + sv * sv < need2) or (wbr and su * su + sv * sv < need2))

    def at_goal(self, xy) -> np.ndarray:
        """Whether each point is within ``success_radius`` of the goal. ``xy``: (..., 2), maze units, world -> (...,) bool."""
        return np.linalg.norm(np.asarray(xy, dtype=float) - self.goal_xy, axis=-1) <= self.success_radius


#: Band around the collision radius (maze units) within which :meth:`StateValidity.disk_collides`
#: leaves a point to the maze's own distance test: far above float64 rounding of a few operations
#: on coordinates of tens of units (1e-14), far below anything physical.
CLEAR_MARGIN = 1e-6

#: Most points :meth:`StateValidity._box_clear` tests one by one, in Python, when their bounding box
#: spans cells: about 2 us a point (the ten poses of an in-plan call across a cell edge: 31-45 us for
#: the whole classify, against 100-127 us for the per-point array test; shared 2-core machine), so
#: worth it up to a few dozen points; 16 covers the ten sub-steps of a guided plan's two-step calls,
#: while a propagation's chunks (80 poses) go straight to the array test.
POINTWISE_MAX = 16


def _clear_boxes(maze: MazeMap, radius: float) -> tuple:
    """What :meth:`StateValidity.disk_collides` looks up: per cell (H, W) whether it is free and, when
    the disk cannot reach past the 8 neighbours, which of them are walls ((H, W, 8), in the method's
    order); the map's left and top edges."""
    h, w = maze.shape
    s = maze.scale
    pad = np.pad(maze.walls, 1, constant_values=True)  # outside the map is wall
    near = lambda dr, dc: pad[1 + dr : 1 + dr + h, 1 + dc : 1 + dc + w]  # noqa: E731  wall at (r + dr, c + dc)
    walls8 = np.stack([near(0, -1), near(0, 1), near(-1, 0), near(1, 0), near(-1, -1), near(-1, 1), near(1, -1),
                       near(1, 1)], axis=-1)
    free = ~maze.walls
    if not radius + CLEAR_MARGIN < s:  # the disk reaches past the neighbours: always the maze's test
        free = np.zeros_like(free)
    return free, walls8, -w * s / 2, h * s / 2

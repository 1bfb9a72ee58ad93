"""Workspace guidance for the guided DiTree planner: a cost-to-go field to the goal and a lead along it.

The lead (:class:`Lead`) is computed once per problem, before any planning. The map is covered by a
fine grid, ``resolution`` units apart (``LEAD_RESOLUTION``, 8 points per 4-unit cell); a grid point
is *free* when the collision disk of radius ``radius`` centred on it misses every wall cell (cells
outside the map count as walls). Since ``radius`` < ``scale``, the nearest wall to a point of a cell
lies in that cell or one of its 8 neighbours, so each point's clearance is the least distance to the
wall boxes among those 9 cells. Free points are joined to their 8 neighbours (edge lengths
``resolution`` and ``resolution * sqrt 2``) and Dijkstra from the goal gives every free point its
cost-to-go and its next point toward the goal. The cost-to-go of an arbitrary point is the least,
over the free grid points around it, of their cost-to-go plus the straight distance to them.

It is guidance, not a bound: an 8-connected grid overestimates the Euclidean geodesic by up to
about 8% (the bound of :func:`~ditree_gym.envs.geodesic.geodesic_path` stays the one results are
compared with), and a diagonal grid edge near a wall corner may pass a hair closer than ``radius``.

:meth:`Lead.lead_target` is the point a few cells ahead of ``xy`` along the grid route to the goal:
the farthest route point within ``lookahead`` units of route length that is in line of sight from
``xy`` (every point of the segment, sampled at half the resolution, on a free grid point), so the
target is never behind a wall corner; the goal itself once it is within ``lookahead`` and in sight.
"""

from __future__ import annotations

import functools
import heapq
import math

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from ditree_gym.params import COLLISION_RADIUS, MAZE_SCALE
from ditree_gym.planners.params import GUIDED_TRIES, LEAD_LOOKAHEAD, LEAD_RESOLUTION

__all__ = ["Lead", "GuidedChoice", "lead_for"]


class Lead:
    """Cost-to-go to ``goal_xy`` over the inflated free space of a grid maze, and the lead along it.

    Args:
        walls: (H, W) bool, True = wall, row 0 at the top.
        goal_xy: (2,) the goal, maze units, world frame.
        scale: cell side, maze units. radius: the collision disk's radius, maze units (< scale).
        resolution: spacing of the fine grid, maze units (scale / resolution must be an integer).
        lookahead: default route length ahead of :meth:`lead_target`, maze units.
        name: the problem's name, for error messages.

    Raises:
        ValueError: the goal is not clear of the walls (no free grid point around it).
    """

    def __init__(self, walls, goal_xy, *, scale: float = MAZE_SCALE, radius: float = COLLISION_RADIUS,
                 resolution: float = LEAD_RESOLUTION, lookahead: float = LEAD_LOOKAHEAD, name: str = "maze"):
        walls = np.asarray(walls).astype(bool)
        if walls.ndim != 2 or walls.size == 0:
            raise ValueError(f"{name}: walls must be a non-empty (H, W) grid, got shape {walls.shape}")
        self.scale, self.radius, self.name = float(scale), float(radius), str(name)
        if not 0 < self.radius < self.scale:
            raise ValueError(f"{name}: radius must be in (0, scale = {self.scale:g}), got {radius!r}")
        sub = self.scale / float(resolution)
        if not (math.isfinite(sub) and sub >= 1 and abs(sub - round(sub)) < 1e-9):
            raise ValueError(f"{name}: resolution must divide the cell side {self.scale:g}, got {resolution!r}")
        self.sub, self.res = int(round(sub)), float(resolution)
        self.lookahead = float(lookahead)
        if not (math.isfinite(self.lookahead) and self.lookahead > 0):
            raise ValueError(f"{name}: lookahead must be a positive length, got {lookahead!r}")
        self.goal_xy = np.asarray(goal_xy, dtype=float).reshape(2)
        h, w = walls.shape
        self.x0, self.y0 = -w * self.scale / 2, h * self.scale / 2  # the map's top-left corner
        self.rows, self.cols = h * self.sub, w * self.sub
        self.free = self._free_points(walls)  # (rows, cols) bool

        n = self.rows * self.cols
        ids = np.arange(n).reshape(self.rows, self.cols)
        src, dst, wt = [], [], []
        for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):  # each undirected neighbour pair once
            j0, j1 = max(0, -dc), self.cols - max(0, dc)  # pairs (i, j) -> (i + dr, j + dc) on the grid
            a, ia = self.free[: self.rows - dr, j0:j1], ids[: self.rows - dr, j0:j1]
            b, ib = self.free[dr:, j0 + dc : j1 + dc], ids[dr:, j0 + dc : j1 + dc]
            both = a & b
            src.append(ia[both])
            dst.append(ib[both])
            wt.append(np.full(int(both.sum()), self.res * math.hypot(dr, dc)))
        graph = coo_matrix((np.concatenate(wt), (np.concatenate(src), np.concatenate(dst))), shape=(n, n)).tocsr()
        start = self._grid_points(self.goal_xy[None])  # (1, 9) candidates around the goal
        cand = start[0][start[0] >= 0]
        cand = cand[self.free.reshape(-1)[cand]]
        if cand.size == 0:
            raise ValueError(f"{name}: the goal {self.goal_xy.tolist()} is not clear of the walls for a disk of "
                             f"radius {self.radius:g}")
        g = int(cand[np.argmin(np.linalg.norm(self._xy(cand) - self.goal_xy, axis=1))])
        dist, pred = dijkstra(graph, directed=False, indices=g, return_predecessors=True)
        self.cost = dist + float(np.linalg.norm(self._xy(np.array([g]))[0] - self.goal_xy))  # (n,) maze units
        self.cost[~self.free.reshape(-1)] = np.inf
        self.next = pred  # (n,) the next grid point toward the goal (-9999 at the goal point and off the graph)

    # ----- grid geometry ---------------------------------------------------------------------------
    def _free_points(self, walls: np.ndarray) -> np.ndarray:
        s, r = self.scale, self.radius
        padded = np.pad(walls, 1, constant_values=True)
        i, j = np.mgrid[0 : self.rows, 0 : self.cols]
        row, col = i // self.sub, j // self.sub  # the cell of each point
        fx = ((j % self.sub) + 0.5) * self.res  # offset inside the cell from its left edge, units
        fy = ((i % self.sub) + 0.5) * self.res  # ... from its top edge (y downward)
        clear = np.full(i.shape, np.inf)
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                wall = padded[row + 1 + dr, col + 1 + dc]
                dx = np.maximum(np.maximum(dc * s - fx, fx - (dc + 1) * s), 0.0)
                dy = np.maximum(np.maximum(dr * s - fy, fy - (dr + 1) * s), 0.0)
                clear = np.where(wall, np.minimum(clear, np.hypot(dx, dy)), clear)
        return clear >= r

    def _xy(self, idx: np.ndarray) -> np.ndarray:
        """Grid point indices (N,) -> their xy (N, 2), maze units, world."""
        i, j = np.divmod(np.asarray(idx), self.cols)
        return np.stack([self.x0 + (j + 0.5) * self.res, self.y0 - (i + 0.5) * self.res], axis=-1)

    def _grid_points(self, xy: np.ndarray) -> np.ndarray:
        """xy (N, 2), maze units, world -> (N, 9) indices of the grid points around each (-1 off the map)."""
        j = np.floor((xy[:, 0] - self.x0) / self.res).astype(np.int64)
        i = np.floor((self.y0 - xy[:, 1]) / self.res).astype(np.int64)
        out = []
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                ii, jj = i + di, j + dj
                ok = (ii >= 0) & (ii < self.rows) & (jj >= 0) & (jj < self.cols)
                out.append(np.where(ok, ii * self.cols + jj, -1))
        return np.stack(out, axis=1)

    def _entry(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For xy (N, 2): the grid point each enters the route at (N,) (-1: none) and its cost-to-go (N,)."""
        pts = self._grid_points(xy)
        safe = np.where(pts >= 0, pts, 0)
        total = np.where(pts >= 0, self.cost[safe] + np.linalg.norm(self._xy(safe) - xy[:, None], axis=-1), np.inf)
        k = np.argmin(total, axis=1)
        best = total[np.arange(len(xy)), k]
        direct = np.linalg.norm(xy - self.goal_xy, axis=1)  # next to the goal: straight to it (0 at the goal)
        best = np.where(direct < self.res, np.minimum(best, direct), best)
        return np.where(np.isfinite(best), safe[np.arange(len(xy)), k], -1), best

    def is_free(self, xy: np.ndarray) -> np.ndarray:
        """Whether each point (N, 2), maze units, world, lies on a free grid point's square."""
        j = np.floor((xy[:, 0] - self.x0) / self.res).astype(np.int64)
        i = np.floor((self.y0 - xy[:, 1]) / self.res).astype(np.int64)
        ok = (i >= 0) & (i < self.rows) & (j >= 0) & (j < self.cols)
        out = np.zeros(len(xy), dtype=bool)
        out[ok] = self.free[i[ok], j[ok]]
        return out

    # ----- what the planner asks -----------------------------------------------------------------
    def cost_to_go(self, xy) -> np.ndarray:
        """Route length to the goal from each point: xy (N, 2) or (2,), maze units, world -> (N,) or (),
        maze units; inf where no free grid point is next to the point or none reaches the goal."""
        p = np.asarray(xy, dtype=float)
        c = self._entry(p.reshape(-1, 2))[1]
        return c.reshape(p.shape[:-1])

    def check_reachable(self, start_xy) -> None:
        """A ValueError naming the problem when the goal cannot be reached from ``start_xy`` (2,), maze units, world."""
        if not np.isfinite(self.cost_to_go(np.asarray(start_xy, dtype=float).reshape(2))):
            raise ValueError(f"{self.name}: the goal {self.goal_xy.tolist()} cannot be reached from the start "
                             f"{np.asarray(start_xy, dtype=float).tolist()} by a disk of radius {self.radius:g} "
                             f"(no route through the free space); refused before planning")

    def route(self, xy, length: float) -> np.ndarray:
        """Grid route points from ``xy`` (2,) toward the goal, up to ``length`` units of route: (K, 2),
        maze units, world (the goal appended when reached); (0, 2) when ``xy`` has no route."""
        p = np.asarray(xy, dtype=float).reshape(1, 2)
        node = int(self._entry(p)[0][0])
        if node < 0:
            return np.zeros((0, 2))
        pts, walked, prev = [], 0.0, p[0]
        while True:
            q = self._xy(np.array([node]))[0]
            walked += float(np.linalg.norm(q - prev))
            if walked > length:
                break
            pts.append(q)
            prev = q
            nxt = int(self.next[node])
            if nxt < 0:  # the goal's grid point
                if walked + float(np.linalg.norm(self.goal_xy - q)) <= length:
                    pts.append(self.goal_xy.copy())
                break
            node = nxt
        return np.array(pts).reshape(-1, 2)

    def lead_target(self, xy, lookahead: float | None = None) -> np.ndarray:
        """The steering target ahead of ``xy`` (2,), maze units, world: the farthest route point within
        ``lookahead`` (default the lead's) of route length that ``xy`` sees (module docstring); the goal
        when ``xy`` has no route. Returns (2,), maze units, world."""
        p = np.asarray(xy, dtype=float).reshape(2)
        pts = self.route(p, self.lookahead if lookahead is None else float(lookahead))
        if len(pts) == 0:
            return self.goal_xy.copy()
        seg = float(np.max(np.linalg.norm(pts - p, axis=1)))
        t = np.linspace(0.0, 1.0, max(2, int(math.ceil(2 * seg / self.res)) + 1))
        samples = p + t[None, :, None] * (pts - p)[:, None, :]  # (K, m, 2)
        seen = self.is_free(samples.reshape(-1, 2)).reshape(len(pts), len(t)).all(axis=1)
        k = np.flatnonzero(seen)
        return pts[k[-1]].copy() if k.size else pts[0].copy()


@functools.lru_cache(maxsize=8)
def _lead_cached(walls_bytes: bytes, shape: tuple, goal: tuple, scale: float, radius: float, resolution: float,
                 lookahead: float, name: str) -> Lead:
    walls = np.frombuffer(walls_bytes, dtype=bool).reshape(shape)
    return Lead(walls, goal, scale=scale, radius=radius, resolution=resolution, lookahead=lookahead, name=name)


def lead_for(scenario, *, radius: float = COLLISION_RADIUS, resolution: float = LEAD_RESOLUTION,
             lookahead: float = LEAD_LOOKAHEAD) -> Lead:
    """The :class:`Lead` of a :class:`~ditree_gym.envs.scenarios.Scenario` to its goal, its start
    checked: a ValueError naming the scenario when the goal cannot be reached (before any planning).
    Cached per map, goal and parameters."""
    walls = np.ascontiguousarray(scenario.maze.walls, dtype=bool)
    lead = _lead_cached(walls.tobytes(), walls.shape, tuple(map(float, scenario.goal_xy)), float(scenario.maze.scale),
                        float(radius), float(resolution), float(lookahead), f"scenario {scenario.name!r}")
    lead.check_reachable(scenario.start_xy)
    return lead


class GuidedChoice:
    """The guided planner's choice of (node, target) for each edge (``KinodynamicRRT(guided=True)``).

    With probability ``dgb`` (the planner's goal bias): the active node of least cost-to-go (ties:
    the lowest index), steered to its :meth:`Lead.lead_target`; a node leaves this greedy choice after
    ``tries`` edges were grown from it this way (it stays in the tree and in the exploration), so a
    node whose edges succeed without progress does not hold the search. Otherwise the paper's
    exploration step: a uniform target in the maze bounds and the node nearest to it in xy. Nodes
    retired by the planner (revision 2) leave both. Draws from ``rng`` as the unguided planner does:
    one uniform, then two for an exploration target.
    """

    def __init__(self, lead: Lead, dgb: float, bounds, tries: int = GUIDED_TRIES):
        self.lead, self.dgb, self.tries = lead, float(dgb), int(tries)
        self.lo, self.hi = bounds
        self._heap: list[tuple[float, int]] = []
        self._used: dict[int, int] = {}
        self._out: set[int] = set()

    def add(self, node: int, xy) -> None:
        heapq.heappush(self._heap, (float(self.lead.cost_to_go(xy)), int(node)))

    def retire(self, node: int) -> None:
        self._out.add(int(node))

    def choose(self, nn, rng) -> tuple[int, np.ndarray]:
        """(node, target (2,), maze units, world) for the next edge; ``nn`` the tree's GridNearest."""
        if rng.random() < self.dgb:
            heap = self._heap
            while heap and (heap[0][1] in self._out or not math.isfinite(heap[0][0])):
                heapq.heappop(heap)
            if heap:
                node = heap[0][1]
                used = self._used.get(node, 0) + 1
                self._used[node] = used
                if used >= self.tries:
                    heapq.heappop(heap)
                return node, self.lead.lead_target(nn.points[node])
        target = rng.uniform(self.lo, self.hi)
        return nn.nearest(target), target

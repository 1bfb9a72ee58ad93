"""Clearance-aware geodesic lower bound for a disk robot in a grid maze.

The robot's centre may stand wherever its disk of radius ``r`` misses every wall cell; cells
outside the map count as walls. The shortest path of the centre is a taut string: straight
segments that bend only around *convex corners* of the wall union, where it follows a quarter
circle of radius ``r``. We solve it with a visibility graph over points sampled on those arcs.

Why the result is a lower bound, and how far below the true geodesic it can be
-----------------------------------------------------------------------------
``n = arc_samples`` points sit at the mid-angles of ``n`` equal sub-arcs of each quarter circle,
so consecutive samples are ``delta = pi / (2 n)`` apart and the chord between them dips
``r (1 - cos(pi / (4 n)))`` inside the arc. For every wall box, the convex hull of its samples is
a polygon lying inside the box inflated by ``r`` and containing the box inflated by
``r_eff = r cos(pi / (4 n))``. Replacing the inflated boxes by these smaller polygons can only
enlarge the free space, so the polygonal geodesic is no longer than the true one; and every
segment that misses the polygons has clearance >= ``r_eff``. The graph therefore joins points
whose segment has clearance >= ``r_eff`` (minus 1e-9 for round-off): it contains the polygonal
geodesic, and its shortest path is <= the true geodesic. (Testing clearance >= ``r``, as one
might first think, would reject the chords between neighbouring samples and lose every path
that wraps a corner.)

Conversely, the result is a feasible path for a disk of radius ``r_eff``, and a taut string
shortens by at most ``(r - r_eff)`` times its turning angle when the disk shrinks, so the bound
is below the true geodesic by at most about ``(pi / 2) r (1 - cos(pi / (4 n)))`` per wrapped
corner (r = 1.2, n = 16: 2.3e-3 units). The shrunken disk could in principle pass a gap of width
in ``[2 r_eff, 2 r)``; a grid of ``scale``-wide cells has gaps of 0 or >= ``scale`` only, so for
``2 r < scale`` the reachable set does not change.

Only the tangent edges are built: a shortest path meets a polygon vertex along a line that
supports the polygon there, i.e. within ``delta / 2`` of the arc's tangent at that sample. All
samples share the same ``4 n`` normal directions, so the candidate pairs are those whose tangent
directions are equal or neighbours modulo pi, which cuts the pair count by ~10x before any
geometry is done.
"""

from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from ditree_gym.params import COLLISION_RADIUS, GEODESIC_ARC_SAMPLES, MAZE_SCALE

__all__ = ["segment_clearance", "geodesic_path"]

#: Slack for clearance and tangency comparisons; samples sit *exactly* at r from their corner
#: and chords exactly at r_eff, so exact comparisons would flip on round-off.
_TOL = 1e-9

#: Segments x boxes handled per numpy batch, to keep temporaries around 10-20 MB.
_BATCH_PAIRS = 1_000_000

#: Visibility graphs kept per (map, radius, scale, samples); a planner queries one map many times.
_GRAPH_CACHE_SIZE = 8
_graph_cache: "OrderedDict[tuple, _Graph]" = OrderedDict()


# ----- maze geometry ----------------------------------------------------------------------------
def _as_walls(walls) -> np.ndarray:
    grid = np.asarray(walls)
    if grid.ndim != 2 or grid.size == 0:
        raise ValueError(f"walls must be a non-empty (H, W) grid, got shape {grid.shape}")
    return grid.astype(bool)


def _check_scale(scale: float) -> float:
    scale = float(scale)
    if not (math.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a positive number of units per cell, got {scale!r}")
    return scale


class _Maze:
    """Grid look-ups shared by the clearance test and the graph builder."""

    def __init__(self, walls: np.ndarray, scale: float):
        self.walls = walls
        self.scale = scale
        h, w = walls.shape
        self.h, self.w = h, w
        # x and y of the map's top-left corner: cell (r, c) starts at x0 + c s and ends at y0 - r s.
        self.x0 = -w * scale / 2
        self.y0 = h * scale / 2
        # One ring of wall around the map makes "outside counts as wall" an ordinary look-up and
        # turns the outside into boxes like any other.
        self.padded = np.pad(walls, 1, constant_values=True)
        free = ~self.padded
        near_free = np.zeros_like(free)
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                near_free |= np.roll(np.roll(free, dr, axis=0), dc, axis=1)
        # The nearest wall point to any free point lies on a face or corner shared with a free
        # cell, so walls whose 8 neighbours are all walls can never be the closest box.
        # (np.roll wraps around, but the padding ring is all wall, so the wrap only adds walls.)
        rows, cols = np.nonzero(self.padded & near_free)
        rows, cols = rows - 1, cols - 1  # back to map indices; -1 and H / W are the ring
        self.box_lo = np.stack([self.x0 + cols * scale, self.y0 - (rows + 1) * scale], axis=1)
        self.box_hi = self.box_lo + scale

    def wall_at(self, xy: np.ndarray) -> np.ndarray:
        """Whether each point lies in a wall cell or outside the map. xy: (..., 2), maze units, world."""
        col = np.floor((xy[..., 0] - self.x0) / self.scale)
        row = np.floor((self.y0 - xy[..., 1]) / self.scale)
        inside = (row >= 0) & (row < self.h) & (col >= 0) & (col < self.w)
        hit = np.ones(xy.shape[:-1], dtype=bool)
        hit[inside] = self.walls[row[inside].astype(np.int64), col[inside].astype(np.int64)]
        return hit


def _point_box_distance(px, py, lo, hi):
    """px, py: (M,) point coordinates; lo, hi: (M, 2) box corners; maze units, world -> (M,)."""
    dx = np.maximum(np.maximum(lo[..., 0] - px, px - hi[..., 0]), 0.0)
    dy = np.maximum(np.maximum(lo[..., 1] - py, py - hi[..., 1]), 0.0)
    return np.hypot(dx, dy)


def _pair_distance(p: np.ndarray, q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Exact distance of segment p-q to box [lo, hi], pair by pair. All (M, 2), maze units, world."""
    px, py, qx, qy = p[:, 0], p[:, 1], q[:, 0], q[:, 1]
    # Separating axes of a segment and a box: x, y and the segment's normal. Overlap on all
    # three means they intersect; a zero-length segment gives a zero normal and reduces to the
    # point-in-box test.
    overlap_x = (np.minimum(px, qx) <= hi[:, 0]) & (np.maximum(px, qx) >= lo[:, 0])
    overlap_y = (np.minimum(py, qy) <= hi[:, 1]) & (np.maximum(py, qy) >= lo[:, 1])
    nx, ny = py - qy, qx - px
    centre = 0.5 * (lo + hi)
    half = 0.5 * (hi - lo)
    off = (centre[:, 0] - px) * nx + (centre[:, 1] - py) * ny
    reach = half[:, 0] * np.abs(nx) + half[:, 1] * np.abs(ny)
    hits = overlap_x & overlap_y & (np.abs(off) <= reach)

    # Disjoint convex sets: the closest pair has a vertex of one of them.
    best = np.minimum(_point_box_distance(px, py, lo, hi), _point_box_distance(qx, qy, lo, hi))
    dx, dy = qx - px, qy - py
    len2 = dx * dx + dy * dy
    inv = np.divide(1.0, len2, out=np.zeros_like(len2), where=len2 > 0)
    for cx, cy in ((lo[:, 0], lo[:, 1]), (lo[:, 0], hi[:, 1]), (hi[:, 0], lo[:, 1]), (hi[:, 0], hi[:, 1])):
        t = np.clip(((cx - px) * dx + (cy - py) * dy) * inv, 0.0, 1.0)
        best = np.minimum(best, np.hypot(px + t * dx - cx, py + t * dy - cy))
    best[hits] = 0.0
    return best


def _clearance(maze: _Maze, p: np.ndarray, q: np.ndarray, cap: float = math.inf) -> np.ndarray:
    """min(exact clearance, cap) of each segment p-q. p, q: (N, 2), maze units, world -> (N,).

    With a finite ``cap`` only boxes within ``cap`` of a segment's bounding box are measured,
    which is all a threshold test needs.
    """
    n = len(p)
    out = np.full(n, cap, dtype=float)
    # A segment whose end is inside a wall (an interior one, possibly, which is not among the
    # boxes) has clearance 0; with both ends free, entering a wall means crossing a boundary box.
    in_wall = maze.wall_at(p) | maze.wall_at(q)
    out[in_wall] = 0.0
    todo = np.nonzero(~in_wall)[0]
    lo_all, hi_all = maze.box_lo, maze.box_hi
    nb = len(lo_all)
    if nb == 0 or len(todo) == 0:
        return out
    step = max(1, _BATCH_PAIRS // nb)
    margin = cap if math.isfinite(cap) else 0.0
    for start in range(0, len(todo), step):
        idx = todo[start:start + step]
        a, b = p[idx], q[idx]
        if math.isfinite(cap):
            seg_lo = np.minimum(a, b) - margin
            seg_hi = np.maximum(a, b) + margin
            near = ((seg_lo[:, None, 0] <= hi_all[None, :, 0]) & (seg_hi[:, None, 0] >= lo_all[None, :, 0])
                    & (seg_lo[:, None, 1] <= hi_all[None, :, 1]) & (seg_hi[:, None, 1] >= lo_all[None, :, 1]))
            si, bi = np.nonzero(near)
        else:
            si = np.repeat(np.arange(len(idx)), nb)
            bi = np.tile(np.arange(nb), len(idx))
        if len(si) == 0:
            continue
        d = _pair_distance(a[si], b[si], lo_all[bi], hi_all[bi])
        best = np.full(len(idx), cap, dtype=float)
        np.minimum.at(best, si, d)
        out[idx] = best
    return out


def _as_points(xy, name: str) -> np.ndarray:
    arr = np.asarray(xy, dtype=float)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must be an (N, 2) array of xy points, got shape {np.shape(xy)}")
    return arr


def segment_clearance(walls, p, q, scale: float = MAZE_SCALE) -> np.ndarray:
    """Exact distance from each segment to the union of wall cells.

    Args:
        walls: (H, W) bool, True = wall, row 0 at the top; cells outside the map count as walls.
        p: (N, 2) segment starts, maze units, world frame (a single (2,) point is accepted).
        q: (N, 2) segment ends, same units and frame as ``p``.
        scale: cell side, maze units.

    Returns:
        (N,) float, maze units: the smallest distance between a point of segment ``p[i]-q[i]``
        and a point of a wall cell; 0 where the segment touches or crosses one. ``p == q``
        gives the clearance of a point.
    """
    maze = _Maze(_as_walls(walls), _check_scale(scale))
    p, q = _as_points(p, "p"), _as_points(q, "q")
    if p.shape != q.shape:
        raise ValueError(f"p and q must have the same shape, got {p.shape} and {q.shape}")
    return _clearance(maze, p, q)


def _clear_segments(maze: _Maze, p: np.ndarray, q: np.ndarray, need: float) -> np.ndarray:
    """Which segments p-q (N, 2 each, maze units, world) have clearance >= need -> (N,) bool."""
    ok = np.zeros(len(p), dtype=bool)
    if len(p) == 0:
        return ok
    # Cheap rejection first: a quarter-cell step cannot jump over a whole wall cell, and most
    # candidate lines across a maze run straight through one.
    step = maze.scale / 4
    length = np.linalg.norm(q - p, axis=1)
    counts = np.ceil(length / step).astype(np.int64) + 1
    seg = np.repeat(np.arange(len(p)), counts)
    first = np.repeat(np.cumsum(counts) - counts, counts)
    t = (np.arange(len(seg)) - first) / np.maximum(counts[seg] - 1, 1)
    pts = p[seg] + t[:, None] * (q[seg] - p[seg])
    blocked = np.zeros(len(p), dtype=bool)
    blocked[seg[maze.wall_at(pts)]] = True
    alive = np.nonzero(~blocked)[0]
    if len(alive):
        ok[alive] = _clearance(maze, p[alive], q[alive], cap=need) >= need
    return ok


# ----- visibility graph among corner-arc samples ------------------------------------------------
class _Graph:
    """Arc samples of one maze and the tangent, clear edges between them."""

    def __init__(self, maze: _Maze, radius: float, arc_samples: int):
        self.maze = maze
        self.radius = radius
        self.n = arc_samples
        self.delta = math.pi / (2 * arc_samples)
        self.r_eff = radius * math.cos(self.delta / 2)
        self.need = self.r_eff - _TOL
        # A line through a sample supports its polygon when it is within delta/2 of the tangent.
        self.max_normal_dot = math.sin(self.delta / 2) + _TOL

        xy, normal, klass = self._samples()
        keep = _clearance(maze, xy, xy, cap=self.r_eff) >= self.need
        self.xy, self.normal, self.klass = xy[keep], normal[keep], klass[keep]
        self.edges_i, self.edges_j = self._edges()

    def _samples(self):
        maze, n = self.maze, self.n
        pad = maze.padded
        h, w = maze.h, maze.w
        # The four corners of a cell: vertex offset (dr, dc), its vertical and horizontal
        # neighbours sharing that vertex, and the quadrant (0 = up-right, counter-clockwise)
        # its arc faces.
        corners = (
            (0, 1, (-1, 0), (0, 1), 0),   # top-right
            (0, 0, (-1, 0), (0, -1), 1),  # top-left
            (1, 0, (1, 0), (0, -1), 2),   # bottom-left
            (1, 1, (1, 0), (0, 1), 3),    # bottom-right
        )
        inner = pad[1:-1, 1:-1]
        xy_parts, normal_parts, class_parts = [], [], []
        k = np.arange(n)
        for dr, dc, (vr, vc), (hr, hc), quad in corners:
            vert_free = ~pad[1 + vr:1 + vr + h, 1 + vc:1 + vc + w]
            horiz_free = ~pad[1 + hr:1 + hr + h, 1 + hc:1 + hc + w]
            rows, cols = np.nonzero(inner & vert_free & horiz_free)
            if len(rows) == 0:
                continue
            vx = maze.x0 + (cols + dc) * maze.scale
            vy = maze.y0 - (rows + dr) * maze.scale
            index = quad * n + k  # normal angle = (index + 0.5) delta
            ang = (index + 0.5) * self.delta
            nrm = np.stack([np.cos(ang), np.sin(ang)], axis=1)
            xy_parts.append(np.stack([vx, vy], axis=1)[:, None, :] + self.radius * nrm[None, :, :])
            normal_parts.append(np.broadcast_to(nrm, (len(rows), n, 2)))
            class_parts.append(np.broadcast_to(index % (2 * n), (len(rows), n)))
        if not xy_parts:
            return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, dtype=np.int64)
        return (np.concatenate(xy_parts).reshape(-1, 2), np.concatenate(normal_parts).reshape(-1, 2),
                np.concatenate(class_parts).reshape(-1))

    def _tangent_at(self, normal: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """normal: (M, 2) unit, direction: (M, 2) any length -> (M,) bool, line supports the polygon."""
        length = np.linalg.norm(direction, axis=1)
        dot = np.abs(np.einsum("ij,ij->i", normal, direction))
        return dot <= self.max_normal_dot * length

    def _edges(self):
        classes = 2 * self.n
        members = [np.nonzero(self.klass == c)[0] for c in range(classes)]
        pairs = {tuple(sorted((c, (c + d) % classes))) for c in range(classes) for d in (0, 1)}
        ii, jj = [], []
        for a, b in sorted(pairs):
            ia, ib = members[a], members[b]
            if len(ia) == 0 or len(ib) == 0:
                continue
            if a == b:
                i, j = np.triu_indices(len(ia), k=1)
                i, j = ia[i], ia[j]
            else:
                i = np.repeat(ia, len(ib))
                j = np.tile(ib, len(ia))
            d = self.xy[j] - self.xy[i]
            ok = self._tangent_at(self.normal[i], d) & self._tangent_at(self.normal[j], d)
            ii.append(i[ok])
            jj.append(j[ok])
        if not ii:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        i, j = np.concatenate(ii), np.concatenate(jj)
        clear = _clear_segments(self.maze, self.xy[i], self.xy[j], self.need)
        return i[clear], j[clear]

    def connect(self, point: np.ndarray) -> np.ndarray:
        """Indices of the samples visible from ``point`` ((2,), maze units, world) along a tangent."""
        if len(self.xy) == 0:
            return np.zeros(0, dtype=np.int64)
        d = self.xy - point[None, :]
        cand = np.nonzero(self._tangent_at(self.normal, d))[0]
        clear = _clear_segments(self.maze, np.broadcast_to(point, (len(cand), 2)), self.xy[cand], self.need)
        return cand[clear]


def _graph_for(walls: np.ndarray, radius: float, scale: float, arc_samples: int) -> _Graph:
    key = (walls.shape, walls.tobytes(), radius, scale, arc_samples)
    graph = _graph_cache.get(key)
    if graph is None:
        graph = _Graph(_Maze(walls, scale), radius, arc_samples)
        _graph_cache[key] = graph
        while len(_graph_cache) > _GRAPH_CACHE_SIZE:
            _graph_cache.popitem(last=False)
    else:
        _graph_cache.move_to_end(key)
    return graph


def geodesic_path(
    walls,
    start_xy,
    goal_xy,
    radius: float = COLLISION_RADIUS,
    scale: float = MAZE_SCALE,
    arc_samples: int = GEODESIC_ARC_SAMPLES,
) -> tuple[float, np.ndarray]:
    """Lower bound on the shortest collision-free path of a disk's centre, and that path.

    Args:
        walls: (H, W) bool, True = wall, row 0 at the top; cells outside the map count as walls.
        start_xy: (2,) start of the disk's centre, maze units, world frame.
        goal_xy: (2,) goal of the disk's centre, maze units, world frame.
        radius: disk radius, maze units; start and goal must be at least this far from every wall.
        scale: cell side, maze units.
        arc_samples: samples per quarter circle around a convex wall corner (>= 1).

    Returns:
        ``(length, waypoints)``: length in maze units, and waypoints (K, 2), maze units, world
        frame, from ``start_xy`` to ``goal_xy``; ``(math.inf, (0, 2) array)`` when no path exists.
        The length is a hair *below* the true geodesic (by at most about
        ``(pi/2) radius (1 - cos(pi / (4 arc_samples)))`` per wrapped corner, see the module
        docstring), never above it; the waypoints' segments have clearance >= ``radius *
        cos(pi / (4 arc_samples))``, which is slightly less than ``radius``.

    Raises:
        ValueError: if start or goal is closer than ``radius`` to a wall (or outside the map), or
            an argument is malformed.
    """
    walls = _as_walls(walls)
    scale = _check_scale(scale)
    radius = float(radius)
    if not (math.isfinite(radius) and radius > 0):
        raise ValueError(f"radius must be a positive number of maze units, got {radius!r}")
    if isinstance(arc_samples, bool) or int(arc_samples) != arc_samples or arc_samples < 1:
        raise ValueError(f"arc_samples must be a positive integer, got {arc_samples!r}")
    arc_samples = int(arc_samples)
    start = np.asarray(start_xy, dtype=float).reshape(-1)
    goal = np.asarray(goal_xy, dtype=float).reshape(-1)
    for name, pt in (("start", start), ("goal", goal)):
        if pt.shape != (2,) or not np.all(np.isfinite(pt)):
            raise ValueError(f"{name}_xy must be a finite (2,) xy point, got {np.asarray(start_xy if name == 'start' else goal_xy)!r}")

    graph = _graph_for(walls, radius, scale, arc_samples)
    maze = graph.maze
    ends = np.stack([start, goal])
    gap = _clearance(maze, ends, ends, cap=radius)
    for name, pt, g in (("start", start, gap[0]), ("goal", goal, gap[1])):
        if g < radius - _TOL:
            raise ValueError(f"{name} {pt.tolist()} is not clear of the walls: its clearance is {g:.4g} units, "
                             f"less than the robot radius {radius:g} (inside a wall or outside the map is 0)")

    if np.array_equal(start, goal):
        return 0.0, ends.copy()
    straight = float(np.linalg.norm(goal - start))
    # Nothing beats the straight line; when it is clear, the graph is not needed.
    if _clear_segments(maze, start[None], goal[None], graph.need)[0]:
        return straight, ends.copy()

    m = len(graph.xy)
    s_idx, g_idx = m, m + 1
    from_start = graph.connect(start)
    from_goal = graph.connect(goal)
    i = np.concatenate([graph.edges_i, np.full(len(from_start), s_idx), np.full(len(from_goal), g_idx)])
    j = np.concatenate([graph.edges_j, from_start, from_goal])
    nodes = np.concatenate([graph.xy, ends])
    weight = np.linalg.norm(nodes[i] - nodes[j], axis=1)
    # csgraph drops stored zeros as non-edges; a start exactly on a sample must stay connected.
    weight = np.maximum(weight, np.finfo(float).tiny)
    adjacency = coo_matrix((weight, (i, j)), shape=(m + 2, m + 2)).tocsr()
    dist, pred = dijkstra(adjacency, directed=False, indices=s_idx, return_predecessors=True)
    length = float(dist[g_idx])
    if not math.isfinite(length):
        return math.inf, np.zeros((0, 2))
    order = [g_idx]
    while order[-1] != s_idx:
        order.append(int(pred[order[-1]]))
    return length, nodes[order[::-1]].copy()

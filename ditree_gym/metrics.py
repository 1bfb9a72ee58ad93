"""Trajectory metrics as pure functions of executed states.

Besides the paper's length, this module holds the homotopy study's tools (paper, "Within-Class
Fréchet Spread vs. H-Graph Gain"): free-standing obstacles of a maze, one interior anchor point
per obstacle, the h-signature of a trajectory (signed crossings of a ray cast from each anchor),
grouping of a pool into homotopy classes, the discrete Fréchet distance (Eiter & Mannila 1994) and
the within-class Fréchet spread. All coordinates are maze units in the world frame of
:mod:`ditree_gym.envs.maze` (origin at the map centre, x along the columns, y upward).
"""

from __future__ import annotations

from typing import Protocol, Sequence

import numpy as np
from scipy import ndimage


class MazeLike(Protocol):
    """What the obstacle functions read of a maze (a :class:`~ditree_gym.envs.maze.MazeMap` has it):
    metrics sit below envs, which import them, so they name the two members they use, not the class."""

    walls: np.ndarray  # (H, W) bool, True = wall, row 0 at the top

    def cell_to_xy(self, rc) -> np.ndarray: ...  # (row, col) -> (2,) xy, maze units, world


def _as_points(xy, what: str) -> np.ndarray:
    """``xy`` as a float (N, 2) array, or a ValueError naming ``what``."""
    p = np.asarray(xy, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"{what} must have shape (N, 2), got {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError(f"{what} holds non-finite coordinates")
    return p


def path_length(xy) -> float:
    """Sum of xy distances between consecutive states (the paper's length). ``xy``: (T, 2), maze units -> units."""
    p = np.asarray(xy, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"xy must have shape (T, 2), got {p.shape}")
    if len(p) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


# ----- obstacles and anchors -----------------------------------------------------------------
def free_obstacles(walls) -> list[np.ndarray]:
    """The free-standing obstacles of a maze: wall components that do not touch the map border.

    ``walls``: (H, W) bool, True = wall, row 0 at the top (``MazeMap.walls``).

    Components are **4-connected** (cells sharing an edge); 8-connectivity would merge wall cells
    that touch only at a corner into one obstacle. For the ant's disk, which cannot pass through a
    zero-width corner gap, both readings give the same classes: a path that winds around one of
    two corner-touching cells winds around the other as often, so the extra entry repeats the
    first. A component with any cell on the outer ring of the map belongs to the boundary, around
    which no path can wind, so it gets no signature entry.

    Returns one (k, 2) int array of (row, col) cells per obstacle, cells in row-major order,
    obstacles ordered by their smallest (row-major first) cell; [] when there is none.
    """
    grid = np.asarray(walls, dtype=bool)
    if grid.ndim != 2:
        raise ValueError(f"walls must have shape (H, W), got {grid.shape}")
    cross = ndimage.generate_binary_structure(2, 1)  # 4-connectivity: edge neighbours only
    labels, count = ndimage.label(grid, structure=cross)
    if count == 0:
        return []
    border = np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]])
    keep = np.ones(count + 1, dtype=bool)
    keep[0] = False  # label 0 is free space
    keep[border] = False
    cells = np.argwhere(keep[labels])  # row-major, so each group below stays row-major
    lab = labels[cells[:, 0], cells[:, 1]]
    order = np.argsort(lab, kind="stable")
    cells, lab = cells[order], lab[order]
    splits = np.flatnonzero(np.diff(lab)) + 1
    groups = np.split(cells, splits) if len(cells) else []
    # Sort explicitly by first cell rather than relying on the labeller's numbering.
    groups.sort(key=lambda g: (int(g[0, 0]), int(g[0, 1])))
    return [g.astype(np.int64) for g in groups]


def obstacle_anchor(cells, maze: MazeLike) -> np.ndarray:
    """One point strictly inside an obstacle, from which its h-signature ray is cast.

    ``cells``: (k, 2) int (row, col) cells of one obstacle (an entry of :func:`free_obstacles`).
    Returns (2,) xy, maze units, world: the centre of the obstacle's cell nearest (in cell units)
    to the component's centroid. The centroid itself can lie outside a non-convex obstacle (the
    cavity of a U), and a path through the anchor would make its crossing count undefined; a cell
    centre of the component is inside a wall, where no valid path goes. Ties go to the first cell
    in ``cells``' order, so the choice is deterministic.
    """
    rc = np.asarray(cells)
    if rc.ndim != 2 or rc.shape[1] != 2 or len(rc) == 0:
        raise ValueError(f"cells must be a non-empty (k, 2) array of (row, col), got shape {rc.shape}")
    centroid = rc.mean(axis=0)
    nearest = rc[int(np.argmin(((rc - centroid) ** 2).sum(axis=1)))]
    return np.asarray(maze.cell_to_xy(nearest), dtype=float)


def obstacle_anchors(maze: MazeLike) -> np.ndarray:
    """Anchors of all free-standing obstacles of ``maze``, in :func:`free_obstacles` order: (K, 2) xy, maze units, world."""
    anchors = [obstacle_anchor(c, maze) for c in free_obstacles(maze.walls)]
    return np.array(anchors, dtype=float).reshape(-1, 2)


# ----- homotopy classes ----------------------------------------------------------------------
def h_signature(xy, anchors, close_to=None) -> tuple[int, ...]:
    """Signed crossing counts of a path with one fixed +x ray per anchor (the paper's h-signature).

    ``xy``: (T, 2) path, maze units, world. ``anchors``: (K, 2) ray origins, maze units, world
    (one interior point per obstacle, :func:`obstacle_anchors`). ``close_to``: optional (2,) point,
    maze units, world, appended to the path before counting.

    For anchor ``a`` the ray is ``{(x, a_y) : x > a_x}``. A segment crossing it upward (dy > 0,
    counter-clockwise around the anchor) counts +1, downward -1; the entry is the sum over the
    path's segments. Returns a tuple of K Python ints (``()`` for K = 0).

    Why closing: two paths from the same start have equal counts for every anchor iff their
    concatenation (one forward, the other backward) winds zero times around every anchor; that
    holds only for paths with the same end point, so every path is closed to a common point, the
    paper's goal cell centre. Without it, a path ending just above a ray and one ending just below
    it would differ although they are homotopic.

    Ties (half-open rule): a point counts as above the ray's line iff ``y > a_y`` strictly, and a
    segment crosses iff its end points are on different sides by that rule and the crossing has
    ``x > a_x``. A vertex exactly on the ray is thus counted once when the path passes through it
    and zero times when the path touches the ray and turns back; a horizontal run along the ray
    never counts. For any closed path this gives its winding number exactly. A segment crossing the
    line exactly at the anchor (``x == a_x``) is not counted: the count is undefined there, and an
    anchor inside a wall is never reached by a valid path.
    """
    p = _as_points(xy, "xy")
    a = _as_points(anchors, "anchors")
    if close_to is not None:
        end = np.asarray(close_to, dtype=float).reshape(1, 2)
        p = np.concatenate([p, end], axis=0)
    if len(a) == 0:
        return ()
    if len(p) < 2:
        return (0,) * len(a)
    x0, y0 = p[:-1, 0, None], p[:-1, 1, None]  # (S, 1): segment starts
    x1, y1 = p[1:, 0, None], p[1:, 1, None]    # (S, 1): segment ends
    ax, ay = a[None, :, 0], a[None, :, 1]       # (1, K)
    above0, above1 = y0 > ay, y1 > ay           # (S, K)
    straddle = above0 != above1
    dy = y1 - y0
    # y1 != y0 wherever straddle holds; elsewhere divide by 1 to keep the arithmetic warning-free.
    t = (ay - y0) / np.where(straddle, dy, 1.0)
    x_cross = x0 + t * (x1 - x0)
    crosses = straddle & (x_cross > ax)
    signed = np.where(crosses, np.sign(dy), 0.0)  # (S, K): +1 upward (CCW), -1 downward
    return tuple(int(v) for v in signed.sum(axis=0).round().astype(np.int64))


def homotopy_classes(paths: Sequence, anchors, close_to) -> list[list[int]]:
    """Group path indices by equal :func:`h_signature`.

    ``paths``: sequence of (T_i, 2) paths, maze units, world; ``anchors``: (K, 2), maze units,
    world; ``close_to``: (2,) common end point (the goal cell centre), maze units, world, or None.
    Returns a list of classes, each a list of indices in increasing order, the classes ordered by
    their first index. With no anchor every path is in one class.
    """
    groups: dict[tuple[int, ...], list[int]] = {}
    for i, path in enumerate(paths):
        groups.setdefault(h_signature(path, anchors, close_to), []).append(i)
    return list(groups.values())  # dicts keep insertion order: classes come by first index


# ----- discrete Fréchet distance and spread --------------------------------------------------
def discrete_frechet(p, q) -> float:
    """Discrete Fréchet distance (Eiter & Mannila 1994) between two curves given by their vertices.

    ``p``: (n, 2), ``q``: (m, 2), both maze units, world -> maze units. It is the smallest, over
    all monotone couplings of the two vertex sequences (both walkers start at vertex 0, end at
    their last vertex, and each step advances one or both), of the largest distance between
    coupled vertices. Order-aware: a curve and its reverse are generally far apart.

    O(n m) time and O(n + m) memory. The recurrence
    ``c[i, j] = max(d[i, j], min(c[i-1, j], c[i-1, j-1], c[i, j-1]))`` is sequential along a row
    (through ``c[i, j-1]``), but every cell of an anti-diagonal ``i + j = k`` depends only on
    diagonals k-1 and k-2, so the DP walks the n + m - 1 anti-diagonals and handles each with a
    few vectorised numpy operations on slices; the distances of a diagonal are computed as it is
    reached, so no (n, m) matrix is stored. The DP runs on squared distances (max and min commute
    with the monotone square root) and takes one root at the end.
    """
    a, b = _as_points(p, "p"), _as_points(q, "q")
    n, m = len(a), len(b)
    if n == 0 or m == 0:
        raise ValueError("discrete_frechet needs two non-empty curves")
    # With q reversed, diagonal k pairs p[i] with reversed-q index m-1-k+i: both run forward in
    # i, so a diagonal's coordinates are two contiguous slices.
    px, py = np.ascontiguousarray(a[:, 0]), np.ascontiguousarray(a[:, 1])
    rx, ry = np.ascontiguousarray(b[::-1, 0]), np.ascontiguousarray(b[::-1, 1])
    # prev1 / prev2 hold diagonals k-1 and k-2 at slot i + 1 for row i; slot 0 and the rows a
    # diagonal does not reach stay +inf, so a predecessor outside the grid never wins the min.
    prev2 = np.full(n + 1, np.inf)
    prev1 = np.full(n + 1, np.inf)
    cur = np.full(n + 1, np.inf)
    for k in range(n + m - 1):
        lo, hi = max(0, k - m + 1), min(n - 1, k)  # rows i on this diagonal (column j = k - i)
        r0 = m - 1 - k + lo
        dx = px[lo:hi + 1] - rx[r0:r0 + hi - lo + 1]
        dy = py[lo:hi + 1] - ry[r0:r0 + hi - lo + 1]
        d2 = dx * dx + dy * dy
        if k == 0:
            cur[1] = d2[0]
        else:
            # Cell (i, j) sits at slot s = i + 1. Up (i-1, j) and left (i, j-1) are on diagonal
            # k-1 at slots s-1 and s; the diagonal step (i-1, j-1) is on k-2 at slot s-1.
            best = np.minimum(np.minimum(prev1[lo:hi + 1], prev1[lo + 1:hi + 2]), prev2[lo:hi + 1])
            np.maximum(d2, best, out=cur[lo + 1:hi + 2])
        # The buffer last held diagonal k-3 and keeps its values outside slots lo+1..hi+1. None is
        # ever read: diagonals k+1 and k+2 read this buffer at slots >= lo+1 unless lo is 0, and
        # slot 0 is never written; above, they read at most slot hi+2, which no diagonal up to k
        # reaches (hi only grows), so it still holds its initial +inf.
        prev2, prev1, cur = prev1, cur, prev2
    return float(np.sqrt(prev1[n]))


def frechet_spread(paths_xy: Sequence, classes: Sequence[Sequence[int]], best_length: float) -> float | None:
    """Within-class Fréchet spread of a pool (paper, Figure "homotopy_within_class_frechet").

    ``paths_xy``: sequence of (T_i, 2) trajectories, maze units, world. ``classes``: homotopy
    classes as lists of indices into ``paths_xy`` (:func:`homotopy_classes`). ``best_length``: the
    pool's Best ind. length, maze units, > 0.

    For every class with at least two members, the mean of :func:`discrete_frechet` over its
    unordered pairs ``i < j``; each mean divided by ``best_length``; the result is the unweighted
    average of those per-class values (every class counts once, whatever its size or number of
    pairs). Dimensionless. None when no class has two members (the paper excludes such pools).
    """
    if not (np.isfinite(best_length) and best_length > 0):
        raise ValueError(f"best_length must be a positive length, got {best_length!r}")
    per_class = []
    for members in classes:
        idx = list(members)
        if len(idx) < 2:
            continue
        pairs = [discrete_frechet(paths_xy[i], paths_xy[j]) for n_i, i in enumerate(idx) for j in idx[n_i + 1:]]
        per_class.append(float(np.mean(pairs)) / best_length)
    return float(np.mean(per_class)) if per_class else None

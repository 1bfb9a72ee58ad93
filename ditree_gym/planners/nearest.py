"""Nearest tree node in xy: a uniform grid hash, updated per insertion, never rebuilt.

Points live in one growing float64 array (amortised doubling). The hash maps a grid cell of side
``cell`` to the indices of the points in it. A query scans square rings of cells around its own
cell, nearest ring first; after ring ``r`` every unscanned point is at least ``r * cell`` away
(it lies outside the ``(2r+1)^2`` block that holds the query at least that far from its border),
so the search stops as soon as the best distance found is within that. When the rings would visit
more cells than there are points (a far query against a sparse tree), a vectorised scan of all
points is cheaper and the query finishes with it. Both paths rank by squared distance, then index,
so the answer equals a brute-force ``argmin`` exactly, ties included.
"""

from __future__ import annotations

import math

import numpy as np

from ditree_gym.planners.params import NN_CELL


class GridNearest:
    """Incremental nearest-neighbour index over 2-D points. ``add`` returns the point's index."""

    def __init__(self, cell: float = NN_CELL, capacity: int = 1024):
        if not (np.isfinite(cell) and cell > 0):
            raise ValueError(f"cell must be a positive length, got {cell!r}")
        self.cell = float(cell)
        self._xy = np.empty((max(1, int(capacity)), 2))
        self._n = 0
        self._cells: dict[tuple[int, int], list[int]] = {}
        self._retired: set[int] = set()

    def __len__(self) -> int:
        return self._n

    @property
    def points(self) -> np.ndarray:
        """(n, 2) the points added so far (a view)."""
        return self._xy[: self._n]

    def _key(self, x: float, y: float) -> tuple[int, int]:
        return (math.floor(x / self.cell), math.floor(y / self.cell))

    def add(self, xy) -> int:
        x, y = (float(v) for v in np.asarray(xy, dtype=float).reshape(2))
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"point must be finite, got {(x, y)}")
        if self._n == len(self._xy):
            grown = np.empty((2 * len(self._xy), 2))
            grown[: self._n] = self._xy[: self._n]
            self._xy = grown
        i = self._n
        self._xy[i] = (x, y)
        self._n += 1
        self._cells.setdefault(self._key(x, y), []).append(i)
        return i

    def retire(self, i: int) -> None:
        """Take point ``i`` out of :meth:`nearest` (it keeps its index and stays in :attr:`points`;
        :meth:`brute_force` still sees it unless asked not to). At least one point stays active."""
        i = int(i)
        if not 0 <= i < self._n:
            raise IndexError(f"no point {i} in an index of {self._n}")
        if i in self._retired:
            return
        if len(self._retired) + 1 >= self._n:
            raise ValueError("cannot retire the last active point")
        self._retired.add(i)
        self._cells[self._key(*self._xy[i])].remove(i)

    @property
    def retired(self) -> frozenset[int]:
        return frozenset(self._retired)

    def brute_force(self, xy, active_only: bool = False) -> int:
        """Index of the nearest point by a scan of all points (the reference the grid must equal);
        ``active_only``: of the points not retired (what :meth:`nearest` answers)."""
        if self._n == 0:
            raise ValueError("nearest neighbour of an empty index")
        q = np.asarray(xy, dtype=float).reshape(2)
        d = self.points - q
        d2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]
        if active_only and self._retired:
            d2[list(self._retired)] = np.inf
        return int(np.argmin(d2))

    def nearest(self, xy) -> int:
        """Index of the point nearest to ``xy`` (2,) (smallest index among equally near points)."""
        n = self._n
        if n == 0:
            raise ValueError("nearest neighbour of an empty index")
        q = np.asarray(xy, dtype=float).reshape(2)
        cx, cy = self._key(q[0], q[1])
        best_d, best_i = math.inf, -1
        cells, xy_all = self._cells, self._xy
        r = 0
        while True:
            if (2 * r + 1) ** 2 > n:  # rings now cost more than scanning every point
                return self.brute_force(q, active_only=True)
            found: list[int] = []
            if r == 0:
                found.extend(cells.get((cx, cy), ()))
            else:
                for dx in range(-r, r + 1):  # top and bottom rows of the ring
                    found.extend(cells.get((cx + dx, cy - r), ()))
                    found.extend(cells.get((cx + dx, cy + r), ()))
                for dy in range(-r + 1, r):  # left and right columns, corners excluded
                    found.extend(cells.get((cx - r, cy + dy), ()))
                    found.extend(cells.get((cx + r, cy + dy), ()))
            if found:
                idx = np.asarray(found)
                d = xy_all[idx] - q
                d2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]
                k = int(np.lexsort((idx, d2))[0])
                if d2[k] < best_d or (d2[k] == best_d and idx[k] < best_i):
                    best_d, best_i = float(d2[k]), int(idx[k])
            # The unscanned points are at least r * cell away from q (q sits inside the block of rings 0..r).
            reach = r * self.cell
            if best_i >= 0 and best_d < reach * reach:
                return best_i
            r += 1

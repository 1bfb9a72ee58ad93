"""Procedurally generated training mazes, never one of the benchmark's test maps.

The benchmark's 15 scenarios are the test set ("train once, plan anywhere"), so demonstrations
are recorded in mazes made here. Two families cover what the test mazes contain:

- ``"corridors"``: a random spanning-tree maze of 1-cell corridors (like the Rand. Large/XLarge/
  Huge and Race Track maps), with a fraction of extra walls knocked out to make loops;
- ``"blocks"``: an open hall with random rectangular blocks (like Boxes and Shapes).

Every map is closed by walls, its free cells form one connected component, and it differs from
every map in ``envs/mazes/``.
"""

from __future__ import annotations

import functools

import numpy as np

from ditree_gym._resources import data_dir
from ditree_gym.envs.maze import MazeMap

STYLES = ("corridors", "blocks")


@functools.lru_cache(maxsize=1)
def benchmark_maps() -> tuple[np.ndarray, ...]:
    """The benchmark's maze maps (the test set), as (H, W) bool wall grids."""
    return tuple(MazeMap.parse(p).walls for p in sorted((data_dir("envs") / "mazes").glob("*.csv")))


def is_test_map(walls: np.ndarray) -> bool:
    """Whether ``walls`` (H, W) equals one of the benchmark maps (or its transpose or a flip of it)."""
    w = np.asarray(walls, dtype=bool)
    variants = [w, w[::-1], w[:, ::-1], w[::-1, ::-1], w.T, w.T[::-1], w.T[:, ::-1], w.T[::-1, ::-1]]
    return any(v.shape == t.shape and np.array_equal(v, t) for t in benchmark_maps() for v in variants)


def _corridors(rng: np.random.Generator, rows: int, cols: int, loop_fraction: float) -> np.ndarray:
    # Cells at odd (row, col) are rooms of the spanning tree; the cells between two rooms are
    # walls knocked out by a randomised depth-first search.
    walls = np.ones((rows, cols), dtype=bool)
    rooms = [(r, c) for r in range(1, rows - 1, 2) for c in range(1, cols - 1, 2)]
    start = rooms[int(rng.integers(len(rooms)))]
    walls[start] = False
    stack, seen = [start], {start}
    while stack:
        r, c = stack[-1]
        options = [(r + dr, c + dc) for dr, dc in ((-2, 0), (2, 0), (0, -2), (0, 2))
                   if 0 < r + dr < rows - 1 and 0 < c + dc < cols - 1 and (r + dr, c + dc) not in seen]
        if not options:
            stack.pop()
            continue
        nr, nc = options[int(rng.integers(len(options)))]
        walls[(r + nr) // 2, (c + nc) // 2] = False
        walls[nr, nc] = False
        seen.add((nr, nc))
        stack.append((nr, nc))
    # Knock out interior walls between two free cells to create loops (alternative routes).
    candidates = [(r, c) for r in range(1, rows - 1) for c in range(1, cols - 1) if walls[r, c]
                  and ((not walls[r - 1, c] and not walls[r + 1, c]) or (not walls[r, c - 1] and not walls[r, c + 1]))]
    if candidates:
        k = int(round(loop_fraction * len(candidates)))
        for i in rng.permutation(len(candidates))[:k]:
            walls[candidates[i]] = False
    return walls


def _blocks(rng: np.random.Generator, rows: int, cols: int, density: float) -> np.ndarray:
    walls = np.zeros((rows, cols), dtype=bool)
    walls[[0, -1], :] = True
    walls[:, [0, -1]] = True
    interior = (rows - 2) * (cols - 2)
    for _ in range(50 * interior):  # attempts; a block that would cut the hall in two is undone
        if walls[1:-1, 1:-1].sum() >= density * interior:
            break
        h, w = int(rng.integers(1, 4)), int(rng.integers(1, 4))
        r, c = int(rng.integers(1, rows - h)), int(rng.integers(1, cols - w))
        before = walls[r:r + h, c:c + w].copy()
        walls[r:r + h, c:c + w] = True
        if _components(walls) != 1:
            walls[r:r + h, c:c + w] = before
    return walls


def _label_free(walls: np.ndarray) -> tuple[np.ndarray, list[int]]:
    """4-connected components of the free cells: a label grid (0 = wall) and each label's size."""
    free = ~walls
    label = np.zeros(walls.shape, dtype=np.int64)
    sizes = [0]
    for seed in zip(*np.nonzero(free)):
        if label[seed]:
            continue
        sizes.append(0)
        stack = [seed]
        label[seed] = len(sizes) - 1
        while stack:
            r, c = stack.pop()
            sizes[-1] += 1
            for nr, nc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
                if free[nr, nc] and not label[nr, nc]:
                    label[nr, nc] = len(sizes) - 1
                    stack.append((nr, nc))
    return label, sizes


def _components(walls: np.ndarray) -> int:
    return len(_label_free(walls)[1]) - 1


def _largest_component(walls: np.ndarray) -> np.ndarray:
    """Fill every free cell that is not in the largest 4-connected free component."""
    label, sizes = _label_free(walls)
    return walls | (label != int(np.argmax(sizes)))


def generate_maze(
    rng: np.random.Generator,
    rows: int,
    cols: int,
    style: str = "corridors",
    loop_fraction: float = 0.15,
    block_density: float = 0.2,
) -> np.ndarray:
    """A random training maze: (rows, cols) uint8, 1 = wall, row 0 at the top, closed and connected.

    ``style``: ``"corridors"`` (``loop_fraction`` of the knockable walls removed) or ``"blocks"``
    (``block_density`` = fraction of interior cells covered by blocks). Redraws until the map is
    none of the test maps.
    """
    if style not in STYLES:
        raise ValueError(f"style must be one of {STYLES}, got {style!r}")
    if rows < 5 or cols < 5:
        raise ValueError(f"a maze needs at least 5 x 5 cells, got {rows} x {cols}")
    if not 0.0 <= loop_fraction <= 1.0 or not 0.0 <= block_density < 0.8:
        raise ValueError(f"loop_fraction must be in [0, 1] and block_density in [0, 0.8), got {loop_fraction}, {block_density}")
    for _ in range(100):
        walls = _corridors(rng, rows, cols, loop_fraction) if style == "corridors" else _blocks(rng, rows, cols, block_density)
        walls = _largest_component(walls)
        if (~walls).sum() >= 2 and not is_test_map(walls):
            return walls.astype(np.uint8)
    raise RuntimeError(f"could not draw a {rows} x {cols} {style} maze that is not a test map")


def sample_maze_spec(rng: np.random.Generator) -> dict:
    """Random generator arguments spanning the test mazes' sizes (6 to 31 cells a side) and densities."""
    style = STYLES[int(rng.integers(len(STYLES)))]
    if style == "corridors":
        # Odd sizes keep the spanning tree's rooms on odd cells with walls on the border.
        rows, cols = (int(2 * rng.integers(3, 12) + 1) for _ in range(2))
        return {"rows": rows, "cols": cols, "style": style, "loop_fraction": float(rng.uniform(0.0, 0.35))}
    rows, cols = (int(rng.integers(8, 26)) for _ in range(2))
    return {"rows": rows, "cols": cols, "style": style, "block_density": float(rng.uniform(0.05, 0.3))}

"""Maze navigation with the locomotion expert: breadth-first cell routes followed by pure pursuit.

D4RL's AntMaze data was made so: a shortest route over free cells, its cell centres (jittered)
as waypoints, and a goal-reaching policy walking to the current waypoint. Our Ant must keep its
1.2-unit collision disk off the walls, which leaves its centre only 0.8 units of play on either
side of a 4-unit corridor's centre line, so the route is followed more tightly:

1. the cell route is string-pulled: each waypoint is joined to the farthest later one that is
   visible with ``line_margin`` of clearance to spare, so open halls are crossed in straight
   lines rather than along a staircase of cell centres;
2. the policy is steered to a *carrot* ``carrot_distance`` ahead of the robot's projection on
   that polyline (pure pursuit), which pulls it back onto the line after every sway instead of
   letting it drift towards a far waypoint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ditree_gym.envs.geodesic import segment_clearance
from ditree_gym.envs.maze import Cell, MazeMap
from ditree_gym.params import COLLISION_RADIUS


@dataclass(frozen=True)
class NavigatorConfig:
    """Tuning constants of the navigator, each with its reason."""

    #: Uniform jitter of each cell-centre waypoint, units per axis. D4RL jitters up to a quarter
    #: cell (1 unit); a corridor leaves the 1.2 disk 0.8 units of play, so we stay well inside it.
    waypoint_jitter: float = 0.3
    #: A shortcut between waypoints must keep this much more than the collision radius from every
    #: wall: the ant sways about 0.2-0.3 units sideways while walking and turns wide.
    line_margin: float = 0.6
    #: Pure-pursuit look-ahead along the route, units. Short, so that every sway is corrected at
    #: once: on 30 random-maze navigations ending at the first disk collision (no action noise,
    #: yaw 0) 0.5 / 0.8 / 2.5 reached 22 / 25 / 11 goals; longer look-aheads also walk faster and
    #: cut corners.
    carrot_distance: float = 0.8
    #: Unsticking: the deterministic expert has rest points (measured: 2 of 100 noise-free
    #: navigations froze, all velocities ~1e-8, beside a carrot 0.8 units away; with the action
    #: noise none did). When the torso has moved less than ``stall_distance`` units over
    #: ``stall_steps`` steps, the action noise is applied for ``stall_steps`` steps even when the
    #: caller asked for none. (Lengthening the look-ahead instead made the ant flip.)
    stall_steps: int = 20
    stall_distance: float = 0.05
    #: Probability, per planned route, of a detour through a random free cell near the route, so
    #: that demonstrations also turn back, hug walls and recover (D4RL's "diverse" data).
    detour_prob: float = 0.3
    #: Gaussian action noise, clipped to the action bounds. D4RL used 0.2; with our expert 0.2
    #: flipped the ant in 4 of 40 random-maze navigations and 0.1 in none of 40, so 0.1.
    action_noise: float = 0.1


class MazeNavigator:
    """Drives a goal-reaching policy through ``maze`` to a goal cell, one action at a time.

    ``policy`` needs ``act(qpos (15,), qvel (14,), target_xy (2,)) -> action (8,)`` (e.g.
    :class:`ditree_gym.expert.ExpertPolicy`); ``rng`` seeds jitter, detours and action noise.
    """

    def __init__(self, maze: MazeMap, policy, rng: np.random.Generator, config: NavigatorConfig = NavigatorConfig(),
                 collision_radius: float = COLLISION_RADIUS):
        self.maze, self.policy, self.rng, self.config = maze, policy, rng, config
        self.collision_radius = collision_radius
        self.route = np.empty((0, 2))
        self._segment = 0
        self._target = np.zeros(2)
        self._recent: list[np.ndarray] = []  # torso xy of the last stall_steps + 1 steps
        self._kick = 0  # steps left with action noise forced on

    # ----- route -------------------------------------------------------------------------------
    def plan(self, xy, goal_cell: Cell) -> np.ndarray:
        """Route from ``xy`` (2,), world, to the centre of ``goal_cell``: the polyline (K, 2), world, starting at ``xy``."""
        maze, cfg = self.maze, self.config
        xy = np.asarray(xy, dtype=float)
        start_cell = tuple(int(v) for v in maze.xy_to_cell(xy))
        cells = maze.shortest_cell_path(start_cell, goal_cell)
        if cells is None:
            raise ValueError(f"goal cell {goal_cell} cannot be reached from {start_cell}")
        if self.rng.random() < cfg.detour_prob and len(cells) > 2:
            # Go to a random free cell within two cells of a random route cell, then on to the goal.
            pivot = cells[int(self.rng.integers(1, len(cells) - 1))]
            near = [tuple(c) for c in maze.free_cells() if abs(c[0] - pivot[0]) + abs(c[1] - pivot[1]) <= 2]
            detour = near[int(self.rng.integers(len(near)))]
            there, back = maze.shortest_cell_path(start_cell, detour), maze.shortest_cell_path(detour, goal_cell)
            if there is not None and back is not None:  # a free pocket walled off from the route is skipped
                cells = there + back[1:]
        points = maze.cell_to_xy(np.array(cells[1:], dtype=float).reshape(-1, 2))
        points[:-1] += self.rng.uniform(-cfg.waypoint_jitter, cfg.waypoint_jitter, size=points[:-1].shape)
        self.route = self._string_pull(np.vstack([xy, points]))
        self._segment = 0
        self._target = self.route[min(1, len(self.route) - 1)]
        return self.route.copy()

    def _string_pull(self, points: np.ndarray) -> np.ndarray:
        keep, i, last = [0], 0, len(points) - 1
        need = self.collision_radius + self.config.line_margin
        while i < last:
            later = np.arange(i + 1, last + 1)
            clear = segment_clearance(self.maze.walls, np.repeat(points[i][None], len(later), 0), points[later],
                                      scale=self.maze.scale) >= need
            # The next waypoint is always kept, even if the line to it is tight (the cell route is
            # feasible for the disk); farther ones only when visible with the margin.
            j = int(later[np.flatnonzero(clear)[-1]]) if clear.any() and clear[0] else i + 1
            keep.append(j)
            i = j
        return points[keep]

    @property
    def target(self) -> np.ndarray:
        """(2,) the point currently steered to, world."""
        return self._target

    def _carrot(self, xy: np.ndarray) -> np.ndarray:
        route = self.route
        if len(route) == 1:
            return route[0]
        # Project onto the current or a later segment (never back), then walk ahead along the route.
        # Ties go to the later segment: a detour into a dead end returns along the same line, and
        # keeping the earlier segment there would hold the carrot beside the robot for ever.
        best, best_d, best_t = self._segment, np.inf, 0.0
        for k in range(self._segment, min(self._segment + 3, len(route) - 1)):
            a, b = route[k], route[k + 1]
            ab = b - a
            t = float(np.clip(np.dot(xy - a, ab) / max(np.dot(ab, ab), 1e-12), 0.0, 1.0))
            d = float(np.linalg.norm(a + t * ab - xy))
            if d <= best_d + 1e-6:
                best, best_d, best_t = k, d, t
        self._segment = best
        left = self.config.carrot_distance
        k, point = best, route[best] + best_t * (route[best + 1] - route[best])
        while k < len(route) - 1:
            step = np.linalg.norm(route[k + 1] - point)
            if step >= left:
                return point + (route[k + 1] - point) * (left / max(step, 1e-12))
            left -= step
            k, point = k + 1, route[k + 1]
        return route[-1]

    def act(self, qpos, qvel, noise: bool = True) -> np.ndarray:
        """Action (8,) in [-1, 1] for the state ``qpos`` (15,), ``qvel`` (14,)."""
        if not len(self.route):
            raise RuntimeError("no route: call plan() first")
        cfg = self.config
        xy = np.asarray(qpos[:2], dtype=float)
        self._target = self._carrot(xy)
        self._recent = (self._recent + [xy])[-(cfg.stall_steps + 1):]
        if self._kick > 0:
            self._kick -= 1
        elif len(self._recent) > cfg.stall_steps and np.linalg.norm(self._recent[-1] - self._recent[0]) < cfg.stall_distance:
            self._kick = cfg.stall_steps
        action = np.asarray(self.policy.act(qpos, qvel, self._target), dtype=np.float64)
        if (noise or self._kick > 0) and cfg.action_noise > 0:
            action = action + self.rng.normal(0.0, self.config.action_noise, size=action.shape)
        return np.clip(action, -1.0, 1.0)

"""Route tracking: the closed-loop controllers behind H-Graph's bridges and the shortcut.

A :class:`Tracker` drives a robot along an xy route through its true dynamics. Each robot has its
own controller; what they share is here: :class:`PurePursuitTracker`, the attempt loop of a
controller steered to a carrot ahead on the route (a robot's tracker fills in :meth:`~PurePursuitTracker.control`:
the Ant's shipped expert, :class:`~ditree_gym.robots.ant.ExpertTracker`), :class:`RouteFollower`
(arc length along a polyline, monotone projection) and :func:`carrot_off_walls` (the carrot held
off the walls), pure functions of their inputs.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, Protocol

import numpy as np

from ditree_gym.envs.dynamics import Propagation

if TYPE_CHECKING:
    from ditree_gym.envs.maze import MazeMap
    from ditree_gym.robots.base import Robot


class RouteFollower:
    """Arc-length geometry of an xy polyline ``route_xy`` (K, 2): points along it and monotone projection.

    Projection searches only a window around the previous progress (``back`` units behind,
    ``ahead`` units ahead), so a route that loops back near itself is followed in order.
    """

    def __init__(self, route_xy, back: float = 0.25, ahead: float = 1.5):
        pts = np.asarray(route_xy, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 1:
            raise ValueError(f"route_xy must have shape (K, 2) with K >= 1, got {pts.shape}")
        self.points = pts
        self.seg = np.diff(pts, axis=0)
        self.seg_len = np.linalg.norm(self.seg, axis=1)
        self.arc = np.concatenate([[0.0], np.cumsum(self.seg_len)])
        self.back, self.ahead = float(back), float(ahead)

    @property
    def total(self) -> float:
        return float(self.arc[-1])

    def point_at(self, s: float) -> np.ndarray:
        """(2,) the point at arc length ``s`` (clipped to the route)."""
        if len(self.points) == 1:
            return self.points[0].copy()
        s = min(max(float(s), 0.0), self.total)
        k = int(np.clip(np.searchsorted(self.arc, s, side="right") - 1, 0, len(self.seg) - 1))
        t = (s - self.arc[k]) / self.seg_len[k] if self.seg_len[k] > 0 else 0.0
        return self.points[k] + min(t, 1.0) * self.seg[k]

    def project(self, xy, progress: float | None = None) -> tuple[float, float]:
        """(progress, deviation): arc length of ``xy``'s projection (never below ``progress``) and its distance to it."""
        xy = np.asarray(xy, dtype=np.float64)
        if len(self.points) == 1:
            return 0.0, float(np.linalg.norm(xy - self.points[0]))
        lo = 0.0 if progress is None else progress - self.back
        hi = self.ahead if progress is None else progress + self.ahead
        k0 = int(np.clip(np.searchsorted(self.arc, lo, side="right") - 1, 0, len(self.seg) - 1))
        k1 = int(np.clip(np.searchsorted(self.arc, hi, side="left"), k0, len(self.seg) - 1))
        a, ab, ln = self.points[k0 : k1 + 1], self.seg[k0 : k1 + 1], self.seg_len[k0 : k1 + 1]
        t = np.clip(np.einsum("ij,ij->i", xy - a, ab) / np.maximum(ln * ln, 1e-24), 0.0, 1.0)
        d = np.linalg.norm(a + t[:, None] * ab - xy, axis=1)
        j = len(d) - 1 - int(np.argmin(d[::-1]))  # ties go to the later segment
        s = float(self.arc[k0 + j] + t[j] * ln[j])
        return (s if progress is None else max(s, progress)), float(d[j])

    def trace(self, start_xy, xy_seq) -> tuple[np.ndarray, np.ndarray]:
        """Progress and deviation of each point of ``xy_seq`` (n, 2), projected in order from ``start_xy``."""
        progress, _ = self.project(start_xy)
        prog, dev = np.empty(len(xy_seq)), np.empty(len(xy_seq))
        for i, p in enumerate(np.asarray(xy_seq, dtype=np.float64)):
            progress, dev[i] = self.project(p, progress)
            prog[i] = progress
        return prog, dev


class Tracker(Protocol):
    """A closed-loop controller that follows an xy route through a robot's true dynamics.

    ``track`` starts from ``state`` (S,), follows ``route_xy`` (K, 2), maze units, world (its start
    lies near the robot), and stops at the first of: progress along the route past
    ``route_xy[stop_index]`` (the end of the route when None), the goal region, a collision or
    flip, ``max_steps`` steps; it may also stop early once the distance to the route exceeds
    ``max_deviation[t]`` at step ``t`` (an array of ``max_steps`` tolerances, or None). It returns a
    :class:`~ditree_gym.envs.dynamics.Propagation` of the executed steps (the state after each
    action, the start excluded; ``status`` ``"running"`` unless goal/collision/flip ended it).
    Every step must come from ``robot.propagate`` so that the actions replay exactly.
    ``warm_up()`` (optional) loads what the tracker needs once (a model), so that callers can
    keep that one-off cost out of their timings.
    """

    def track(self, state, route_xy, robot: "Robot", max_steps: int, rng: np.random.Generator, *,
              stop_index: int | None = None, max_deviation: np.ndarray | None = None) -> Propagation: ...


def carrot_off_walls(carrot: np.ndarray, maze: "MazeMap", radius: float, margin: float | None) -> np.ndarray:
    """(2,) ``carrot`` (maze units, world) moved up the wall-clearance gradient of ``maze`` until its
    clearance reaches ``radius`` (the collision disk) plus ``margin``, or the gradient vanishes (a
    corridor's centre line); at most three steps, each of the clearance still missing. ``margin``
    None: unchanged."""
    if margin is None:
        return carrot
    want = radius + margin
    h = 0.05
    offsets = np.array([[0.0, 0.0], [h, 0.0], [-h, 0.0], [0.0, h], [0.0, -h]])
    c = np.asarray(carrot, dtype=np.float64)
    for _ in range(3):
        cl = maze.disk_clearance(c + offsets, want + 1.0)
        if cl[0] >= want:
            break
        grad = np.array([cl[1] - cl[2], cl[3] - cl[4]]) / (2 * h)
        norm = float(np.linalg.norm(grad))
        if norm < 1e-6:
            break
        c = c + (want - cl[0]) * grad / norm
    return c


def check_wall_margins(wall_margins) -> tuple:
    """``wall_margins`` (a tracker's attempts: margins in units, or None for the carrot on the route)
    as a tuple of floats and Nones, or a ValueError."""
    margins = tuple(wall_margins)
    if not margins or any(m is not None and (isinstance(m, bool) or not isinstance(m, (int, float))
                                             or not 0 <= m < math.inf) for m in margins):
        raise ValueError(f"wall_margins must be a non-empty sequence of non-negative numbers of units or None, "
                         f"got {wall_margins!r}")
    return tuple(None if m is None else float(m) for m in margins)


class PurePursuitTracker(ABC):
    """A :class:`Tracker` that steers a robot to a carrot ``lookahead`` units ahead on the route
    (pure pursuit); a subclass says how the robot is driven toward the carrot (:meth:`control`).

    ``wall_margins``: the attempts, in order. Each is a margin (units) by which a carrot closer to
    the walls than the collision disk plus that margin is moved away from them, as far as the
    corridor allows (:func:`carrot_off_walls`), or None for a carrot on the route. The first attempt
    that follows the route to its end (or into the goal region) without a collision, a flip or
    straying is returned, else the last; each starts from the given state again. Counter:
    ``attempts`` (attempts simulated).
    """

    def __init__(self, lookahead: float, wall_margins: tuple):
        self.lookahead = float(lookahead)
        self.wall_margins = check_wall_margins(wall_margins)
        self.attempts = 0

    @abstractmethod
    def control(self, state: np.ndarray, carrot: np.ndarray, robot: "Robot", rng: np.random.Generator) -> np.ndarray:
        """The action (A,) that drives ``robot`` from ``state`` (S,) toward ``carrot`` (2,), maze units, world."""

    def start_attempt(self) -> None:
        """Reset what :meth:`control` keeps between the steps of one attempt (nothing by default)."""

    def track(self, state, route_xy, robot: "Robot", max_steps: int, rng: np.random.Generator, *,
              stop_index: int | None = None, max_deviation: np.ndarray | None = None) -> Propagation:
        follower = RouteFollower(route_xy)
        stop_s = follower.total if stop_index is None else float(follower.arc[stop_index])
        s0 = robot.check_state(state)
        for margin in self.wall_margins:
            prop, followed = self._attempt(s0, follower, stop_s, margin, robot, max_steps, rng, max_deviation)
            if followed:
                break
        return prop

    def _attempt(self, s, follower: RouteFollower, stop_s: float, margin, robot: "Robot", max_steps: int,
                 rng: np.random.Generator, max_deviation) -> tuple[Propagation, bool]:
        """One attempt with the carrot held ``margin`` off the walls; (its steps, whether it followed the route)."""
        self.attempts += 1
        self.start_attempt()
        layout = robot.layout
        progress, _ = follower.project(layout.xy(s))
        states, acts = [], []
        status, event, strayed = "running", -1, False
        for t in range(int(max_steps)):
            if progress >= stop_s:
                break
            carrot = carrot_off_walls(follower.point_at(progress + self.lookahead), robot.maze, robot.collision_radius,
                                      margin)
            action = self.control(s, carrot, robot, rng)
            prop = robot.propagate(s, action[None], stop_at_goal=True)
            s = prop.snapshots[-1]
            states.append(s)
            acts.append(prop.actions[-1])
            if prop.status != "running":
                status, event = prop.status, len(states) - 1
                break
            progress, dev = follower.project(layout.xy(s), progress)
            if max_deviation is not None and dev > max_deviation[t]:
                strayed = True
                break
        followed = status == "goal" or (status == "running" and not strayed and progress >= stop_s)
        return (Propagation(np.array(states).reshape(-1, layout.size), np.array(acts).reshape(-1, robot.action_dim),
                            status, event, layout), followed)

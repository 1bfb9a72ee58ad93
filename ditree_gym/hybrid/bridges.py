"""Kinodynamic bridges: execute a fused route through the true dynamics, re-tracking after each bridge.

Two states within delta in xy still differ in joint angles and velocities, so the remainder of
candidate B cannot be replayed from a state of candidate A. :class:`KinodynamicVerifier` therefore
*executes* the route that the H-Graph proposes, from the start, in the wall-free propagation model
(exact for valid states, see :mod:`ditree_gym.envs.dynamics`):

1. on the first segment (candidate A from the start to the first bridge) it replays A's own
   actions; dynamics are deterministic, so the states are A's recorded states, bit for bit;
2. after a bridge the state is not B's, so a closed-loop :class:`Tracker` drives the robot along
   B's xy route from the bridge's target state to the next bridge's source (or into the goal
   region), with a pure-pursuit look-ahead that already reaches into the next segment;
3. the bridge *and the tracking after it* fail when the robot collides or flips (checked at every
   physics sub-step), strays from the route by more than ``bridge_drift_tolerance`` within the
   first ``bridge_steps`` steps (the bridge local planner's budget, 10 % of an edge's) or by more
   than ``drift_tolerance`` after that, or does not reach the end of the segment within its step
   budget. The verdict names that bridge; the H-Graph removes it and searches again.

The simulated prefix of every route is cached by its sequence of segments, so a re-search that
keeps a verified prefix continues from where that prefix ended instead of simulating it again.
Reaching the goal region earlier than the route's end is a success (the route is cut there).

The tracker is pluggable (:class:`Tracker`); the default :class:`ExpertTracker` is the shipped
goal-reaching expert steered to a carrot on the route, as :class:`~ditree_gym.datasets.navigator.MazeNavigator`
does; a learned sampler can take its place.
"""

from __future__ import annotations

import functools
import math
from collections import deque
from dataclasses import dataclass
from typing import Protocol, Sequence

import numpy as np

from ditree_gym.envs.dynamics import ACTION_DIM, AntDynamics, Propagation
from ditree_gym.envs.validity import StateValidity
from ditree_gym.hybrid.graph import FusedRoute, Verdict
from ditree_gym.hybrid.params import (BRIDGE_DRIFT_TOLERANCE, DRIFT_TOLERANCE, MIN_TRACK_SPEED, STALL_DISTANCE,
                                      STALL_NOISE, STALL_STEPS, TRACK_GRACE_STEPS, TRACK_LOOKAHEAD, TRACK_WALL_MARGINS,
                                      VERIFIER_WALL_MARGINS)
from ditree_gym.params import CONTROL_DT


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
    """A closed-loop controller that follows an xy route through the true dynamics.

    ``track`` starts from ``snapshot`` (S,), follows ``route_xy`` (K, 2) (its start lies near the
    robot), and stops at the first of: progress along the route past ``route_xy[stop_index]``
    (the end of the route when None), the goal region, a collision or flip, ``max_steps`` steps;
    it may also stop early once the distance to the route exceeds ``max_deviation[t]`` at step
    ``t`` (an array of ``max_steps`` tolerances, or None). It returns a
    :class:`~ditree_gym.envs.dynamics.Propagation` of the executed steps (``snapshots`` after each
    action, the start excluded; ``status`` ``"running"`` unless goal/collision/flip ended it).
    Every step must come from ``dynamics.propagate`` so that the actions replay exactly.
    """

    def track(self, snapshot, route_xy, dynamics: AntDynamics, validity: StateValidity, max_steps: int,
              rng: np.random.Generator, *, stop_index: int | None = None,
              max_deviation: np.ndarray | None = None) -> Propagation: ...


@functools.lru_cache(maxsize=1)
def _shipped_expert():
    """The shipped expert in portable numerics (post-processing revision 3): a fused or shortcut
    trajectory is then the same on every machine, as a portable plan is (docs/reproduction.md)."""
    from ditree_gym.expert.policy import ExpertPolicy

    return ExpertPolicy.load(numerics="portable")


class ExpertTracker:
    """The goal-reaching expert steered to a carrot ``lookahead`` units ahead on the route (pure pursuit).

    ``policy``: anything with ``act(qpos (15,), qvel (14,), target_xy (2,)) -> action (8,)``
    (default: the shipped :class:`~ditree_gym.expert.ExpertPolicy`, loaded on first use). The
    expert is deterministic; when it stalls (moved less than ``stall_distance`` in ``stall_steps``
    steps) Gaussian action noise of ``stall_noise`` is added for ``stall_steps`` steps.

    ``wall_margins``: the attempts, in order. Each is a margin (units) by which a carrot closer to
    the walls than the collision disk plus that margin is moved away from them, as far as the
    corridor allows, or None for a carrot on the route. The first attempt that follows the route
    to its end (or into the goal region) without a collision, a flip or straying is returned, else
    the last; each starts from ``snapshot`` again. The default, route first and then held off the
    walls, is explained by ``TRACK_WALL_MARGINS`` in :mod:`ditree_gym.hybrid.params`.
    Counter: ``attempts`` (tracking attempts simulated).
    """

    def __init__(self, policy=None, lookahead: float = TRACK_LOOKAHEAD, stall_steps: int = STALL_STEPS,
                 stall_distance: float = STALL_DISTANCE, stall_noise: float = STALL_NOISE,
                 wall_margins: tuple = TRACK_WALL_MARGINS):
        self._policy = policy
        self.lookahead = float(lookahead)
        self.stall_steps, self.stall_distance, self.stall_noise = int(stall_steps), float(stall_distance), float(stall_noise)
        margins = tuple(wall_margins)
        if not margins or any(m is not None and (isinstance(m, bool) or not isinstance(m, (int, float))
                                                 or not 0 <= m < math.inf) for m in margins):
            raise ValueError(f"wall_margins must be a non-empty sequence of non-negative numbers of units or None, "
                             f"got {wall_margins!r}")
        self.wall_margins = tuple(None if m is None else float(m) for m in margins)
        self.attempts = 0

    @property
    def policy(self):
        if self._policy is None:
            self._policy = _shipped_expert()
        return self._policy

    @staticmethod
    def off_walls(carrot: np.ndarray, validity: StateValidity, margin: float | None) -> np.ndarray:
        """(2,) ``carrot`` (maze units, world) moved up the wall-clearance gradient until its clearance
        reaches the collision radius plus ``margin``, or the gradient vanishes (a corridor's centre
        line); at most three steps, each of the clearance still missing. ``margin`` None: unchanged."""
        if margin is None:
            return carrot
        want = validity.collision_radius + margin
        h = 0.05
        offsets = np.array([[0.0, 0.0], [h, 0.0], [-h, 0.0], [0.0, h], [0.0, -h]])
        c = np.asarray(carrot, dtype=np.float64)
        for _ in range(3):
            cl = validity.maze.disk_clearance(c + offsets, want + 1.0)
            if cl[0] >= want:
                break
            grad = np.array([cl[1] - cl[2], cl[3] - cl[4]]) / (2 * h)
            norm = float(np.linalg.norm(grad))
            if norm < 1e-6:
                break
            c = c + (want - cl[0]) * grad / norm
        return c

    def track(self, snapshot, route_xy, dynamics: AntDynamics, validity: StateValidity, max_steps: int,
              rng: np.random.Generator, *, stop_index: int | None = None,
              max_deviation: np.ndarray | None = None) -> Propagation:
        follower = RouteFollower(route_xy)
        stop_s = follower.total if stop_index is None else float(follower.arc[stop_index])
        s0 = dynamics.check_snapshot(snapshot)
        for margin in self.wall_margins:
            prop, followed = self._attempt(s0, follower, stop_s, margin, dynamics, validity, max_steps, rng, max_deviation)
            if followed:
                break
        return prop

    def _attempt(self, s, follower: RouteFollower, stop_s: float, margin, dynamics: AntDynamics,
                 validity: StateValidity, max_steps: int, rng: np.random.Generator,
                 max_deviation) -> tuple[Propagation, bool]:
        """One tracking attempt with the carrot held ``margin`` off the walls; (its steps, whether it followed the route)."""
        self.attempts += 1
        layout = dynamics.layout
        progress, _ = follower.project(layout.xy(s))
        snaps, acts = [], []
        status, event, strayed = "running", -1, False
        recent: deque = deque(maxlen=self.stall_steps + 1)
        kick = 0
        policy = self.policy
        for t in range(int(max_steps)):
            if progress >= stop_s:
                break
            xy = layout.xy(s)
            carrot = self.off_walls(follower.point_at(progress + self.lookahead), validity, margin)
            action = np.asarray(policy.act(s[layout.qpos], s[layout.qvel], carrot), dtype=np.float64)
            recent.append(np.array(xy))
            if kick > 0:
                kick -= 1
            elif len(recent) > self.stall_steps and np.linalg.norm(recent[-1] - recent[0]) < self.stall_distance:
                kick = self.stall_steps
            if kick > 0 and self.stall_noise > 0:
                action = np.clip(action + rng.normal(0.0, self.stall_noise, size=action.shape), -1.0, 1.0)
            prop = dynamics.propagate(s, action[None], validity, stop_at_goal=True)
            s = prop.snapshots[-1]
            snaps.append(s)
            acts.append(prop.actions[-1])
            if prop.status != "running":
                status, event = prop.status, len(snaps) - 1
                break
            progress, dev = follower.project(layout.xy(s), progress)
            if max_deviation is not None and dev > max_deviation[t]:
                strayed = True
                break
        followed = status == "goal" or (status == "running" and not strayed and progress >= stop_s)
        return (Propagation(np.array(snaps).reshape(-1, layout.size), np.array(acts).reshape(-1, ACTION_DIM),
                            status, event, layout), followed)


@dataclass
class _Executed:
    """One executed segment of a route (cached): actions, the states after them, how it ended."""

    actions: np.ndarray
    snapshots: np.ndarray  # (n, S) states after each action
    end: np.ndarray  # (S,) the state it ended in
    goal: bool
    failed: bool = False
    reason: str = ""
    simulated: bool = True


@dataclass
class ExecutedRoute:
    """A route executed through the true dynamics from the start into the goal region.

    ``actions`` (T, 8), ``snapshots`` (T + 1, S) (start first), ``segment_steps``: steps executed on
    each segment (the last segment may end early, in the goal region), ``segments_used``: how many
    of the route's segments were executed before the goal was reached.
    """

    actions: np.ndarray
    snapshots: np.ndarray
    segment_steps: list[int]
    segments_used: int


class KinodynamicVerifier:
    """Verifies H-Graph routes by executing them (see the module docstring); a :class:`~ditree_gym.hybrid.graph.RouteVerifier`.

    ``candidates``: the pool's successful candidates (objects with ``actions``, ``snapshots``,
    ``xy``), in the H-Graph's order; ``validity``: collision/flip/goal tests of the scenario;
    ``tracker``: a :class:`Tracker` (default: an :class:`ExpertTracker` with the carrot on the route,
    ``VERIFIER_WALL_MARGINS``); ``bridge_steps``: the bridge
    local planner's budget in steps; tolerances and budgets as in :mod:`ditree_gym.hybrid.params`.
    Counters: ``simulated_steps`` (env steps simulated), ``cache_hits`` (segments reused).
    """

    def __init__(self, candidates: Sequence, validity: StateValidity, *, bridge_steps: int,
                 tracker: Tracker | None = None, dynamics: AntDynamics | None = None,
                 drift_tolerance: float = DRIFT_TOLERANCE, bridge_drift_tolerance: float = BRIDGE_DRIFT_TOLERANCE,
                 min_track_speed: float = MIN_TRACK_SPEED, grace_steps: int = TRACK_GRACE_STEPS,
                 lookahead_extension: float = 2 * TRACK_LOOKAHEAD, seed: int = 0):
        if bridge_steps < 1:
            raise ValueError(f"bridge_steps must be at least 1, got {bridge_steps}")
        if not (0 < drift_tolerance <= bridge_drift_tolerance):
            raise ValueError(f"need 0 < drift_tolerance <= bridge_drift_tolerance, "
                             f"got {drift_tolerance} and {bridge_drift_tolerance}")
        if min_track_speed <= 0:
            raise ValueError(f"min_track_speed must be positive, got {min_track_speed}")
        self.candidates = list(candidates)
        self.validity = validity
        self.tracker = tracker if tracker is not None else ExpertTracker(wall_margins=VERIFIER_WALL_MARGINS)
        self.dynamics = dynamics if dynamics is not None else AntDynamics()
        self.bridge_steps = int(bridge_steps)
        self.drift_tolerance, self.bridge_drift_tolerance = float(drift_tolerance), float(bridge_drift_tolerance)
        self.min_track_speed, self.grace_steps = float(min_track_speed), int(grace_steps)
        self.lookahead_extension = float(lookahead_extension)
        self.rng = np.random.default_rng(seed)
        self._cache: dict[tuple, _Executed] = {}
        self.simulated_steps = 0
        self.cache_hits = 0

    # ----- the verifier ---------------------------------------------------------------------------
    def __call__(self, route: FusedRoute) -> Verdict:
        key: tuple = ()
        done: list[_Executed] = []
        verified = 0
        for k, seg in enumerate(route.segments):
            key = key + (seg.key,)
            node = self._cache.get(key)
            if node is None:
                if k == 0:
                    node = self._replay(seg)
                else:
                    node = self._track(done[-1].end, route, k)
                    verified += 1
                self._cache[key] = node
            else:
                self.cache_hits += 1
            if node.failed:  # only a tracked segment (k >= 1) fails: bridge k - 1 led into it
                return Verdict(False, failed=k - 1, verified=verified, reason=node.reason)
            done.append(node)
            if node.goal:
                break
        if not done[-1].goal:  # cannot happen: the last segment either reaches the goal or fails
            raise RuntimeError("route executed to its end without reaching the goal region")
        start = np.asarray(self.candidates[route.segments[0].candidate].snapshots[0])
        executed = ExecutedRoute(
            actions=np.concatenate([n.actions for n in done]).reshape(-1, ACTION_DIM),
            snapshots=np.concatenate([start[None]] + [n.snapshots for n in done]),
            segment_steps=[len(n.actions) for n in done],
            segments_used=len(done),
        )
        return Verdict(True, verified=verified, payload=executed)

    # ----- segments ---------------------------------------------------------------------------------
    def _replay(self, seg) -> _Executed:
        cand = self.candidates[seg.candidate]
        actions = np.asarray(cand.actions)[: seg.stop]
        snaps = np.asarray(cand.snapshots)[1 : seg.stop + 1]
        goal = seg.stop == len(cand.actions)
        return _Executed(actions, snaps, np.asarray(cand.snapshots)[seg.stop], goal, simulated=False)

    def _extension(self, route: FusedRoute, k: int) -> np.ndarray:
        """xy of the route after segment ``k``, up to ``lookahead_extension`` units, for the carrot."""
        pts, total = [], 0.0
        last = None
        for seg in route.segments[k + 1 :]:
            xy = np.asarray(self.candidates[seg.candidate].xy)[seg.start : seg.stop + 1]
            for p in xy:
                if last is not None:
                    total += float(np.linalg.norm(p - last))
                pts.append(p)
                last = p
                if total >= self.lookahead_extension:
                    return np.array(pts)
        return np.array(pts).reshape(-1, 2)

    def _track(self, state: np.ndarray, route: FusedRoute, k: int) -> _Executed:
        seg = route.segments[k]
        bridge = route.bridges[k - 1]
        cand = self.candidates[seg.candidate]
        seg_xy = np.asarray(cand.xy)[seg.start : seg.stop + 1]
        last = k == len(route.segments) - 1
        if last:  # on into the goal region: the candidate's own last state may sit on its rim
            route_xy, stop_index = np.vstack([seg_xy, self.validity.goal_xy]), None
        else:
            route_xy, stop_index = np.vstack([seg_xy, self._extension(route, k)]), len(seg_xy) - 1
        follower = RouteFollower(route_xy)
        stop_s = follower.total if stop_index is None else float(follower.arc[stop_index])
        max_steps = self.bridge_steps + math.ceil(stop_s / (self.min_track_speed * CONTROL_DT)) + self.grace_steps
        tol = np.full(max_steps, self.drift_tolerance)
        tol[: self.bridge_steps] = self.bridge_drift_tolerance
        prop = self.tracker.track(state, route_xy, self.dynamics, self.validity, max_steps, self.rng,
                                  stop_index=stop_index, max_deviation=tol)
        self.simulated_steps += len(prop.actions)
        actions = np.asarray(prop.actions, dtype=np.float64).reshape(-1, ACTION_DIM)
        snaps = np.asarray(prop.snapshots, dtype=np.float64).reshape(len(actions), len(state))
        end = snaps[-1] if len(snaps) else state
        where = f"bridge {bridge.src} -> {bridge.dst}"

        def failed(reason: str) -> _Executed:
            return _Executed(actions, snaps, end, False, True, f"{where}: {reason}")

        if prop.status in ("collision", "flip"):
            return failed(f"{prop.status} {prop.event_step + 1} steps after the bridge")
        layout = self.dynamics.layout
        if len(snaps):
            progress, dev = follower.trace(layout.xy(state), layout.xy(snaps))
            over = np.flatnonzero(dev > tol[: len(dev)])
            if over.size:
                t = int(over[0])
                return failed(f"strayed {dev[t]:.2f} units from the route {t + 1} steps after the bridge "
                              f"(tolerance {tol[t]:.2f})")
            reached = progress[-1] >= stop_s
        else:
            reached = follower.project(layout.xy(state))[0] >= stop_s
        if prop.status == "goal":
            return _Executed(actions, snaps, end, True)
        if last:
            return failed(f"did not reach the goal region within {max_steps} steps")
        if not reached:
            return failed(f"did not reach the end of the segment ({stop_s:.2f} units) within {max_steps} steps")
        return _Executed(actions, snaps, end, False)

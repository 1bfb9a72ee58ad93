"""Kinodynamic bridges: execute a fused route through the true dynamics, re-tracking after each bridge.

Two states within delta in xy still differ in joint angles and velocities, so the remainder of
candidate B cannot be replayed from a state of candidate A. :class:`KinodynamicVerifier` therefore
*executes* the route that the H-Graph proposes, from the start, through the robot's dynamics
(:meth:`~ditree_gym.robots.base.Robot.propagate`; the Ant's wall-free propagation model is exact
for valid states, see :mod:`ditree_gym.envs.dynamics`):

1. on the first segment (candidate A from the start to the first bridge) it replays A's own
   actions; dynamics are deterministic, so the states are A's recorded states, bit for bit;
2. after a bridge the state is not B's, so a closed-loop tracker
   (:class:`~ditree_gym.robots.tracking.Tracker`) drives the robot along B's xy route from the
   bridge's target state to the next bridge's source (or into the goal region), with a
   pure-pursuit look-ahead that already reaches into the next segment;
3. the bridge *and the tracking after it* fail when the robot collides or flips (checked at every
   physics sub-step), strays from the route by more than ``bridge_drift_tolerance`` within the
   first ``bridge_steps`` steps (the bridge local planner's budget, 10 % of an edge's) or by more
   than ``drift_tolerance`` after that, or does not reach the end of the segment within its step
   budget. The verdict names that bridge; the H-Graph removes it and searches again.

The simulated prefix of every route is cached by its sequence of segments, so a re-search that
keeps a verified prefix continues from where that prefix ended instead of simulating it again.
Reaching the goal region earlier than the route's end is a success (the route is cut there).

The tracker is pluggable (:class:`~ditree_gym.robots.tracking.Tracker`); the default is the robot's
own (:meth:`~ditree_gym.robots.base.Robot.tracker`: for the Ant the shipped goal-reaching expert
steered to a carrot on the route, :class:`~ditree_gym.robots.ant.ExpertTracker`, as
:class:`~ditree_gym.datasets.navigator.MazeNavigator` does); a learned sampler can take its place.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ditree_gym.hybrid.graph import FusedRoute, Verdict
from ditree_gym.hybrid.params import (BRIDGE_DRIFT_TOLERANCE, DRIFT_TOLERANCE, MIN_TRACK_SPEED, TRACK_GRACE_STEPS,
                                      TRACK_LOOKAHEAD, VERIFIER_WALL_MARGINS)
from ditree_gym.robots.base import Robot
from ditree_gym.robots.tracking import RouteFollower, Tracker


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

    ``actions`` (T, A), ``snapshots`` (T + 1, S) (the robot's states, start first),
    ``segment_steps``: steps executed on each segment (the last segment may end early, in the goal
    region), ``segments_used``: how many of the route's segments were executed before the goal was
    reached.
    """

    actions: np.ndarray
    snapshots: np.ndarray
    segment_steps: list[int]
    segments_used: int


class KinodynamicVerifier:
    """Verifies H-Graph routes by executing them (see the module docstring); a :class:`~ditree_gym.hybrid.graph.RouteVerifier`.

    ``candidates``: the pool's successful candidates (objects with ``actions`` (T, A), ``snapshots``
    (T + 1, S) and ``xy`` (T + 1, 2), maze units, world), in the H-Graph's order; ``robot``: the
    live :class:`~ditree_gym.robots.base.Robot` of the scenario (its dynamics, collision/flip/goal
    tests and goal point); ``tracker``: a :class:`~ditree_gym.robots.tracking.Tracker` (default:
    the robot's, ``robot.tracker(wall_margins=VERIFIER_WALL_MARGINS)``: for the Ant the expert with
    the carrot on the route); ``bridge_steps``: the bridge local planner's budget in steps;
    tolerances and budgets as in :mod:`ditree_gym.hybrid.params`.
    Counters: ``simulated_steps`` (steps simulated), ``cache_hits`` (segments reused).
    """

    def __init__(self, candidates: Sequence, robot: Robot, *, bridge_steps: int, tracker: Tracker | None = None,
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
        self.robot = robot
        self.tracker = tracker if tracker is not None else robot.tracker(wall_margins=VERIFIER_WALL_MARGINS)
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
            actions=np.concatenate([n.actions for n in done]).reshape(-1, self.robot.action_dim),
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
            route_xy, stop_index = np.vstack([seg_xy, self.robot.scenario.goal_xy]), None
        else:
            route_xy, stop_index = np.vstack([seg_xy, self._extension(route, k)]), len(seg_xy) - 1
        follower = RouteFollower(route_xy)
        stop_s = follower.total if stop_index is None else float(follower.arc[stop_index])
        dt = self.robot.control_dt
        max_steps = self.bridge_steps + math.ceil(stop_s / (self.min_track_speed * dt)) + self.grace_steps
        tol = np.full(max_steps, self.drift_tolerance)
        tol[: self.bridge_steps] = self.bridge_drift_tolerance
        prop = self.tracker.track(state, route_xy, self.robot, max_steps, self.rng, stop_index=stop_index,
                                  max_deviation=tol)
        self.simulated_steps += len(prop.actions)
        actions = np.asarray(prop.actions, dtype=np.float64).reshape(-1, self.robot.action_dim)
        snaps = np.asarray(prop.snapshots, dtype=np.float64).reshape(len(actions), len(state))
        end = snaps[-1] if len(snaps) else state
        where = f"bridge {bridge.src} -> {bridge.dst}"

        def failed(reason: str) -> _Executed:
            return _Executed(actions, snaps, end, False, True, f"{where}: {reason}")

        if prop.status in ("collision", "flip"):
            return failed(f"{prop.status} {prop.event_step + 1} steps after the bridge")
        xy = self.robot.xy
        if len(snaps):
            progress, dev = follower.trace(xy(state), xy(snaps))
            over = np.flatnonzero(dev > tol[: len(dev)])
            if over.size:
                t = int(over[0])
                return failed(f"strayed {dev[t]:.2f} units from the route {t + 1} steps after the bridge "
                              f"(tolerance {tol[t]:.2f})")
            reached = progress[-1] >= stop_s
        else:
            reached = follower.project(xy(state))[0] >= stop_s
        if prop.status == "goal":
            return _Executed(actions, snaps, end, True)
        if last:
            return failed(f"did not reach the goal region within {max_steps} steps")
        if not reached:
            return failed(f"did not reach the end of the segment ({stop_s:.2f} units) within {max_steps} steps")
        return _Executed(actions, snaps, end, False)

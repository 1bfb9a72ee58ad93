"""Kinodynamic shortcutting: shorten one executable trajectory by re-executing parts of it.

The idea of OMPL's path simplifier, for a control path: pick two states ``i < j`` of the
trajectory; if a clearance-aware route between their xy positions (the geodesic among walls
inflated by the robot's collision disk, 1.2 units for the Ant, plus a margin) is shorter than the
trajectory between them, try to *execute* it: from the exact state ``i`` the robot's closed-loop
tracker (:meth:`~ditree_gym.robots.base.Robot.tracker`; the Ant's is the expert of the H-Graph
verifier, :class:`~ditree_gym.robots.ant.ExpertTracker`, here with the carrot held off the walls
when the route alone fails) follows that route and then the rest of the trajectory into the goal
region, through the true dynamics, with collisions and flips checked at every physics sub-step.
The state reached at ``j`` is not the trajectory's own, so the remainder is re-tracked, not
replayed; the attempt is kept only when it reaches the goal and its executed length is shorter
than the current trajectory's. Repeated for a fixed number of attempts: the first spans the whole
trajectory (start to goal), the next few keep a growing prefix and re-route the rest to the end (a
tight spot early on then no longer blocks the rest), the others are random pairs.

    from ditree_gym.hybrid import shortcut
    result = shortcut(plan_result, "Shapes2")         # or shortcut(hgraph_result, ...): H-Graph + shortcut
    result.length, result.shortcuts_accepted, result.fallback

The result is a :class:`~ditree_gym.hybrid.result.HybridResult` (``strategy="shortcut"``), replayed
from the start (:meth:`~ditree_gym.robots.base.Robot.replay`; the Ant: a fresh full-maze
environment) like every result of this package, and never longer than its input: when no attempt
is accepted (or the final replay disagrees) the input comes back unchanged with ``fallback=True``
and the reason. Given an H-Graph result, its pool statistics (best individual, pool mean,
baseline) are kept, so the gains stay comparable with the H-Graph's own. Deterministic: the same
input, config and seed give the same result bit for bit.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from ditree_gym.envs.geodesic import geodesic_path, segment_clearance
from ditree_gym.envs.scenarios import Scenario
from ditree_gym.hybrid import params as P
from ditree_gym.hybrid.core import check_integer, check_number, replay_check, timed_warm_up
from ditree_gym.hybrid.result import HybridResult
from ditree_gym.robots.base import Robot, RobotSpec, as_robot
from ditree_gym.robots.tracking import RouteFollower, Tracker


@dataclass(frozen=True)
class ShortcutConfig:
    """Parameters of :func:`shortcut`; defaults and their reasons are in :mod:`ditree_gym.hybrid.params`.

    ``rounds``: attempts (each simulates at most ``len(margins)`` executions); ``suffix_attempts``:
    how many of them, after the whole-trajectory one, re-route from a later state to the end
    (see :func:`shortcut`); ``margins``: extra
    clearance of the tracked route, units, tried in order; ``min_gap``: fewest steps between the two
    states; ``min_saving``: units the local route must save to be tried; ``pair_draws``: random pairs
    drawn per attempt; tracking tolerances and budgets as for H-Graph bridges; ``verify_replay`` as
    in :class:`~ditree_gym.hybrid.HybridConfig`; ``seed``: the pair draws and the tracker's noise.
    """

    rounds: int = P.SHORTCUT_ROUNDS
    suffix_attempts: int = P.SHORTCUT_SUFFIX_ATTEMPTS
    margins: tuple = P.SHORTCUT_MARGINS
    min_gap: int = P.SHORTCUT_MIN_GAP
    min_saving: float = P.SHORTCUT_MIN_SAVING
    pair_draws: int = P.SHORTCUT_PAIR_DRAWS
    drift_tolerance: float = P.DRIFT_TOLERANCE
    turn_tolerance: float = P.BRIDGE_DRIFT_TOLERANCE
    turn_steps: int = P.SHORTCUT_TURN_STEPS
    min_track_speed: float = P.MIN_TRACK_SPEED
    grace_steps: int = P.TRACK_GRACE_STEPS
    verify_replay: bool = True
    seed: int = 0

    def __post_init__(self):
        for name, low in (("rounds", 0), ("suffix_attempts", 0), ("min_gap", 1), ("pair_draws", 1), ("turn_steps", 0), ("grace_steps", 0),
                          ("seed", 0)):
            check_integer("shortcut", name, getattr(self, name), low)
        for name in ("drift_tolerance", "turn_tolerance", "min_track_speed"):
            check_number("shortcut", name, getattr(self, name), 0.0)
        check_number("shortcut", "min_saving", self.min_saving, 0.0, low_open=False)
        margins = self.margins
        if isinstance(margins, (str, bytes)) or not hasattr(margins, "__iter__"):
            raise ValueError(f"shortcut margins must be a list of numbers >= 0, got {margins!r}")
        margins = tuple(margins)
        if not margins:
            raise ValueError("shortcut margins must be a non-empty list of numbers >= 0, got an empty one")
        for m in margins:
            check_number("shortcut", "margins", m, 0.0, low_open=False)
        object.__setattr__(self, "margins", tuple(float(m) for m in margins))
        if not isinstance(self.verify_replay, bool):
            raise ValueError(f"shortcut verify_replay must be True or False, got {self.verify_replay!r}")

    @classmethod
    def for_scale(cls, scale: float, **fields) -> "ShortcutConfig":
        """The config of a maze of cell side ``scale``: ``fields`` as given, the others their defaults,
        the Ant-length ones (:data:`~ditree_gym.hybrid.params.SCALED_FIELDS`) as the same fraction of
        a cell (:func:`~ditree_gym.hybrid.params.scaled_defaults`); at the Ant's scale ``cls(**fields)``."""
        return cls(**{**P.scaled_defaults("shortcut", scale), **fields})


@dataclass
class _Trajectory:
    """The trajectory being shortened: ``actions`` (T, A), ``snapshots`` (T + 1, S), their ``xy``
    (T + 1, 2) (the robot's workspace positions, maze units, world) and ``arc`` (T + 1,), units."""

    actions: np.ndarray
    snapshots: np.ndarray
    xy: np.ndarray

    def __post_init__(self):
        self.arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self.xy, axis=0), axis=1))])

    @property
    def length(self) -> float:
        return float(self.arc[-1])


def shortcut(trajectory, scenario: "Scenario | str", config: ShortcutConfig | None = None, *,
             tracker: Tracker | None = None, robot: Robot | RobotSpec | str | None = None,
             label: str | None = None, **overrides) -> HybridResult:
    """Kinodynamic shortcutting of ``trajectory`` in ``scenario``; see the module docstring.

    Args:
        trajectory: a successful trajectory with ``actions`` (T, A) and ``snapshots`` (T + 1, S)
            (a :class:`~ditree_gym.planners.PlanResult`, a :class:`HybridResult`, a pool candidate).
        scenario: a :class:`Scenario` or a benchmark scenario name.
        config: :class:`ShortcutConfig`; keyword ``overrides`` replace its fields (``rounds=4``).
            None: :meth:`ShortcutConfig.for_scale` of the scenario's maze (the defaults at the Ant's scale).
        tracker: the :class:`~ditree_gym.robots.tracking.Tracker` that executes routes (default: the
            robot's, ``robot.tracker()``; the Ant: the shipped expert with pure pursuit, as the
            H-Graph verifier uses, and the carrot held off the walls when the route alone fails).
        robot: the robot that executes it: a live :class:`~ditree_gym.robots.base.Robot` of
            ``scenario``, a :class:`~ditree_gym.robots.base.RobotSpec` or a robot name (default: the
            Ant); its dynamics, collision disk, collision/flip/goal tests and replay.
        label: what the input is called in the result (default: its ``label``, ``source`` or "input").

    Raises:
        ValueError: a trajectory that is not a success ending in the goal region, or malformed arrays.
    """
    t0 = time.perf_counter()
    rob = as_robot(scenario, robot)
    scen = rob.scenario
    cfg = config or ShortcutConfig.for_scale(scen.maze.scale)
    if overrides:
        cfg = replace(cfg, **overrides)

    def executed(actions, snapshots) -> _Trajectory:
        return _Trajectory(actions, snapshots, rob.xy(snapshots))

    cur = original = executed(*_check_input(trajectory, rob))
    name = label or getattr(trajectory, "label", None) or getattr(trajectory, "source", None) or "input"
    input_length = cur.length
    base = _pool_statistics(trajectory, scen, name, input_length)
    tracker = tracker if tracker is not None else rob.tracker()
    excluded = timed_warm_up(tracker)  # a one-off cost, not shortcutting time
    rng = np.random.default_rng(cfg.seed)
    walls, scale = scen.maze.walls, scen.maze.scale
    accepted: list[dict] = []
    tried = failed = considered = simulated = 0
    reasons: list[str] = []
    need = rob.collision_radius + max(cfg.margins)
    clear = _clear_states(cur, walls, scale, need)

    for attempt in range(cfg.rounds):
        # One pair per attempt, its ends clear for the widest margin; the margins are then tried
        # tightest first (the shorter route), the next one only when the execution failed.
        # Attempt 0 spans the whole trajectory; the next ``suffix_attempts`` keep a growing prefix
        # (the state at 1/(n+1), 2/(n+1), ... of the length) and re-route the rest to the end, so
        # that one tight spot early on does not stop the rest from being shortened; then random pairs.
        if attempt <= cfg.suffix_attempts:
            fraction = attempt / (cfg.suffix_attempts + 1)
        else:
            fraction = None
        pair = _pick_pair(cur, clear, cfg, rng, fraction)
        if pair is None:
            continue
        i, j = pair
        through = cur.arc[j] - cur.arc[i]
        for margin in cfg.margins:
            length, local = geodesic_path(walls, cur.xy[i], cur.xy[j], radius=rob.collision_radius + margin,
                                          scale=scale)
            if not (math.isfinite(length) and length <= through - cfg.min_saving):
                continue
            considered += 1
            route = np.vstack([local, cur.xy[j + 1:], scen.goal_xy[None]])
            prop = track_route(cur.snapshots[i], route, rob, tracker=tracker, config=cfg, rng=rng)
            tried += 1
            simulated += len(prop.actions)
            if prop.status != "goal":
                failed += 1
                reasons.append(f"{i}->{j} (+{margin:g}): {prop.status}")
                continue
            new = executed(np.concatenate([cur.actions[:i], prop.actions]),
                           np.concatenate([cur.snapshots[: i + 1], prop.snapshots]))
            if new.length < cur.length:
                accepted.append({"from": i, "to": j, "margin": margin, "route_saving": round(float(through - length), 4),
                                 "saved": round(cur.length - new.length, 4), "length": round(new.length, 4)})
                cur = new
                clear = _clear_states(cur, walls, scale, need)
                break  # the next attempt draws from the new trajectory
            reasons.append(f"{i}->{j} (+{margin:g}): executed {new.length:.2f}, not shorter than {cur.length:.2f}")

    stats = dict(strategy="shortcut", rounds=cfg.rounds, candidate_bridges=considered, bridges_verified=tried,
                 bridges_rejected=failed, simulated_steps=simulated, rejection_reasons=reasons[:50],
                 shortcuts_accepted=len(accepted), input_length=input_length, robot=rob.record().get("robot"), **base)
    t_search = time.perf_counter() - t0 - excluded

    def finish(actions, snapshots, fallback_reason, source, route) -> HybridResult:
        t1 = time.perf_counter()
        snaps, status, length, err = replay_check(rob, actions, snapshots, cfg.verify_replay)
        return HybridResult(actions=np.asarray(actions, dtype=np.float64), snapshots=snaps, length=float(length),
                            status=status, fallback=bool(fallback_reason), fallback_reason=fallback_reason,
                            source=source, route=route, time_s=t_search, replay_time_s=time.perf_counter() - t1,
                            replay_state_error=err, **stats)

    if not accepted:
        why = (f"none of {tried} executed shortcuts was valid and shorter" if tried else
               f"no pair of states {cfg.min_gap}+ steps apart has a clear route {cfg.min_saving:g}+ units shorter")
        return finish(original.actions, original.snapshots, why, name, [])
    result = finish(cur.actions, cur.snapshots, "", "shortcut", accepted)
    result.fused_length = float(result.length)
    if result.status != "goal" or result.length >= input_length:
        return finish(original.actions, original.snapshots,
                      f"the shortened actions replayed in a fresh environment ended in {result.status!r} after "
                      f"{result.length:.2f} units (input {input_length:.2f})", name, [])
    return result


def _check_input(trajectory, robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    """``(actions (T, A), snapshots (T + 1, S))`` of ``trajectory``, float64, else a ValueError: a
    trajectory of ``robot`` whose last state is in its goal region."""
    actions = np.asarray(getattr(trajectory, "actions", None), dtype=np.float64)
    snapshots = getattr(trajectory, "snapshots", None)
    if snapshots is None:
        raise ValueError("shortcut needs a trajectory with states (snapshots); load compact results with replay")
    snapshots = np.asarray(snapshots, dtype=np.float64)
    a = robot.action_dim
    if actions.ndim != 2 or actions.shape[1] != a or snapshots.ndim != 2 or len(snapshots) != len(actions) + 1:
        raise ValueError(f"shortcut needs actions (T, {a}) and snapshots (T + 1, S), got {actions.shape} and {snapshots.shape}")
    if len(actions) == 0 or not bool(robot.at_goal(robot.xy(snapshots[-1:]))[0]):
        raise ValueError("shortcut needs a successful trajectory: its last state is not in the goal region")
    return actions, snapshots


def _pool_statistics(trajectory, scen: Scenario, name: str, length: float) -> dict:
    """The references of the result: an H-Graph input's pool statistics, else the input itself as a pool of one."""
    if isinstance(trajectory, HybridResult):
        keep = ("n_candidates", "n_successful", "dropped", "candidate_lengths", "labels", "best_individual",
                "pool_mean", "baseline_length", "delta", "bridge_steps")
        return dict({k: getattr(trajectory, k) for k in keep}, scenario=scen.name)
    return dict(scenario=scen.name, n_candidates=1, n_successful=1, candidate_lengths=[length], labels=[name],
                best_individual=length, pool_mean=length)


def _clear_states(cur: _Trajectory, walls, scale: float, need: float) -> np.ndarray:
    """Indices of the states of ``cur`` that stand ``need`` clear of the walls (a geodesic among walls
    inflated by ``need`` starts and ends only there)."""
    return np.flatnonzero(segment_clearance(walls, cur.xy, cur.xy, scale) >= need + 1e-9)


def _pick_pair(cur: _Trajectory, clear: np.ndarray, cfg: ShortcutConfig, rng: np.random.Generator,
               fraction: float | None) -> tuple[int, int] | None:
    """``(i, j)``: two states worth connecting, or None.

    Both must be among ``clear`` (:func:`_clear_states`), at least ``cfg.min_gap`` steps apart,
    with the trajectory between them at least ``cfg.min_saving`` longer than the straight line.
    ``fraction`` (0 to 1): ``j`` is the last such state and ``i`` the first at or after that
    fraction of the trajectory's length (0: the whole trajectory); None: the first of
    ``cfg.pair_draws`` random pairs that qualifies.
    """
    if len(clear) < 2:
        return None
    if fraction is not None:
        later = clear[cur.arc[clear] >= fraction * cur.length]
        draws = [(later[0], clear[-1])] if len(later) else []
    else:
        draws = zip(rng.choice(clear, cfg.pair_draws), rng.choice(clear, cfg.pair_draws))
    for a, b in draws:
        i, j = (int(a), int(b)) if a < b else (int(b), int(a))
        if j - i >= cfg.min_gap and np.linalg.norm(cur.xy[j] - cur.xy[i]) <= cur.arc[j] - cur.arc[i] - cfg.min_saving:
            return i, j
    return None


def track_route(state, route_xy, robot: Robot, *, tracker: Tracker | None = None, config: ShortcutConfig | None = None,
                rng: np.random.Generator | None = None):
    """Execute ``route_xy`` (K, 2), maze units, world, from ``state`` (S,) into the goal region by the
    live ``robot`` with ``tracker`` (default: the robot's, ``robot.tracker()``), through its true
    dynamics, within ``config``'s tolerances and step budget; a
    :class:`~ditree_gym.envs.dynamics.Propagation` of the executed steps (status ``"goal"`` on success;
    ``"collision"`` / ``"flip"``; ``"running"`` when it lost the route or ran out of steps). What
    every shortcut attempt does, public so that the tracking overhead on a trajectory's own route
    can be measured.
    """
    cfg = config or ShortcutConfig.for_scale(robot.maze.scale)
    tracker = tracker if tracker is not None else robot.tracker()
    total = RouteFollower(route_xy).total
    max_steps = cfg.turn_steps + math.ceil(total / (cfg.min_track_speed * robot.control_dt)) + cfg.grace_steps
    tol = np.full(max_steps, cfg.drift_tolerance)
    tol[: cfg.turn_steps] = cfg.turn_tolerance  # the robot still carries its old heading and speed
    return tracker.track(state, route_xy, robot, max_steps, rng if rng is not None else np.random.default_rng(cfg.seed),
                         max_deviation=tol)

"""``hybridize``: fuse a pool of successful trajectories into one shorter, executable trajectory.

    result = hybridize(pool, "Shapes2", baseline_length=63.9)
    replay("Shapes2", result.actions).status == "goal"          # always (or result.status says why not)

Steps: clean the pool (:func:`~ditree_gym.hybrid.pool.prepare_pool`), build the H-Graph of the
candidates' xy states (:class:`~ditree_gym.hybrid.graph.HGraph`), search it lazily with the
kinodynamic verifier (:class:`~ditree_gym.hybrid.bridges.KinodynamicVerifier`: only the bridges on
the current shortest route are simulated, through the robot's dynamics), replay the fused actions
from the start (:meth:`~ditree_gym.robots.base.Robot.replay`; the Ant: a fresh full-maze
environment) and report that replay's length. The result is never worse than the best candidate:
when no fused route survives, when the search budget runs out, when the shortest route uses no
bridge, or when the fused replay is not shorter, the best candidate is returned unchanged with
``fallback=True`` and the reason.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, replace

import numpy as np

from ditree_gym.envs.scenarios import Scenario
from ditree_gym.hybrid import params as P
from ditree_gym.hybrid.bridges import KinodynamicVerifier
from ditree_gym.hybrid.graph import STRATEGIES, HGraph
from ditree_gym.hybrid.pool import prepare_pool
from ditree_gym.hybrid.result import HybridResult
from ditree_gym.metrics import path_length
from ditree_gym.robots.base import Robot, RobotSpec, as_robot
from ditree_gym.robots.tracking import Tracker


def check_number(owner: str, name: str, value, low: float, high: float = math.inf, low_open: bool = True,
                 allow_none: bool = False) -> None:
    """A ValueError naming ``owner``'s ``name`` unless ``value`` is a finite number in (low, high] ([low, high] when not ``low_open``)."""
    if value is None and allow_none:
        return
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or not math.isfinite(value) \
            or not (value > low if low_open else value >= low) or value > high:
        bound = f"{'>' if low_open else '>='} {low:g}" + ("" if high == math.inf else f" and <= {high:g}")
        raise ValueError(f"{owner} {name} must be a number {bound}, got {value!r}")


def check_integer(owner: str, name: str, value, low: int) -> None:
    """A ValueError naming ``owner``'s ``name`` unless ``value`` is an integer (not a bool) >= ``low``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{owner} {name} must be an integer >= {low}, got {value!r}")


def replay_check(robot: Robot, actions, snapshots, verify: bool = True) -> tuple[np.ndarray, str, float, float | None]:
    """``(states, status, length, state_error)`` of an executed trajectory as reported: with ``verify``,
    those of ``actions`` (T, A) replayed from the start by ``robot``
    (:meth:`~ditree_gym.robots.base.Robot.replay`; the Ant: a fresh full-maze environment), and the
    largest |qpos| difference from the executed ``snapshots`` (T + 1, S) (0: reproduced exactly;
    inf: it stopped elsewhere); without, the executed states themselves (status "goal", error None)."""
    if not verify:
        return snapshots, "goal", path_length(robot.xy(snapshots)), None
    rep = robot.replay(actions)
    q = robot.layout.qpos
    err = float(np.abs(rep.snapshots[:, q] - snapshots[:, q]).max()) if rep.snapshots.shape == snapshots.shape else float("inf")
    return rep.snapshots, rep.status, rep.length, err


def timed_warm_up(tracker) -> float:
    """Seconds ``tracker.warm_up()`` took (loading its model once per process: a one-off cost that
    post-processing times leave out); 0 for a tracker without that method."""
    if not callable(getattr(tracker, "warm_up", None)):
        return 0.0
    t0 = time.perf_counter()
    tracker.warm_up()
    return time.perf_counter() - t0


@dataclass(frozen=True)
class HybridConfig:
    """Parameters of :func:`hybridize`; defaults and their reasons are in :mod:`ditree_gym.hybrid.params`.

    ``delta`` None means ``DELTA_CELLS`` x the scenario's maze scale (0.12 at scale 4).
    ``bridge_steps`` (the bridge local planner's budget) is ``ceil(bridge_budget_fraction * edge_steps)``.
    ``verify_replay``: replay the output in a fresh full-maze environment and report that replay
    (True: the contract; False skips the ~1 ms/step replay and reports the verifier's own states,
    which are identical by construction).
    """

    strategy: str = "radius"
    delta: float | None = None
    edge_steps: int = P.EDGE_STEPS
    bridge_budget_fraction: float = P.BRIDGE_BUDGET_FRACTION
    drift_tolerance: float = P.DRIFT_TOLERANCE
    bridge_drift_tolerance: float = P.BRIDGE_DRIFT_TOLERANCE
    min_track_speed: float = P.MIN_TRACK_SPEED
    grace_steps: int = P.TRACK_GRACE_STEPS
    bridge_penalty: float = P.BRIDGE_PENALTY
    gap_cost_deltas: float = P.ALIGNMENT_GAP_COST_DELTAS
    reject_window: int = P.REJECT_WINDOW
    max_rounds: int = P.MAX_ROUNDS
    verify_replay: bool = True
    seed: int = 0

    def __post_init__(self):
        # Every field is checked here, so a bad setting in a preset or a call fails when the agent
        # is made, never after its pool was planned.
        if self.strategy not in STRATEGIES:
            raise ValueError(f"H-Graph strategy: unknown bridge strategy {self.strategy!r}; choose one of {STRATEGIES}")

        def number(name, low, high=math.inf, low_open=True, allow_none=False):
            check_number("H-Graph", name, getattr(self, name), low, high, low_open, allow_none)

        def integer(name, low):
            check_integer("H-Graph", name, getattr(self, name), low)

        number("delta", 0.0, allow_none=True)
        number("bridge_budget_fraction", 0.0, 1.0)
        for name in ("drift_tolerance", "bridge_drift_tolerance", "gap_cost_deltas"):
            number(name, 0.0)
        for name in ("min_track_speed", "bridge_penalty"):
            number(name, 0.0, low_open=False)
        integer("edge_steps", 1)
        for name in ("max_rounds", "reject_window", "grace_steps", "seed"):
            integer(name, 0)
        if not isinstance(self.verify_replay, bool):
            raise ValueError(f"H-Graph verify_replay must be True or False, got {self.verify_replay!r}")

    @property
    def bridge_steps(self) -> int:
        return max(1, math.ceil(self.bridge_budget_fraction * self.edge_steps - 1e-9))

    @classmethod
    def for_scale(cls, scale: float, **fields) -> "HybridConfig":
        """The config of a maze of cell side ``scale``: ``fields`` as given, the others their defaults,
        the Ant-length ones (:data:`~ditree_gym.hybrid.params.SCALED_FIELDS`) as the same fraction of
        a cell (:func:`~ditree_gym.hybrid.params.scaled_defaults`); at the Ant's scale ``cls(**fields)``."""
        return cls(**{**P.scaled_defaults("hgraph", scale), **fields})

    def delta_for(self, scenario: Scenario) -> float:
        return float(self.delta) if self.delta is not None else P.DELTA_CELLS * scenario.maze.scale


def code_identity() -> dict:
    """The code a post-processing result depends on beyond its settings: the
    :data:`~ditree_gym.hybrid.params.POSTPROCESS_REVISION` and the MuJoCo version."""
    import mujoco

    return {"revision": P.POSTPROCESS_REVISION, "mujoco": mujoco.__version__}


def made_with(config) -> dict:
    """What, besides its inputs, determines a post-processing result: ``config``'s fields (a
    :class:`HybridConfig` or :class:`~ditree_gym.hybrid.ShortcutConfig`), the code's
    :data:`~ditree_gym.hybrid.params.POSTPROCESS_REVISION` and the MuJoCo version (JSON-normalised,
    so it compares equal to what a sidecar stores). A saved result is reused only when this matches."""
    import json

    from ditree_gym._io import json_safe

    key = {"kind": type(config).__name__, "config": asdict(config), **code_identity()}
    return json.loads(json.dumps(json_safe(key)))


def hybridize(pool, scenario: "Scenario | str", config: HybridConfig | None = None, *,
              baseline_length: float | None = None, tracker: Tracker | None = None,
              robot: Robot | RobotSpec | str | None = None, **overrides) -> HybridResult:
    """H-Graph hybridization of ``pool`` in ``scenario``; see the module docstring.

    Args:
        pool: sequence of candidates (:class:`~ditree_gym.hybrid.pool.CandidateLike`); unsuccessful
            ones are dropped and listed in ``result.dropped``.
        scenario: a :class:`Scenario` or a benchmark scenario name.
        config: :class:`HybridConfig`; keyword ``overrides`` replace its fields (``strategy="alignment"``).
            None: :meth:`HybridConfig.for_scale` of the scenario's maze (the defaults at the Ant's scale).
        baseline_length: the baseline run's length, for ``gain_vs_baseline_pct`` (None: undefined).
        tracker: the :class:`~ditree_gym.robots.tracking.Tracker` that re-tracks routes after a
            bridge (default: the robot's, ``robot.tracker(wall_margins=VERIFIER_WALL_MARGINS)``;
            the Ant: the shipped expert with pure pursuit, the carrot on the route).
        robot: the robot that executes the candidates: a live :class:`~ditree_gym.robots.base.Robot`
            of ``scenario``, a :class:`~ditree_gym.robots.base.RobotSpec` or a robot name (default:
            the Ant); its dynamics, collision/flip/goal tests and replay (:func:`~ditree_gym.robots.base.as_robot`).

    Raises:
        PoolError: empty pool, no successful candidate, malformed candidates, different starts.
    """
    t0 = time.perf_counter()
    rob = as_robot(scenario, robot)
    scen = rob.scenario
    cfg = config or HybridConfig.for_scale(scen.maze.scale)
    if overrides:
        cfg = replace(cfg, **overrides)
    prepared = prepare_pool(pool, rob)
    cands = prepared.candidates
    lengths = prepared.lengths
    best = prepared.best_index
    delta = cfg.delta_for(scen)
    base = dict(scenario=scen.name, strategy=cfg.strategy, delta=delta, bridge_steps=cfg.bridge_steps,
                n_candidates=prepared.n_input, n_successful=len(cands),
                dropped=[list(d) for d in prepared.dropped], candidate_lengths=[float(x) for x in lengths],
                labels=[c.label for c in cands], best_individual=float(lengths[best]),
                pool_mean=float(lengths.mean()), baseline_length=None if baseline_length is None else float(baseline_length),
                robot=rob.record().get("robot"))

    excluded = [0.0]  # seconds of the tracker's warm_up (loading its model): a one-off cost, not hybridization time

    def finish(actions, snapshots, fallback_reason: str, source: str, route: list, stats: dict) -> HybridResult:
        t_search = time.perf_counter() - t0 - excluded[0]
        t1 = time.perf_counter()
        snaps, status, length, err = replay_check(rob, actions, snapshots, cfg.verify_replay)
        return HybridResult(actions=np.asarray(actions, dtype=np.float64), snapshots=snaps, length=float(length),
                            status=status, fallback=bool(fallback_reason), fallback_reason=fallback_reason,
                            source=source, route=route, time_s=t_search, replay_time_s=time.perf_counter() - t1,
                            replay_state_error=err, **base, **stats)

    def best_candidate(reason: str, stats: dict) -> HybridResult:
        c = cands[best]
        route = [{"candidate": best, "label": c.label, "start": 0, "stop": len(c.actions)}]
        return finish(c.actions, c.snapshots, reason, c.label, route, stats)

    if len(cands) == 1:
        why = "the pool has a single successful candidate" + (f" ({len(prepared.dropped)} dropped)" if prepared.dropped else "")
        return best_candidate(why, {})

    graph = HGraph([c.xy for c in cands], delta=delta, strategy=cfg.strategy,
                   gap_cost=cfg.gap_cost_deltas * delta, bridge_penalty=cfg.bridge_penalty)
    stats = dict(candidate_bridges=graph.n_candidate_bridges)
    if graph.n_candidate_bridges == 0:
        return best_candidate(f"no two candidates come within delta = {delta:g} of each other", stats)

    tracker = tracker if tracker is not None else rob.tracker(wall_margins=P.VERIFIER_WALL_MARGINS)
    excluded[0] = timed_warm_up(tracker)
    verifier = KinodynamicVerifier(cands, rob, bridge_steps=cfg.bridge_steps, tracker=tracker,
                                   drift_tolerance=cfg.drift_tolerance, bridge_drift_tolerance=cfg.bridge_drift_tolerance,
                                   min_track_speed=cfg.min_track_speed, grace_steps=cfg.grace_steps, seed=cfg.seed)
    outcome = graph.search(verifier, max_rounds=cfg.max_rounds, reject_window=cfg.reject_window)
    stats.update(bridges_verified=outcome.bridges_verified, bridges_rejected=outcome.bridges_rejected,
                 bridges_removed=outcome.bridges_removed, rounds=outcome.rounds,
                 graph_length=None if outcome.route is None else float(outcome.route.length),
                 rejection_reasons=outcome.reasons[:50])

    def stats_sim() -> dict:
        return dict(stats, simulated_steps=verifier.simulated_steps)

    if outcome.status == "budget":
        return best_candidate(f"verification budget exhausted: {outcome.rounds} bridged routes failed "
                              f"({outcome.bridges_rejected} bridges rejected)", stats_sim())
    if outcome.status != "ok" or outcome.route is None:
        return best_candidate("no route through the H-Graph survived verification", stats_sim())
    route = outcome.route
    if not route.bridges:
        why = "the shortest route through the H-Graph uses no bridge"
        if outcome.bridges_rejected:
            why += f" once {outcome.bridges_rejected} failed bridges were removed"
        return best_candidate(why, stats_sim())

    executed = outcome.verdict.payload
    used = route.segments[: executed.segments_used]
    described = [dict(d, steps=n) for d, n in zip(route.describe([c.label for c in cands]), executed.segment_steps)]
    described = described[: len(used)]
    result = finish(executed.actions, executed.snapshots, "", "hgraph", described, stats_sim())
    if result.status != "goal":
        return best_candidate(f"the fused actions replayed in a fresh environment ended in {result.status!r} "
                              f"(verifier and replay disagree by up to {result.replay_state_error:.3g} in qpos)", stats_sim())
    if result.length >= lengths[best]:
        return best_candidate(f"the fused trajectory ({result.length:.2f} units executed, {route.length:.2f} on the graph) "
                              f"is not shorter than the best candidate ({lengths[best]:.2f})",
                              dict(stats_sim(), fused_length=float(result.length)))
    result.fused_length = float(result.length)
    return result

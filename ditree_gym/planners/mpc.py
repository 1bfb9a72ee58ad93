"""The learned policy alone, as a closed-loop controller: the learning-only baseline (``policy-mpc``).

DiTree's paper argues that its sampler needs the tree: a learned policy executed alone, in closed
loop toward the goal (its repository has such an MPC planner), is the baseline it beats. This module
runs that baseline on the same problems, through the same sampler, dynamics and checks as
:class:`~ditree_gym.planners.rrt.KinodynamicRRT`, so that the difference between the two results is
what the tree adds.

The planner knows no robot: it receives one (:class:`~ditree_gym.robots.base.Robot`, by default the
Ant of :mod:`ditree_gym.robots.ant`) and asks it for everything it needs of the system.

One *attempt* (a rollout) starts from the robot's start state (the env's reset: for the Ant standing
at rest, no history, a zero previous action). Every ``action_horizon`` env steps the proposer is asked
for a chunk of actions given the attempt's last H states (:meth:`Robot.features
<ditree_gym.robots.base.Robot.features>`), the previous action and the goal's xy as the target (DGB 1
by construction: nothing else is ever steered to), in the query the robot builds
(:meth:`Robot.query <ditree_gym.robots.base.Robot.query>`: for the Ant with the local map around the
torso); the first ``action_horizon`` actions are executed through the true dynamics, one edge in
flight (:meth:`Robot.edges <ditree_gym.robots.base.Robot.edges>`: for the Ant
:func:`~ditree_gym.envs.dynamics.run_actions`, the project's one step loop, with the collision disk
and the flip test judged at every physics sub-step), and the attempt's fate is read from the step
codes (:func:`~ditree_gym.envs.dynamics.first_event`). An attempt ends

* at the goal: the search stops, the attempt is the solution;
* at a collision or a flip: the attempt is discarded and the next one starts from the start state;
* after ``timeout_steps`` env steps without either (the policy wanders or stalls): likewise.

Attempts follow one another until the goal is reached or the budget is spent. Nothing carries over
from one attempt to the next but the random streams, so restarts are what a user of the policy
alone would do: reset and try again.

Budget. :class:`~ditree_gym.budget.Budget`, as the RRT's: seconds on the wall or CPU clock
and/or ``iterations``, which here count *sampler queries* (one proposer call, then
``action_horizon`` env steps), the unit of the controller's work, as an edge is the RRT's (an attempt
can be one query or hundreds, so counting attempts would not bound the compute). The budget's
:class:`~ditree_gym.budget.Meter` is polled before every query; an attempt cut by it is recorded as abandoned.

Randomness. ``SeedSequence(seed)`` gives the proposer's stream (the RRT spawns two streams, targets
and proposer; the target here is fixed, so only the proposer's is drawn, from the same spawn): under
an iteration budget the same seed gives the same run bit for bit, and a run under a time budget is a
prefix of that same sequence of queries.

Verification. The returned trajectory (a success, or for a failure the valid prefix, of any attempt,
that ended nearest the goal) is replayed from the start in a fresh full-maze environment
(the robot's replay through :func:`~ditree_gym.planners.rrt.check_replay`, as the RRT's): it must reach
the goal (a failure: run through) with the planner's states, or
:class:`~ditree_gym.planners.rrt.ReplayMismatch` is raised (a bug, never a result).
"""

from __future__ import annotations

import math
import time

import numpy as np

from ditree_gym import numerics as nx
from ditree_gym.budget import Budget, Meter
from ditree_gym.checks import check_positive_int, check_seed
from ditree_gym.envs.dynamics import first_event
from ditree_gym.envs.scenarios import Scenario
from ditree_gym.metrics import path_length
from ditree_gym.planners.params import MPC_TIMEOUT_STEPS
from ditree_gym.planners.proposer import ActionProposer, check_proposer, proposer_identity, proposer_name
from ditree_gym.planners.results import PlanResult
from ditree_gym.planners.rrt import check_replay
from ditree_gym.robots.base import EdgeBatch, Robot, RobotSpec, as_robot

#: What a policy-MPC run records as ``params["planner"]`` and inside its ``proposer_identity``.
PLANNER_NAME = "policy-mpc"


class PolicyMPC:
    """The proposer alone in closed loop toward the goal, restarted from the start on a collision, a
    flip or a timeout, until the budget is spent (see the module docstring).

    Arguments: ``problem`` (a scenario name, a :class:`~ditree_gym.envs.scenarios.Scenario` or a live
    :class:`~ditree_gym.robots.base.Robot` of one scenario), ``proposer`` (an
    :class:`~ditree_gym.planners.proposer.ActionProposer`: the learned sampler is the point; the
    uniform-control proposer gives a random-torque controller, a floor), ``seed`` (non-negative int),
    ``timeout_steps`` (env steps after which an attempt that has neither reached the goal nor
    collided is restarted; default :data:`~ditree_gym.planners.params.MPC_TIMEOUT_STEPS`), ``record``
    (extra entries for the result's ``params``, e.g. agent and rs), ``robot`` (which robot a scenario
    is planned for: a :class:`~ditree_gym.robots.base.RobotSpec`, a name or its identity dict; None:
    the Ant; with a live Robot as ``problem``, None or its own spec). The planner's ``robot`` is the
    live robot, ``scenario`` its scenario.

    :meth:`plan` returns a :class:`~ditree_gym.planners.results.PlanResult`: ``success``, ``status``
    (``"goal"``, ``"time"`` or ``"iterations"``), the replayed ``snapshots`` and ``actions`` of the
    successful attempt (of a failure: the valid prefix of the attempt that came nearest the goal, up to
    that state), ``iterations`` (sampler queries), ``tree_size`` (1 + attempts: every attempt is a
    branch from the start, so the result's tree arrays draw all of them, ``tree_parent`` 0 for each),
    ``time_breakdown`` (proposer, physics, replay, rest), and ``stats``: ``attempts``, ``collisions``,
    ``flips``, ``timeouts``, ``abandoned`` (the attempt cut by the budget, 0 or 1), ``proposer_calls``,
    ``env_steps``, ``longest_attempt`` (env steps), ``nearest_goal_distance`` (units, from the torso
    to the goal, over every valid state), ``cpu_time`` and ``cpu_time_to_solution``.

    ``params`` records ``planner = "policy-mpc"`` and ``timeout_steps``, ``dgb`` 1 and, as
    ``edge_steps``, the timeout (the longest stretch executed from one start), the budget's entries
    (:meth:`Budget.record <ditree_gym.budget.Budget.record>`) and the robot's
    (:meth:`Robot.record <ditree_gym.robots.base.Robot.record>`: for the Ant ``env_revision`` and
    ``mujoco``, as before robots existed); the run's ``proposer_identity`` is the sampler's with
    ``planner`` and ``timeout_steps`` added, so a policy-MPC result never has the identity of a DiTree
    run (:data:`~ditree_gym.planners.results.IDENTITY_KEYS`) and is never reused as one.
    """

    def __init__(self, problem: "Robot | Scenario | str", proposer: ActionProposer, *, seed: int = 42,
                 timeout_steps: int = MPC_TIMEOUT_STEPS, record: dict | None = None,
                 robot: "RobotSpec | str | dict | None" = None):
        self.robot = as_robot(problem, robot)
        self.scenario = self.robot.scenario
        check_proposer(proposer)
        self.proposer = proposer
        self.seed = check_seed(seed)
        self.timeout_steps = check_positive_int("timeout_steps", timeout_steps)
        h = int(proposer.action_horizon)
        if self.timeout_steps < h:
            raise ValueError(f"timeout_steps must be at least the proposer's action horizon ({h} env steps per "
                             f"query), got {timeout_steps!r}")
        self.record = dict(record or {})

    def identity(self) -> dict:
        """The run's ``proposer_identity``: the proposer's, with this planner and its timeout added."""
        return dict(proposer_identity(self.proposer), planner=PLANNER_NAME, timeout_steps=self.timeout_steps)

    def params(self, budget: Budget) -> dict:
        p = self.proposer
        return dict(
            self.record, planner=PLANNER_NAME, scenario=self.scenario.name, seed=self.seed, dgb=1.0,
            rs=self.record.get("rs"), proposer=self.record.get("proposer", proposer_name(p)),
            **budget.record(),
            timeout_steps=self.timeout_steps, edge_steps=self.timeout_steps, batch=1,
            history=int(p.history), chunk=int(p.chunk), action_horizon=int(p.action_horizon),
            **self.robot.record(), problem=self.scenario.identity(),
            proposer_identity=self.identity(),
            platform=dict(nx.platform_record()),  # not identity: says where a run was made
        )

    def plan(self, budget: "Budget | float | None" = None, iterations: int | None = None) -> PlanResult:
        """Run attempts until one reaches the goal or the budget is spent; return the verified result.

        As the RRT, on one BLAS thread and one torch thread (:func:`ditree_gym.numerics.single_threaded`).
        """
        budget = Budget.of(budget, iterations)
        with nx.single_threaded():
            return self._search(budget)

    def _search(self, budget: Budget) -> PlanResult:
        """Query, execute and judge until an attempt reaches the goal or the budget's meter says stop."""
        run = _Search(self, budget.start())
        with self.robot.edges(1) as edge:
            while (status := run.meter.spent(run.queries)) is None:
                if run.steps == 0:  # no attempt in progress
                    run.new_attempt(edge)
                if run.judge(*run.execute(edge, run.propose())) == "goal":
                    status = "goal"
                    break
        return run.result(status, budget)


class _Search:
    """One policy-MPC search in progress (:meth:`PolicyMPC._search`): the current attempt (its states,
    actions, history and previous action), the counters, the nearest failure and the solution.

    An attempt's states after each action are kept in ``states[:steps]`` (its actions in
    ``actions[:steps]``); ``steps`` 0 means no attempt is in progress.
    """

    def __init__(self, mpc: PolicyMPC, meter: Meter):
        self.mpc, self.meter = mpc, meter
        robot, proposer = mpc.robot, mpc.proposer
        self.robot, self.proposer = robot, proposer
        self.H, self.h, self.C, self.T = (int(proposer.history), int(proposer.action_horizon), int(proposer.chunk),
                                          mpc.timeout_steps)
        self.goal_xy = np.asarray(mpc.scenario.goal_xy, dtype=np.float64)
        self.target = self.goal_xy[None]
        # The RRT's second stream is its proposer's; the target is fixed here, so only that one is drawn.
        self.rng = np.random.default_rng(np.random.SeedSequence(mpc.seed).spawn(2)[1])
        self.root = robot.start_state()
        self.start_xy = robot.xy(self.root)
        self.slot = np.zeros(1, dtype=np.int64)  # the one edge in flight
        self.states = np.empty((self.T, robot.layout.size))  # the current attempt's states after each action
        self.actions = np.empty((self.T, robot.action_dim))

        self.t_prop = self.t_phys = 0.0
        self.queries = self.attempts = self.collisions = self.flips = self.timeouts = self.env_steps = self.longest = 0
        self.attempt_xy: list[np.ndarray] = []  # every attempt's executed xy (the result's "tree")
        # A failure's trajectory: the valid prefix, of any attempt, ending in the state nearest the goal.
        self.best = {"dist": math.inf, "actions": np.empty((0, robot.action_dim)), "xy": np.empty((0, 2)), "end": None}
        self.solution = None  # (actions, xy, end state) of the attempt that reached the goal
        self.t_solution = self.cpu_solution = None
        self.steps = 0  # env steps of the current attempt; 0: no attempt in progress
        self.history = self.prev = None

    # ----- one query -------------------------------------------------------------------------------
    def new_attempt(self, edge: EdgeBatch) -> None:
        """Start an attempt from the start state exactly as the env resets: no history, a zero previous action."""
        self.attempts += 1
        edge.load(0, self.root)
        self.history = np.tile(self.robot.features(self.root[None]), (self.H, 1))
        self.prev = np.zeros(self.robot.action_dim)

    def propose(self) -> np.ndarray:
        """The proposer's chunk (C, A) for the attempt's last H states, its previous action and the goal."""
        self.queries += 1
        query = self.robot.proposal_query(self.history[None], self.prev[None], self.target)
        t0 = time.perf_counter()
        chunk = self.proposer.propose(query, self.rng)
        self.t_prop += time.perf_counter() - t0
        chunk = np.asarray(chunk, dtype=np.float64)
        want = (1, self.C, self.robot.action_dim)
        if chunk.shape != want:
            raise ValueError(f"proposer {proposer_name(self.proposer)} returned shape {chunk.shape} for 1 query, "
                             f"expected {want}")
        if not np.all(np.isfinite(chunk)):
            raise ValueError(f"proposer {proposer_name(self.proposer)} returned NaN or inf actions")
        return chunk[0]

    def execute(self, edge: EdgeBatch, chunk: np.ndarray) -> tuple[int, int, int, str]:
        """Execute the chunk's first ``action_horizon`` actions (fewer where the timeout comes first) into
        ``states[s0:s1]``; returns ``(s0, s1, t, event)``, the chunk's first event at its step ``t``
        (:func:`~ditree_gym.envs.dynamics.first_event`)."""
        t0 = time.perf_counter()
        n = min(self.h, self.T - self.steps)
        s0, s1 = self.steps, self.steps + n
        self.actions[s0:s1] = self.robot.clip(chunk[:n])
        codes = edge.step(self.slot, self.actions[None, s0:s1], [self.states[s0:s1]])[0]
        self.env_steps += n
        t_event, event = first_event(codes, self.robot.at_goal(self.robot.xy(self.states[s0:s1])))
        self.t_phys += time.perf_counter() - t0
        return s0, s1, t_event, event

    def judge(self, s0: int, s1: int, t_event: int, event: str) -> str:
        """Keep what the chunk ``states[s0:s1]`` gave (a solution, a nearer failure) and end the attempt at
        a goal, a collision, a flip or its timeout; returns the chunk's event (``"running"``: none)."""
        valid_to = s1 if event == "running" else s0 + t_event + (1 if event == "goal" else 0)
        if event == "goal":
            self._commit_solution(valid_to)
        elif valid_to > s0:
            self._keep_nearest(s0, valid_to)
        if event in ("goal", "collision", "flip") or s1 == self.T:
            stop = valid_to if event == "goal" else (s0 + t_event + 1 if event != "running" else s1)
            self._end_attempt(stop, event)
        else:
            self._continue_attempt(s0, s1)
        return event

    def _commit_solution(self, valid_to: int) -> None:
        self.solution = (self.actions[:valid_to].copy(), self.robot.xy(self.states[:valid_to]).copy(),
                         self.states[valid_to - 1].copy())
        self.t_solution, self.cpu_solution = self.meter.elapsed(), self.meter.cpu()

    def _keep_nearest(self, s0: int, valid_to: int) -> None:
        """The nearest valid state to the goal so far (a failure's trajectory)."""
        dist = np.linalg.norm(self.robot.xy(self.states[s0:valid_to]) - self.goal_xy, axis=1)
        j = int(np.argmin(dist))
        if dist[j] < self.best["dist"]:
            self.best = {"dist": float(dist[j]), "actions": self.actions[: s0 + j + 1].copy(),
                         "xy": self.robot.xy(self.states[: s0 + j + 1]).copy(), "end": self.states[s0 + j].copy()}

    def _end_attempt(self, stop: int, event: str) -> None:
        self.attempt_xy.append(self.robot.xy(self.states[:stop]).copy())  # a collision's last state drawn too
        self.longest = max(self.longest, stop)
        self.collisions += event == "collision"
        self.flips += event == "flip"
        self.timeouts += event == "running"
        self.steps = 0

    def _continue_attempt(self, s0: int, s1: int) -> None:
        self.steps = s1
        self.history = np.concatenate([self.history, self.robot.features(self.states[s0:s1])])[-self.H :]
        self.prev = self.actions[s1 - 1].copy()

    # ----- the result ------------------------------------------------------------------------------
    def result(self, status: str, budget: Budget) -> PlanResult:
        """The replay-verified :class:`PlanResult` of the search that ended with ``status``."""
        robot = self.robot
        abandoned = int(self.steps > 0)
        if abandoned:  # the attempt the budget cut: drawn, not counted as an outcome
            self.attempt_xy.append(robot.xy(self.states[: self.steps]).copy())
            self.longest = max(self.longest, self.steps)

        success = self.solution is not None
        best = self.best
        out_actions, out_xy, end = self.solution if success else (best["actions"], best["xy"], best["end"])
        t2 = time.perf_counter()
        # The replay must pass through every state's xy and end in the planner's last state (none: no action).
        snapshots, identical = check_replay(robot, self.mpc.seed, out_actions, np.vstack([self.start_xy[None], out_xy]),
                                            [len(out_actions)] if end is not None else [],
                                            [end] if end is not None else [], success, who="policy")
        t_replay = time.perf_counter() - t2

        attempt_xy, start_xy = self.attempt_xy, self.start_xy
        ends = [a[-1] if len(a) else start_xy for a in attempt_xy]
        tree_xy = np.vstack([start_xy[None]] + [e[None] for e in ends]).astype(np.float32)
        offsets = np.concatenate([[0, 0], np.cumsum([len(a) for a in attempt_xy])]).astype(np.int64)
        edge_xy = np.concatenate([np.empty((0, 2))] + attempt_xy).astype(np.float32)
        wall = self.meter.elapsed()
        t_prop, t_phys = self.t_prop, self.t_phys
        return PlanResult(
            success=success, status=status, snapshots=snapshots, actions=out_actions,
            length=path_length(robot.xy(snapshots)), wall_time=wall, time_to_solution=self.t_solution,
            iterations=self.queries, tree_size=1 + len(attempt_xy),
            time_breakdown={"proposer": t_prop, "physics": t_phys, "replay": t_replay,
                            "rest": max(0.0, wall - t_prop - t_phys - t_replay)},
            params=self.mpc.params(budget),
            stats={"attempts": self.attempts, "collisions": self.collisions, "flips": self.flips,
                   "timeouts": self.timeouts, "abandoned": abandoned, "proposer_calls": self.queries,
                   "env_steps": self.env_steps, "longest_attempt": self.longest,
                   "nearest_goal_distance": 0.0 if success else (None if best["end"] is None else best["dist"]),
                   "cpu_time": self.meter.cpu(), "cpu_time_to_solution": self.cpu_solution,
                   "time_polls": self.meter.time_polls},
            replay_identical=identical,
            tree_xy=tree_xy, tree_parent=np.array([-1] + [0] * len(attempt_xy), dtype=np.int32),
            tree_edge_xy=edge_xy, tree_edge_offsets=offsets,
        )

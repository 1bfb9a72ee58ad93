"""The learned policy alone, as a closed-loop controller: the learning-only baseline (``policy-mpc``).

DiTree's paper argues that its sampler needs the tree: a learned policy executed alone, in closed
loop toward the goal (its repository has such an MPC planner), is the baseline it beats. This module
runs that baseline on the same problems, through the same sampler, dynamics and checks as
:class:`~ditree_gym.planners.rrt.KinodynamicRRT`, so that the difference between the two results is
what the tree adds.

One *attempt* (a rollout) starts from the scenario's start state (the env's reset: standing at rest,
no history, a zero previous action). Every ``action_horizon`` env steps the proposer is asked for a
chunk of actions given the attempt's last H states, the previous action, the goal's xy as the
target (DGB 1 by construction: nothing else is ever steered to) and the local map around the torso;
the first ``action_horizon`` actions are executed through the true dynamics
(:func:`~ditree_gym.envs.dynamics.run_actions`, the project's one step loop) with the collision disk
and the flip test judged at every physics sub-step (:func:`~ditree_gym.envs.dynamics.step_codes`,
:func:`~ditree_gym.envs.dynamics.first_event`). An attempt ends

* at the goal: the search stops, the attempt is the solution;
* at a collision or a flip: the attempt is discarded and the next one starts from the start state;
* after ``timeout_steps`` env steps without either (the policy wanders or stalls): likewise.

Attempts follow one another until the goal is reached or the budget is spent. Nothing carries over
from one attempt to the next but the random streams, so restarts are what a user of the policy
alone would do: reset and try again.

Budget. :class:`~ditree_gym.planners.rrt.Budget`, as the RRT's: seconds on the wall or CPU clock
and/or ``iterations``, which here count *sampler queries* (one proposer call, then
``action_horizon`` env steps), the unit of the controller's work, as an edge is the RRT's (an attempt
can be one query or hundreds, so counting attempts would not bound the compute). The budget is
checked before every query; an attempt cut by it is recorded as abandoned.

Randomness. ``SeedSequence(seed)`` gives the proposer's stream (the RRT spawns two streams, targets
and proposer; the target here is fixed, so only the proposer's is drawn, from the same spawn): under
an iteration budget the same seed gives the same run bit for bit, and a run under a time budget is a
prefix of that same sequence of queries.

Verification. The returned trajectory (a success, or for a failure the valid prefix, of any attempt,
that ended nearest the goal) is replayed from the start in a fresh full-maze environment
(:func:`~ditree_gym.planners.rrt.check_replay`, as the RRT's): it must reach the goal (a failure: run through) with the
planner's states, or :class:`~ditree_gym.planners.rrt.ReplayMismatch` is raised (a bug, never a result).
"""

from __future__ import annotations

import math
import time

import mujoco
import numpy as np

from ditree_gym import numerics as nx
from ditree_gym.envs.dynamics import ACTION_DIM, SNAPSHOT_SPEC, AntDynamics, first_event, run_actions, step_codes
from ditree_gym.envs.scenarios import Scenario, get_scenario
from ditree_gym.envs.validity import StateValidity
from ditree_gym.metrics import path_length
from ditree_gym.params import ENV_REVISION
from ditree_gym.planners.params import MPC_TIMEOUT_STEPS
from ditree_gym.planners.proposer import ActionProposer, check_proposer, proposer_identity, proposer_name
from ditree_gym.planners.results import PlanResult
from ditree_gym.planners.rrt import _CLOCK_FUNCS, Budget, check_positive_int, check_replay, check_seed
from ditree_gym.sampler.query import ProposalQuery

#: What a policy-MPC run records as ``params["planner"]`` and inside its ``proposer_identity``.
PLANNER_NAME = "policy-mpc"


class PolicyMPC:
    """The proposer alone in closed loop toward the goal, restarted from the start on a collision, a
    flip or a timeout, until the budget is spent (see the module docstring).

    Arguments: ``scenario`` (a name or a :class:`~ditree_gym.envs.scenarios.Scenario`), ``proposer``
    (an :class:`~ditree_gym.planners.proposer.ActionProposer`: the learned sampler is the point; the
    uniform-control proposer gives a random-torque controller, a floor), ``seed`` (non-negative int),
    ``timeout_steps`` (env steps after which an attempt that has neither reached the goal nor
    collided is restarted; default :data:`~ditree_gym.planners.params.MPC_TIMEOUT_STEPS`), ``record``
    (extra entries for the result's ``params``, e.g. agent and rs).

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
    ``edge_steps``, the timeout (the longest stretch executed from one start); the run's
    ``proposer_identity`` is the sampler's with ``planner`` and ``timeout_steps`` added, so a
    policy-MPC result never has the identity of a DiTree run
    (:data:`~ditree_gym.planners.results.IDENTITY_KEYS`) and is never reused as one.
    """

    def __init__(self, scenario: "Scenario | str", proposer: ActionProposer, *, seed: int = 42,
                 timeout_steps: int = MPC_TIMEOUT_STEPS, record: dict | None = None):
        self.scenario = get_scenario(scenario)
        check_proposer(proposer)
        self.proposer = proposer
        self.seed = check_seed(seed)
        self.timeout_steps = check_positive_int("timeout_steps", timeout_steps)
        h = int(proposer.action_horizon)
        if self.timeout_steps < h:
            raise ValueError(f"timeout_steps must be at least the proposer's action horizon ({h} env steps per "
                             f"query), got {timeout_steps!r}")
        self.validity = StateValidity(self.scenario.maze, self.scenario.goal_xy)
        self.dynamics = AntDynamics()
        self.record = dict(record or {})

    def identity(self) -> dict:
        """The run's ``proposer_identity``: the proposer's, with this planner and its timeout added."""
        return dict(proposer_identity(self.proposer), planner=PLANNER_NAME, timeout_steps=self.timeout_steps)

    def params(self, budget: Budget) -> dict:
        p = self.proposer
        return dict(
            self.record, planner=PLANNER_NAME, scenario=self.scenario.name, seed=self.seed, dgb=1.0,
            rs=self.record.get("rs"), proposer=self.record.get("proposer", proposer_name(p)),
            budget_seconds=budget.seconds, budget_iterations=budget.iterations, budget_clock=budget.clock,
            timeout_steps=self.timeout_steps, edge_steps=self.timeout_steps, batch=1,
            history=int(p.history), chunk=int(p.chunk), action_horizon=int(p.action_horizon),
            env_revision=ENV_REVISION, mujoco=mujoco.__version__, problem=self.scenario.identity(),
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
        t_start, cpu_start = time.perf_counter(), time.process_time()
        clock = _CLOCK_FUNCS[budget.clock]
        deadline = clock() + budget.seconds if budget.seconds is not None else math.inf
        max_iter = budget.iterations if budget.iterations is not None else math.inf

        dyn, validity, maze, proposer = self.dynamics, self.validity, self.scenario.maze, self.proposer
        model, fs, layout = dyn.model, dyn.frame_skip, dyn.layout
        qp, qv, x0 = layout.qpos, layout.qvel, layout.qpos.start
        H, h, C, T = int(proposer.history), int(proposer.action_horizon), int(proposer.chunk), self.timeout_steps
        goal_xy = np.asarray(self.scenario.goal_xy, dtype=np.float64)
        # The RRT's second stream is its proposer's; the target is fixed here, so only that one is drawn.
        proposer_rng = np.random.default_rng(np.random.SeedSequence(self.seed).spawn(2)[1])

        root = dyn.initial_snapshot(self.scenario.start_xy)
        data = mujoco.MjData(model)
        states = np.empty((T, layout.size))  # the current attempt's states after each action
        actions = np.empty((T, ACTION_DIM))
        torso = np.empty((h * fs, 7))
        target = goal_xy[None]

        t_prop = t_phys = 0.0
        n_iter = attempts = collisions = flips = timeouts = env_steps = longest = 0
        status = None
        attempt_xy: list[np.ndarray] = []  # every attempt's executed xy (the result's "tree")
        # A failure's trajectory: the valid prefix, of any attempt, ending in the state nearest the goal.
        best = {"dist": math.inf, "actions": np.empty((0, ACTION_DIM)), "xy": np.empty((0, 2)), "end": None}
        solution = None  # (actions, xy, end snapshot) of the attempt that reached the goal
        t_solution = cpu_solution = None
        steps = 0  # env steps of the current attempt; 0: no attempt in progress
        hq = hv = prev = None

        while True:
            if clock() >= deadline:
                status = "time"
                break
            if n_iter >= max_iter:
                status = "iterations"
                break
            if steps == 0:  # a new attempt, from the start state exactly as the env resets
                attempts += 1
                mujoco.mj_setState(model, data, root, SNAPSHOT_SPEC)
                hq, hv, prev = np.tile(root[qp], (H, 1)), np.tile(root[qv], (H, 1)), np.zeros(ACTION_DIM)
            n_iter += 1

            newest = hq[-1:]
            query = ProposalQuery(qpos=hq[None], qvel=hv[None], prev_action=prev[None], target_xy=target,
                                  local_map=maze.local_map(newest[:, :2], heading=nx.heading(newest[:, 3:7])))
            t0 = time.perf_counter()
            chunk = proposer.propose(query, proposer_rng)
            t1 = time.perf_counter()
            t_prop += t1 - t0
            chunk = np.asarray(chunk, dtype=np.float64)
            if chunk.shape != (1, C, ACTION_DIM):
                raise ValueError(f"proposer {proposer_name(proposer)} returned shape {chunk.shape} for 1 query, "
                                 f"expected {(1, C, ACTION_DIM)}")
            if not np.all(np.isfinite(chunk)):
                raise ValueError(f"proposer {proposer_name(proposer)} returned NaN or inf actions")
            n = min(h, T - steps)
            s0, s1 = steps, steps + n
            actions[s0:s1] = np.clip(chunk[0, :n], -1.0, 1.0)
            run_actions(model, data, actions[s0:s1], fs, states[s0:s1], torso)
            env_steps += n
            xy = states[s0:s1, x0 : x0 + 2]
            t_event, event = first_event(step_codes(validity, torso[: n * fs], fs), validity.at_goal(xy))
            t_phys += time.perf_counter() - t1

            valid_to = s1 if event == "running" else s0 + t_event + (1 if event == "goal" else 0)
            if event == "goal":
                solution = (actions[:valid_to].copy(), states[:valid_to, x0 : x0 + 2].copy(),
                            states[valid_to - 1].copy())
                t_solution, cpu_solution = time.perf_counter() - t_start, time.process_time() - cpu_start
            elif valid_to > s0:  # the nearest valid state to the goal so far (a failure's trajectory)
                dist = np.linalg.norm(states[s0:valid_to, x0 : x0 + 2] - goal_xy, axis=1)
                j = int(np.argmin(dist))
                if dist[j] < best["dist"]:
                    best = {"dist": float(dist[j]), "actions": actions[: s0 + j + 1].copy(),
                            "xy": states[: s0 + j + 1, x0 : x0 + 2].copy(), "end": states[s0 + j].copy()}
            if event in ("goal", "collision", "flip") or s1 == T:
                stop = valid_to if event == "goal" else (s0 + t_event + 1 if event != "running" else s1)
                attempt_xy.append(states[:stop, x0 : x0 + 2].copy())  # a collision's last state drawn too
                longest = max(longest, stop)
                collisions += event == "collision"
                flips += event == "flip"
                timeouts += event == "running"
                steps = 0
                if event == "goal":
                    status = "goal"
                    break
                continue
            steps = s1
            hq = np.concatenate([hq, states[s0:s1, qp]])[-H:]
            hv = np.concatenate([hv, states[s0:s1, qv]])[-H:]
            prev = actions[s1 - 1].copy()

        abandoned = int(steps > 0)
        if abandoned:  # the attempt the budget cut: drawn, not counted as an outcome
            attempt_xy.append(states[:steps, x0 : x0 + 2].copy())
            longest = max(longest, steps)

        success = solution is not None
        out_actions, out_xy, end = solution if success else (best["actions"], best["xy"], best["end"])
        t2 = time.perf_counter()
        # The replay must pass through every state's xy and end in the planner's last state (none: no action).
        snapshots, identical = check_replay(self.scenario, self.seed, out_actions, np.vstack([root[None, x0 : x0 + 2], out_xy]),
                                            [len(out_actions)] if end is not None else [],
                                            [end] if end is not None else [], success, who="policy")
        t_replay = time.perf_counter() - t2

        start_xy = root[x0 : x0 + 2]
        ends = [a[-1] if len(a) else start_xy for a in attempt_xy]
        tree_xy = np.vstack([start_xy[None]] + [e[None] for e in ends]).astype(np.float32)
        offsets = np.concatenate([[0, 0], np.cumsum([len(a) for a in attempt_xy])]).astype(np.int64)
        edge_xy = np.concatenate([np.empty((0, 2))] + attempt_xy).astype(np.float32)
        wall = time.perf_counter() - t_start
        return PlanResult(
            success=success, status=status, snapshots=snapshots, actions=out_actions,
            length=path_length(snapshots[:, x0 : x0 + 2]), wall_time=wall, time_to_solution=t_solution,
            iterations=n_iter, tree_size=1 + len(attempt_xy),
            time_breakdown={"proposer": t_prop, "physics": t_phys, "replay": t_replay,
                            "rest": max(0.0, wall - t_prop - t_phys - t_replay)},
            params=self.params(budget),
            stats={"attempts": attempts, "collisions": collisions, "flips": flips, "timeouts": timeouts,
                   "abandoned": abandoned, "proposer_calls": n_iter, "env_steps": env_steps,
                   "longest_attempt": longest,
                   "nearest_goal_distance": 0.0 if success else (None if best["end"] is None else best["dist"]),
                   "cpu_time": time.process_time() - cpu_start, "cpu_time_to_solution": cpu_solution},
            replay_identical=identical,
            tree_xy=tree_xy, tree_parent=np.array([-1] + [0] * len(attempt_xy), dtype=np.int32),
            tree_edge_xy=edge_xy, tree_edge_offsets=offsets,
        )

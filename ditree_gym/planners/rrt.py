"""Kinodynamic RRT over the Ant's full state, with a pluggable action proposer (DiTree's planner).

Each iteration grows one edge: a steering target is drawn (the goal with probability DGB, else a
uniform point in the maze bounds), the tree node nearest to it in xy is taken, and an edge of up
to ``edge_steps`` env steps is grown from that node's saved MuJoCo snapshot. Every
``action_horizon`` steps the proposer is asked for a chunk of actions given the edge's current
state (its last H states, the previous action, the target and the local map), and the first
``action_horizon`` of them are executed through the true dynamics with the collision disk and
the flip test checked at every physics sub-step. An edge that collides or flips is discarded
whole; one that completes adds its end state to the tree; one that reaches the goal ends the
search, unless the planner is *anytime*: then it goes on growing the tree until the budget is
spent and returns the shortest path to the goal it found (an RRT does not rewire, so later
solutions are other branches, found by more search; the equal-compute comparison's "one long run").

Batching. ``batch`` edges are grown side by side in slots. In each *round* one ``propose`` call
answers every live edge, then each live edge executes its actions in its own persistent
``MjData`` (no state restore between rounds), then the collision, flip and goal tests run
vectorised over all sub-steps of all edges. A slot whose edge ended is refilled at once, from the
tree as it stands then. Slots are processed in index order and the tree is only changed between
rounds, so a seed fixes the run: under an iteration budget the same seed gives the same trajectory
bit for bit, and a wall-clock run is a prefix of that same sequence of edges. ``physics_threads``
steps the edges of a round in threads (MuJoCo releases the GIL; each edge owns its ``MjData``):
the same results, less elapsed time. Every env step, here as in ``AntDynamics.propagate``, the
gym env and the replay, runs :func:`~ditree_gym.envs.dynamics.run_actions`.

Revisions (``planners/params.py``). Revision 1 (the default, the committed study's) is the above
with 16 edges in flight. Revision 2 grows one edge at a time, so each iteration's nearest node is
chosen from a tree holding every earlier outcome, and retires from the nearest-node search a node
whose edges failed ``RETIRE_AFTER_FAILURES`` times; it is recorded as ``planner_revision``.

Guided planning (``guided=True``, revision 2 only, beyond the paper; recorded as ``guidance``): a
workspace lead (:mod:`~ditree_gym.planners.guidance`), the cost-to-go to the goal through the
free space of the collision disk, computed before planning (an unreachable goal is refused then).
With probability DGB an edge grows from the node of least cost-to-go toward its lead target, a
few cells ahead along the route and in sight, instead of from the node nearest the goal toward the
goal itself (behind a wall, most such edges walk into it); otherwise it is the paper's exploration
step (a uniform target, the node nearest to it). See :class:`~ditree_gym.planners.guidance.GuidedChoice`.

Randomness. ``SeedSequence(seed)`` is split into two streams, one for steering targets and one
handed to the proposer, so a proposer drawing more or fewer numbers never shifts the targets.

Verification. The returned trajectory (a success, or for a failure the path to the node nearest the
goal) is replayed from the start in a fresh full-maze environment (:func:`~ditree_gym.envs.planning.replay`);
the replay must reach the goal (or, for a failure, run through) with the planner's states. A
mismatch raises :class:`ReplayMismatch`: it is a bug, never a result.
"""

from __future__ import annotations

import contextlib
import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import mujoco
import numpy as np

from ditree_gym import numerics as nx
from ditree_gym.envs.dynamics import ACTION_DIM, SNAPSHOT_SPEC, AntDynamics, first_event, run_actions, step_codes
from ditree_gym.envs.planning import replay
from ditree_gym.envs.scenarios import Scenario, get_scenario
from ditree_gym.envs.validity import VALID, StateValidity
from ditree_gym.metrics import path_length
from ditree_gym.params import ENV_REVISION
from ditree_gym.planners.guidance import GuidedChoice, lead_for
from ditree_gym.planners.nearest import GridNearest
from ditree_gym.planners.params import (DEFAULT_PLANNER_REVISION, EDGE_BATCH, EDGE_STEPS, GUIDED_TRIES, LEAD_LOOKAHEAD,
                                       LEAD_RESOLUTION, PLANNER_REVISIONS, REPLAY_ATOL, RETIRE_AFTER_FAILURES)
from ditree_gym.planners.proposer import ActionProposer, check_proposer, proposer_identity, proposer_name
from ditree_gym.planners.results import PlanResult
from ditree_gym.sampler.query import ProposalQuery


class ReplayMismatch(RuntimeError):
    """The planner's trajectory did not replay as planned in a fresh environment (a bug, never a result)."""


#: Clocks a time budget can be measured on: ``"wall"`` (elapsed time, what a user waits) or
#: ``"cpu"`` (the planning process's CPU time: the same on a busy machine as on an idle one, so a
#: study run beside other work gives each candidate the compute it would get alone).
CLOCKS = ("wall", "cpu")
_CLOCK_FUNCS = {"wall": time.perf_counter, "cpu": time.process_time}


@dataclass(frozen=True)
class Budget:
    """A planning budget: ``seconds`` on ``clock`` and/or ``iterations`` (edges attempted); the first spent ends the run."""

    seconds: float | None = None
    iterations: int | None = None
    clock: str = "cpu"  # what every command line defaults to (study, plan, benchmarks)

    def __post_init__(self):
        if self.clock not in CLOCKS:
            raise ValueError(f"budget clock must be one of {CLOCKS}, got {self.clock!r}")
        if self.seconds is None and self.iterations is None:
            raise ValueError("no planning budget: give seconds (e.g. budget=120) and/or iterations")
        if self.seconds is not None:
            s = self.seconds
            if isinstance(s, bool) or not isinstance(s, (int, float, np.integer, np.floating)) or not (math.isfinite(s) and s > 0):
                raise ValueError(f"the time budget must be a positive number of seconds, got {s!r}")
            object.__setattr__(self, "seconds", float(s))
        if self.iterations is not None:
            n = self.iterations
            if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
                raise ValueError(f"the iteration budget must be a positive integer, got {n!r}")
            object.__setattr__(self, "iterations", int(n))

    @classmethod
    def of(cls, budget: "Budget | float | None" = None, iterations: int | None = None) -> "Budget":
        """A Budget from a Budget, a number of seconds or None, with ``iterations`` added or replaced."""
        if isinstance(budget, Budget):
            return budget if iterations is None else cls(budget.seconds, iterations, budget.clock)
        return cls(seconds=budget, iterations=iterations)

    def as_dict(self) -> dict:
        return {"seconds": self.seconds, "iterations": self.iterations, "clock": self.clock}


def check_unit_interval(label: str, value) -> float:
    """``value`` as a float in [0, 1], or a ValueError naming ``label``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or not 0.0 <= value <= 1.0:
        raise ValueError(f"{label} must be a number in [0, 1], got {value!r}")
    return float(value)


def check_positive_int(label: str, value) -> int:
    """``value`` as a positive int, or a ValueError naming ``label``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{label} must be a positive integer, got {value!r}")
    return int(value)


def check_revision(revision) -> int:
    """``revision`` as one of :data:`~ditree_gym.planners.params.PLANNER_REVISIONS`, or a ValueError."""
    if isinstance(revision, bool) or not isinstance(revision, (int, np.integer)) or int(revision) not in PLANNER_REVISIONS:
        raise ValueError(f"revision must be one of {PLANNER_REVISIONS} (planners/params.py), got {revision!r}")
    return int(revision)


def check_batch(revision: int, batch) -> int:
    """Edges in flight for planner ``revision``: ``batch``, or the revision's own when None (16 for
    revision 1, one for revision 2, which takes no other); a ValueError for anything else."""
    if batch is None:
        return EDGE_BATCH if revision == 1 else 1
    batch = check_positive_int("batch", batch)
    if revision == 2 and batch != 1:
        raise ValueError(f"revision 2 grows one edge at a time (batch 1, planners/params.py), got batch={batch!r}; "
                         f"edges in flight side by side are revision 1")
    return batch


def check_seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)


class _Tree:
    """Nodes as parallel lists; xy in the nearest-neighbour index (node i is point i).

    A node keeps what the search needs: its end-state snapshot (to grow from), the proposer's history,
    its edge's actions and its edge's xy (for the figures and the replay check), about 3 KB; the
    edge's full states (64 x 150 float64, 77 KB) are not kept, because the returned trajectory's
    states are rebuilt by replaying its actions, which the result must pass anyway.
    """

    def __init__(self):
        self.nn = GridNearest()
        self.snapshot: list[np.ndarray] = []
        self.hist_qpos: list[np.ndarray] = []
        self.hist_qvel: list[np.ndarray] = []
        self.prev_action: list[np.ndarray] = []
        self.parent: list[int] = []
        self.edge_actions: list[np.ndarray] = []
        self.edge_xy: list[np.ndarray] = []

    def __len__(self) -> int:
        return len(self.parent)

    def add(self, xy, snapshot, hist_qpos, hist_qvel, prev_action, parent, edge_actions, edge_xy) -> int:
        i = self.nn.add(xy)
        self.snapshot.append(snapshot)
        self.hist_qpos.append(hist_qpos)
        self.hist_qvel.append(hist_qvel)
        self.prev_action.append(prev_action)
        self.parent.append(int(parent))
        self.edge_actions.append(edge_actions)
        self.edge_xy.append(edge_xy)
        return i

    def chain(self, node: int) -> list[int]:
        """Nodes from the root's first child down to ``node``."""
        out = []
        while node > 0:
            out.append(node)
            node = self.parent[node]
        return out[::-1]


class KinodynamicRRT:
    """DiTree's kinodynamic RRT on one scenario with one proposer (see the module docstring).

    Arguments: ``scenario`` (name or :class:`~ditree_gym.envs.scenarios.Scenario`), ``proposer``
    (an :class:`~ditree_gym.planners.proposer.ActionProposer`), ``dgb`` (probability of steering to
    the goal, in [0, 1]), ``seed``, ``edge_steps`` (env steps per edge), ``batch`` (edges grown side
    by side), ``record`` (extra entries for the result's ``params``, e.g. agent and rs), ``anytime``
    (keep searching after the first solution until the budget is spent and return the shortest
    solution; ``stats["improvements"]`` lists each new best as ``[cpu s, wall s, length]``),
    ``revision`` (the planner revision, ``planners/params.py``: 1, the committed study's, by
    default; 2 grows the tree one edge at a time), ``physics_threads`` (threads stepping the edges
    of a round, results unchanged; only with ``batch`` > 1). ``batch`` defaults to the revision's
    own (16, resp. 1; revision 2 takes no other). ``guided``: workspace-guided targets and node
    choice (module docstring; revision 2 only; default off, the paper's planner).
    """

    def __init__(self, scenario: "Scenario | str", proposer: ActionProposer, *, dgb: float = 0.85, seed: int = 42,
                 edge_steps: int = EDGE_STEPS, batch: int | None = None, record: dict | None = None,
                 anytime: bool = False, revision: int = DEFAULT_PLANNER_REVISION, physics_threads: int = 1,
                 guided: bool = False):
        self.scenario = get_scenario(scenario)
        if not isinstance(anytime, (bool, np.bool_)):
            raise ValueError(f"anytime must be True or False, got {anytime!r}")
        self.anytime = bool(anytime)
        check_proposer(proposer)
        self.proposer = proposer
        self.dgb = check_unit_interval("DGB", dgb)
        self.seed = check_seed(seed)
        self.revision = check_revision(revision)
        self.edge_steps, self.batch = check_positive_int("edge_steps", edge_steps), check_batch(self.revision, batch)
        self.physics_threads = check_positive_int("physics_threads", physics_threads)
        self.validity = StateValidity(self.scenario.maze, self.scenario.goal_xy)
        self.dynamics = AntDynamics()
        self.record = dict(record or {})
        if not isinstance(guided, (bool, np.bool_)):
            raise ValueError(f"guided must be True or False, got {guided!r}")
        self.guided = bool(guided)
        if self.guided and self.revision != 2:
            raise ValueError(f"guided planning grows one edge at a time: it needs planner revision 2, got {self.revision}")
        # Built (and the goal's reachability checked) now, before any planning.
        self.lead = lead_for(self.scenario, resolution=LEAD_RESOLUTION, lookahead=LEAD_LOOKAHEAD) if self.guided else None

    def params(self, budget: Budget) -> dict:
        p = self.proposer
        # ``anytime`` is recorded only when set, so first-solution runs keep the identity they always had.
        extra = {"anytime": True} if self.anytime else {}
        # Likewise the revision, from 2 on: a run without it (every committed result) is revision 1.
        if self.revision != 1:
            extra["planner_revision"] = self.revision
        if self.guided:  # recorded only when on: an unguided run keeps the identity it always had
            extra["guidance"] = {"lead": "grid-dijkstra", "resolution": LEAD_RESOLUTION, "lookahead": LEAD_LOOKAHEAD,
                                 "tries": GUIDED_TRIES}
        return dict(
            self.record, **extra, scenario=self.scenario.name, seed=self.seed, dgb=self.dgb, proposer=self.record.get("proposer", proposer_name(p)),
            budget_seconds=budget.seconds, budget_iterations=budget.iterations, budget_clock=budget.clock,
            edge_steps=self.edge_steps,
            batch=self.batch, history=int(p.history), chunk=int(p.chunk), action_horizon=int(p.action_horizon),
            env_revision=ENV_REVISION, mujoco=mujoco.__version__, problem=self.scenario.identity(), proposer_identity=proposer_identity(p),
            platform=dict(nx.platform_record()),  # not identity: says where a run was made (docs/reproduction.md)
            **({"physics_threads": self.physics_threads} if self.physics_threads > 1 else {}),  # not identity either: same result
        )

    # ----- the search ----------------------------------------------------------------------------
    def plan(self, budget: "Budget | float | None" = None, iterations: int | None = None) -> PlanResult:
        """Grow the tree until the goal is reached or the budget is spent; return the verified result.

        The search runs on one BLAS thread and one torch thread whatever the caller set (restored
        afterwards, :func:`ditree_gym.numerics.single_threaded`): faster at these batch sizes, and
        the only setting under which torch numerics are repeatable.
        """
        budget = Budget.of(budget, iterations)
        # Physics threads: MuJoCo's mj_step releases the GIL, and every edge owns its MjData and
        # its rows of the slot arrays, so the edges of a round step side by side with the same
        # results as one after another (the elapsed time falls, the CPU time does not).
        threads = self.physics_threads if self.batch > 1 else 1
        with nx.single_threaded(), (ThreadPoolExecutor(threads) if threads > 1 else contextlib.nullcontext()) as pool:
            return self._search(budget, pool)

    def _search(self, budget: Budget, pool: ThreadPoolExecutor | None = None) -> PlanResult:
        t_start, cpu_start = time.perf_counter(), time.process_time()
        clock = _CLOCK_FUNCS[budget.clock]  # the budget's clock; reported times are wall-clock
        deadline = clock() + budget.seconds if budget.seconds is not None else math.inf
        max_iter = budget.iterations if budget.iterations is not None else math.inf

        dyn, validity, maze, proposer = self.dynamics, self.validity, self.scenario.maze, self.proposer
        model, fs, layout = dyn.model, dyn.frame_skip, dyn.layout
        qp, qv = layout.qpos, layout.qvel
        x0 = qp.start
        S, B, L, H = layout.size, self.batch, self.edge_steps, int(proposer.history)
        h, C = int(proposer.action_horizon), int(proposer.chunk)
        lo, hi = maze.bounds
        goal_xy = self.scenario.goal_xy
        target_rng, proposer_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(self.seed).spawn(2))

        tree = _Tree()
        root = dyn.initial_snapshot(self.scenario.start_xy)
        tree.add(root[x0 : x0 + 2], root, np.tile(root[qp], (H, 1)), np.tile(root[qv], (H, 1)), np.zeros(ACTION_DIM),
                 -1, np.empty((0, ACTION_DIM)), np.empty((0, 2)))

        datas = [mujoco.MjData(model) for _ in range(B)]
        live = np.zeros(B, dtype=bool)
        slot_node = np.zeros(B, dtype=np.int64)
        slot_steps = np.zeros(B, dtype=np.int64)
        slot_target = np.zeros((B, 2))
        slot_hq = np.zeros((B, H, qp.stop - qp.start))
        slot_hv = np.zeros((B, H, qv.stop - qv.start))
        slot_prev = np.zeros((B, ACTION_DIM))
        slot_states = np.zeros((B, L, S))
        slot_actions = np.zeros((B, L, ACTION_DIM))
        sub = np.empty((B, h * fs, 7))
        new_xy = np.empty((B, h, 2))

        t_prop = t_phys = 0.0
        n_iter = rounds = kept = collided = flipped = env_steps = retired = 0
        failures: dict[int, int] = {}  # revision 2: failed edges (collision or flip) per start node
        retire_after = RETIRE_AFTER_FAILURES if self.revision >= 2 else 0
        goal_node, t_solution, cpu_solution, status = None, None, None, None
        best = None  # anytime mode: the shortest goal edge so far (parent, actions, xy, end snapshot, path cost)
        cost = [0.0]  # anytime mode: xy length of the path from the root to each node
        improvements: list[list[float]] = []
        guide = GuidedChoice(self.lead, self.dgb, (lo, hi), GUIDED_TRIES) if self.guided else None
        if guide is not None:
            guide.add(0, tree.nn.points[0])

        while True:
            if clock() >= deadline:
                status = "time"
                break
            for i in np.flatnonzero(~live):  # refill free slots, in slot order, from the current tree
                if n_iter >= max_iter:
                    break
                n_iter += 1
                if guide is None:
                    target = goal_xy if target_rng.random() < self.dgb else target_rng.uniform(lo, hi)
                    node = tree.nn.nearest(target)
                else:
                    node, target = guide.choose(tree.nn, target_rng)
                mujoco.mj_setState(model, datas[i], tree.snapshot[node], SNAPSHOT_SPEC)
                slot_target[i] = target
                slot_node[i], slot_steps[i] = node, 0
                slot_hq[i], slot_hv[i], slot_prev[i] = tree.hist_qpos[node], tree.hist_qvel[node], tree.prev_action[node]
                live[i] = True
            idx = np.flatnonzero(live)
            if idx.size == 0:
                status = "iterations"
                break
            k = idx.size
            rounds += 1

            # One proposer call for every live edge.
            newest = slot_hq[idx, -1]
            query = ProposalQuery(qpos=slot_hq[idx], qvel=slot_hv[idx], prev_action=slot_prev[idx],
                                  target_xy=slot_target[idx], local_map=maze.local_map(newest[:, :2], heading=nx.heading(newest[:, 3:7])))
            t0 = time.perf_counter()
            chunk = proposer.propose(query, proposer_rng)
            t1 = time.perf_counter()
            t_prop += t1 - t0
            chunk = np.asarray(chunk, dtype=np.float64)
            if chunk.shape != (k, C, ACTION_DIM):
                raise ValueError(f"proposer {proposer_name(proposer)} returned shape {chunk.shape} for {k} queries, "
                                 f"expected {(k, C, ACTION_DIM)}")
            if not np.all(np.isfinite(chunk)):
                raise ValueError(f"proposer {proposer_name(proposer)} returned NaN or inf actions")
            acts = np.clip(chunk[:, :h], -1.0, 1.0)

            # Physics: each live edge steps its own MjData (dynamics.run_actions, the project's one
            # step loop); sub-step torso poses go to `sub`, judged for all edges in one call.
            n_exec = np.minimum(h, L - slot_steps[idx])

            def physics(js, idx=idx, n_exec=n_exec, acts=acts):
                for j in js:
                    i, n, s0 = idx[j], int(n_exec[j]), int(slot_steps[idx[j]])
                    states, sj = slot_states[i], sub[j]
                    slot_actions[i, s0 : s0 + n] = acts[j, :n]
                    run_actions(model, datas[i], acts[j, :n], fs, states[s0 : s0 + n], sj)
                    new_xy[j, :n] = states[s0 : s0 + n, x0 : x0 + 2]
                    if n < h:  # pad with the last pose; masked below
                        sj[n * fs :] = sj[n * fs - 1]
                        new_xy[j, n:] = new_xy[j, n - 1]

            if pool is None or k < 2:
                physics(range(k))
            else:  # edges interleaved over the threads; each writes only its own slots' arrays
                list(pool.map(physics, [range(t, k, self.physics_threads) for t in range(self.physics_threads)]))
            env_steps += int(n_exec.sum())
            done = np.arange(h)[None, :] < n_exec[:, None]
            codes = np.where(done, step_codes(validity, sub[:k].reshape(k * h * fs, 7), fs).reshape(k, h), VALID)
            at_goal = validity.at_goal(new_xy[:k]) & done
            t_phys += time.perf_counter() - t1

            # Outcomes, in slot order: discard collisions, advance, commit completed edges, stop at the goal.
            for j in range(k):
                i = idx[j]
                t_event, event = first_event(codes[j], at_goal[j])
                if event in ("collision", "flip"):
                    live[i] = False
                    if event == "flip":
                        flipped += 1
                    else:
                        collided += 1
                    if retire_after:  # revision 2: a node whose edges keep failing leaves the nearest-node search
                        n_fail = failures.get(int(slot_node[i]), 0) + 1
                        failures[int(slot_node[i])] = n_fail
                        if n_fail == retire_after and len(tree) - len(tree.nn.retired) > 1:
                            tree.nn.retire(int(slot_node[i]))
                            retired += 1
                            if guide is not None:
                                guide.retire(int(slot_node[i]))
                    continue
                reached = event == "goal"
                s0 = int(slot_steps[i])
                s1 = s0 + (t_event + 1 if reached else int(n_exec[j]))
                states = slot_states[i]
                slot_hq[i] = np.concatenate([slot_hq[i], states[s0:s1, qp]])[-H:]
                slot_hv[i] = np.concatenate([slot_hv[i], states[s0:s1, qv]])[-H:]
                slot_prev[i] = slot_actions[i, s1 - 1]
                slot_steps[i] = s1
                if reached or s1 == L:
                    live[i] = False
                    kept += 1
                    edge_xy, parent = states[:s1, x0 : x0 + 2].copy(), int(slot_node[i])
                    if self.anytime:
                        edge_cost = cost[parent] + path_length(np.concatenate([tree.nn.points[parent][None], edge_xy]))
                        if reached:
                            # A goal edge is a solution, not a node: growing from inside the goal disk
                            # would only waste the goal-biased iterations that follow.
                            if best is None or edge_cost < best["cost"]:
                                if best is None:
                                    t_solution, cpu_solution = time.perf_counter() - t_start, time.process_time() - cpu_start
                                best = {"parent": parent, "actions": slot_actions[i, :s1].copy(), "xy": edge_xy,
                                        "snapshot": states[s1 - 1].copy(), "cost": edge_cost}
                                improvements.append([time.process_time() - cpu_start, time.perf_counter() - t_start,
                                                     edge_cost])
                            continue
                        cost.append(edge_cost)
                    node = tree.add(states[s1 - 1, x0 : x0 + 2], states[s1 - 1].copy(), slot_hq[i].copy(), slot_hv[i].copy(),
                                    slot_prev[i].copy(), parent, slot_actions[i, :s1].copy(), edge_xy)
                    if guide is not None:
                        guide.add(node, states[s1 - 1, x0 : x0 + 2])
                    if reached:
                        goal_node = node
                        t_solution, cpu_solution = time.perf_counter() - t_start, time.process_time() - cpu_start
                        break
            if goal_node is not None:
                status = "goal"
                break

        ended_by = status  # what stopped the search; an anytime run that found the goal still reports "goal"

        # The trajectory: to the goal (an anytime run's shortest goal edge), or to the node nearest the goal.
        success = goal_node is not None or best is not None
        if best is not None:
            status = "goal"
        end = goal_node if goal_node is not None else best["parent"] if best is not None else tree.nn.brute_force(goal_xy)
        chain = tree.chain(end)
        edges_a = [tree.edge_actions[c] for c in chain] + ([best["actions"]] if best is not None else [])
        edges_xy = [tree.edge_xy[c] for c in chain] + ([best["xy"]] if best is not None else [])
        node_states = [tree.snapshot[c] for c in chain] + ([best["snapshot"]] if best is not None else [])
        actions = np.concatenate([np.empty((0, ACTION_DIM))] + edges_a)
        planned_xy = np.concatenate([root[None, x0 : x0 + 2]] + edges_xy)
        ends = np.cumsum([len(a) for a in edges_a]).astype(np.int64)  # state index of each node

        t2 = time.perf_counter()
        snapshots, identical = self._verify(actions, planned_xy, ends, node_states, success)
        t_replay = time.perf_counter() - t2

        xy = tree.nn.points.astype(np.float32)
        offsets = np.concatenate([[0], np.cumsum([len(e) for e in tree.edge_xy])]).astype(np.int64)
        edge_xy = np.concatenate(tree.edge_xy).astype(np.float32)
        wall = time.perf_counter() - t_start
        return PlanResult(
            success=success, status=status, snapshots=snapshots, actions=actions,
            length=path_length(snapshots[:, x0 : x0 + 2]), wall_time=wall, time_to_solution=t_solution,
            iterations=n_iter, tree_size=len(tree),
            time_breakdown={"proposer": t_prop, "physics": t_phys, "replay": t_replay,
                            "rest": max(0.0, wall - t_prop - t_phys - t_replay)},
            params=self.params(budget),
            stats={"rounds": rounds, "proposer_calls": rounds, "edges_kept": kept, "edges_collided": collided,
                   "edges_flipped": flipped, "edges_abandoned": int(live.sum()), "env_steps": env_steps,
                   **({"nodes_retired": retired} if self.revision >= 2 else {}),
                   "cpu_time": time.process_time() - cpu_start, "cpu_time_to_solution": cpu_solution,
                   **({"improvements": improvements, "ended_by": ended_by} if self.anytime else {})},
            replay_identical=identical,
            tree_xy=xy, tree_parent=np.asarray(tree.parent, dtype=np.int32), tree_edge_xy=edge_xy, tree_edge_offsets=offsets,
        )

    def _verify(self, actions: np.ndarray, planned_xy: np.ndarray, ends: np.ndarray, node_states: list,
                success: bool) -> tuple[np.ndarray, bool]:
        """Replay ``actions`` from the start; raise unless it is the planned trajectory (:func:`check_replay`)."""
        return check_replay(self.scenario, self.seed, actions, planned_xy, ends, node_states, success)


def check_replay(scenario: Scenario, seed: int, actions: np.ndarray, planned_xy: np.ndarray, ends, node_states,
                 success: bool, who: str = "planner") -> tuple[np.ndarray, bool]:
    """Replay ``actions`` (T, 8) from ``scenario``'s start in a fresh environment; raise
    :class:`ReplayMismatch` unless it is the planned trajectory.

    The planner (``who``, for the messages) kept each state's xy (``planned_xy``, (T + 1, 2), maze
    units, world) and full snapshots at some of them (``node_states``, the states at step indices
    ``ends``): the replay must end as planned (the goal for a ``success``, no event otherwise) and
    match both. Returns the replayed snapshots (the result's states) and whether they match bit for bit.
    """
    rep = replay(scenario, actions)
    expected = "goal" if success else "running"
    where = f"{scenario.name}, seed {seed}, {len(actions)} actions"
    if rep.status != expected:
        raise ReplayMismatch(f"{where}: the {who}'s trajectory replays with status {rep.status!r}, expected {expected!r}")
    if len(rep.snapshots) != len(planned_xy):
        raise ReplayMismatch(f"{where}: replay has {len(rep.snapshots)} states, the {who} {len(planned_xy)}")
    ends = np.asarray(ends, dtype=np.int64)
    nodes = np.asarray(node_states, dtype=np.float64).reshape(len(ends), rep.snapshots.shape[1])
    got_xy, got_nodes = rep.xy, rep.snapshots[ends]
    if np.array_equal(got_xy, planned_xy) and np.array_equal(got_nodes, nodes):
        return rep.snapshots, True
    diff = max(float(np.max(np.abs(got_xy - planned_xy))), float(np.max(np.abs(got_nodes - nodes), initial=0.0)))
    if diff > REPLAY_ATOL:
        raise ReplayMismatch(f"{where}: replayed states differ from the {who}'s by up to {diff:g}")
    return rep.snapshots, False


def plan_rrt(scenario: "Scenario | str", proposer: ActionProposer, budget: "Budget | float | None" = None, *,
             iterations: int | None = None, dgb: float = 0.85, seed: int = 42, **kwargs) -> PlanResult:
    """One-call form: ``KinodynamicRRT(scenario, proposer, dgb=..., seed=..., **kwargs).plan(budget, iterations)``."""
    return KinodynamicRRT(scenario, proposer, dgb=dgb, seed=seed, **kwargs).plan(budget, iterations)

"""Kinodynamic RRT over a robot's full state, with a pluggable action proposer (DiTree's planner).

The planner knows no robot: it receives a live :class:`~ditree_gym.robots.base.Robot` (the Ant by
default), which steps the edges, judges every step and builds the proposer's queries.

Each iteration grows one edge: a steering target is drawn (the goal with probability DGB, else a
uniform point in the maze bounds), the tree node nearest to it in xy is taken, and an edge of up
to ``edge_steps`` env steps is grown from that node's saved state. Every
``action_horizon`` steps the proposer is asked for a chunk of actions given the edge's current
state (its last H states, the previous action, the target and the local map), and the first
``action_horizon`` of them are executed through the robot's true dynamics (the Ant: the collision disk and
the flip test checked at every physics sub-step). An edge that collides or flips is discarded
whole; one that completes adds its end state to the tree; one that reaches the goal ends the
search, unless the planner is *anytime*: then it goes on growing the tree until the budget is
spent and returns the shortest path to the goal it found (an RRT does not rewire, so later
solutions are other branches, found by more search; the equal-compute comparison's "one long run").

Batching. ``batch`` edges are grown side by side in slots. In each *round* one ``propose`` call
answers every live edge, then each live edge executes its actions in its own persistent
slot of the robot's :class:`~ditree_gym.robots.base.EdgeBatch` (the Ant: its own ``MjData``, no
state restore between rounds; the collision and flip tests vectorised over all sub-steps of all
edges), then the goal test runs over all of them. A slot whose edge ended is refilled at once, from the
tree as it stands then. Slots are processed in index order and the tree is only changed between
rounds, so a seed fixes the run: under an iteration budget the same seed gives the same trajectory
bit for bit, and a wall-clock run is a prefix of that same sequence of edges. ``physics_threads``
steps the edges of a round in threads (the Ant: MuJoCo releases the GIL; each edge owns its
``MjData``): the same results, less elapsed time.

The search is one loop of named steps (:class:`_Search`): *refill* free slots (choose node and
target), *propose* (one proposer call for every live edge), *step* (the robot advances and judges
them), *commit* (discard failures, add completed edges, stop at the goal) and, once the budget
(:class:`~ditree_gym.budget.Budget`, polled through its meter) or the goal ends it, *assemble* the
verified result. Revision 2's retirement and anytime search are small hooks of *commit*.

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
goal) is replayed from the start in a fresh environment (``robot.replay``; the Ant: the full-maze gym env);
the replay must reach the goal (or, for a failure, run through) with the planner's states. A
mismatch raises :class:`ReplayMismatch`: it is a bug, never a result.
"""

from __future__ import annotations

import time

import numpy as np

from ditree_gym import numerics as nx
from ditree_gym.budget import Budget
from ditree_gym.checks import check_flag, check_positive_int, check_seed, check_unit_interval
from ditree_gym.envs.dynamics import first_event
from ditree_gym.envs.scenarios import Scenario
from ditree_gym.metrics import path_length
from ditree_gym.planners.guidance import GuidedChoice, lead_for
from ditree_gym.planners.nearest import GridNearest
from ditree_gym.planners.params import (DEFAULT_PLANNER_REVISION, EDGE_BATCH, GUIDED_TRIES, PLANNER_REVISIONS,
                                        REPLAY_ATOL, RETIRE_AFTER_FAILURES)
from ditree_gym.planners.proposer import ActionProposer, check_proposer, proposer_identity, proposer_name
from ditree_gym.planners.results import PlanResult
from ditree_gym.robots.base import EdgeBatch, Robot, RobotSpec, as_robot

__all__ = ["Budget", "KinodynamicRRT", "ReplayMismatch", "check_batch", "check_replay", "check_revision", "plan_rrt"]


class ReplayMismatch(RuntimeError):
    """The planner's trajectory did not replay as planned in a fresh environment (a bug, never a result)."""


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


class _Tree:
    """Nodes as parallel lists; xy in the nearest-neighbour index (node i is point i).

    A node keeps what the search needs: its end state (to grow from), the proposer's history (the
    robot's :meth:`~ditree_gym.robots.base.Robot.features` of its last states), its edge's actions
    and its edge's xy (for the figures and the replay check), about 3 KB for the Ant; the edge's
    full states (64 x 150 float64, 77 KB) are not kept, because the returned trajectory's states
    are rebuilt by replaying its actions, which the result must pass anyway.
    """

    def __init__(self):
        self.nn = GridNearest()
        self.state: list[np.ndarray] = []
        self.history: list[np.ndarray] = []
        self.prev_action: list[np.ndarray] = []
        self.parent: list[int] = []
        self.edge_actions: list[np.ndarray] = []
        self.edge_xy: list[np.ndarray] = []

    def __len__(self) -> int:
        return len(self.parent)

    def add(self, xy, state, history, prev_action, parent, edge_actions, edge_xy) -> int:
        i = self.nn.add(xy)
        self.state.append(state)
        self.history.append(history)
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
    """DiTree's kinodynamic RRT on one problem with one proposer (see the module docstring).

    Arguments: ``problem`` (a live :class:`~ditree_gym.robots.base.Robot`, or a scenario name or
    :class:`~ditree_gym.envs.scenarios.Scenario`, planned with ``robot``: a
    :class:`~ditree_gym.robots.base.RobotSpec` or a robot name, default the Ant), ``proposer`` (an
    :class:`~ditree_gym.planners.proposer.ActionProposer`), ``dgb`` (probability of steering to the
    goal, in [0, 1]), ``seed``, ``edge_steps`` (env steps per edge; None: the robot's own),
    ``batch`` (edges grown side by side), ``record`` (extra entries for the result's ``params``,
    e.g. agent and rs), ``anytime`` (keep searching after the first solution until the budget is
    spent and return the shortest solution; ``stats["improvements"]`` lists each new best as
    ``[cpu s, wall s, length]``), ``revision`` (the planner revision, ``planners/params.py``: 1, the
    committed study's, by default; 2 grows the tree one edge at a time), ``physics_threads``
    (threads stepping the edges of a round, results unchanged; only with ``batch`` > 1). ``batch``
    defaults to the revision's own (16, resp. 1; revision 2 takes no other). ``guided``:
    workspace-guided targets and node choice (module docstring; revision 2 only; default off, the
    paper's planner).
    """

    def __init__(self, problem: "Robot | Scenario | str", proposer: ActionProposer, *, dgb: float = 0.85,
                 seed: int = 42, edge_steps: int | None = None, batch: int | None = None, record: dict | None = None,
                 anytime: bool = False, revision: int = DEFAULT_PLANNER_REVISION, physics_threads: int = 1,
                 guided: bool = False, robot: "RobotSpec | str | None" = None):
        self.robot = as_robot(problem, robot)
        self.scenario = self.robot.scenario
        self.anytime = check_flag("anytime", anytime)
        check_proposer(proposer)
        self.proposer = proposer
        self.dgb = check_unit_interval("DGB", dgb)
        self.seed = check_seed(seed)
        self.revision = check_revision(revision)
        self.edge_steps = check_positive_int("edge_steps", self.robot.spec.edge_steps if edge_steps is None else edge_steps)
        self.batch = check_batch(self.revision, batch)
        self.physics_threads = check_positive_int("physics_threads", physics_threads)
        self.record = dict(record or {})
        self.guided = check_flag("guided", guided)
        if self.guided and self.revision != 2:
            raise ValueError(f"guided planning grows one edge at a time: it needs planner revision 2, got {self.revision}")
        # Built (and the goal's reachability checked) now, before any planning.
        spec = self.robot.spec
        self.lead = lead_for(self.scenario, radius=self.robot.collision_radius, resolution=spec.lead_resolution,
                             lookahead=spec.lead_lookahead) if self.guided else None

    def params(self, budget: Budget) -> dict:
        p = self.proposer
        # ``anytime`` is recorded only when set, so first-solution runs keep the identity they always had.
        extra = {"anytime": True} if self.anytime else {}
        # Likewise the revision, from 2 on: a run without it (every committed result) is revision 1.
        if self.revision != 1:
            extra["planner_revision"] = self.revision
        if self.guided:  # recorded only when on: an unguided run keeps the identity it always had
            spec = self.robot.spec
            extra["guidance"] = {"lead": "grid-dijkstra", "resolution": spec.lead_resolution,
                                 "lookahead": spec.lead_lookahead, "tries": GUIDED_TRIES}
        return dict(
            self.record, **extra, scenario=self.scenario.name, seed=self.seed, dgb=self.dgb, proposer=self.record.get("proposer", proposer_name(p)),
            **budget.record(), edge_steps=self.edge_steps,
            batch=self.batch, history=int(p.history), chunk=int(p.chunk), action_horizon=int(p.action_horizon),
            **self.robot.record(), problem=self.scenario.identity(), proposer_identity=proposer_identity(p),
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
        threads = self.physics_threads if self.batch > 1 else 1
        with nx.single_threaded(), self.robot.edges(self.batch, threads) as edges:
            return _Search(self, budget, edges).run()


class _Search:
    """One run of :class:`KinodynamicRRT`: the tree, the slots of the edges in flight, the counters,
    and the loop's named steps (refill, propose, step, commit, assemble; see the module docstring)."""

    def __init__(self, rrt: KinodynamicRRT, budget: Budget, edges: EdgeBatch):
        self.rrt, self.budget, self.edges = rrt, budget, edges
        self.meter = budget.start()
        robot, proposer = rrt.robot, rrt.proposer
        self.robot, self.proposer = robot, proposer
        self.H, self.h, self.C = int(proposer.history), int(proposer.action_horizon), int(proposer.chunk)
        self.bounds = rrt.scenario.maze.bounds
        self.goal_xy = rrt.scenario.goal_xy
        self.target_rng, self.proposer_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(rrt.seed).spawn(2))

        A, B, L = robot.action_dim, rrt.batch, rrt.edge_steps
        self.root = robot.start_state()
        self.tree = _Tree()
        self.tree.add(robot.xy(self.root), self.root, np.tile(robot.features(self.root[None]), (self.H, 1)),
                      np.zeros(A), -1, np.empty((0, A)), np.empty((0, 2)))
        self.live = np.zeros(B, dtype=bool)
        self.slot_node = np.zeros(B, dtype=np.int64)
        self.slot_steps = np.zeros(B, dtype=np.int64)
        self.slot_target = np.zeros((B, 2))
        self.slot_hist = np.zeros((B,) + self.tree.history[0].shape)
        self.slot_prev = np.zeros((B, A))
        self.slot_states = np.zeros((B, L, robot.layout.size))
        self.slot_actions = np.zeros((B, L, A))

        self.t_prop = self.t_phys = 0.0
        self.n_iter = self.rounds = self.kept = self.collided = self.flipped = self.env_steps = self.retired = 0
        self.failures: dict[int, int] = {}  # revision 2: failed edges (collision or flip) per start node
        self.retire_after = RETIRE_AFTER_FAILURES if rrt.revision >= 2 else 0
        self.goal_node = self.t_solution = self.cpu_solution = None
        self.best = None  # anytime mode: the shortest goal edge so far (parent, actions, xy, end state, path cost)
        self.cost = [0.0]  # anytime mode: xy length of the path from the root to each node
        self.improvements: list[list[float]] = []
        self.guide = GuidedChoice(rrt.lead, rrt.dgb, self.bounds, GUIDED_TRIES) if rrt.guided else None
        if self.guide is not None:
            self.guide.add(0, self.tree.nn.points[0])

    def run(self) -> PlanResult:
        while True:
            if self.meter.out_of_time():
                status = "time"
                break
            self.refill()
            idx = np.flatnonzero(self.live)
            if idx.size == 0:
                status = "iterations"
                break
            self.rounds += 1
            acts = self.propose(idx)
            codes, at_goal, n_exec = self.step(idx, acts)
            if self.commit(idx, codes, at_goal, n_exec):
                status = "goal"
                break
        return self.assemble(status)

    # ----- the loop's steps ----------------------------------------------------------------------
    def refill(self) -> None:
        """Start an edge in every free slot, in slot order, from the tree as it stands (an iteration each)."""
        tree, rrt = self.tree, self.rrt
        for i in np.flatnonzero(~self.live):
            if self.meter.out_of_iterations(self.n_iter):
                break
            self.n_iter += 1
            if self.guide is None:
                target = self.goal_xy if self.target_rng.random() < rrt.dgb else self.target_rng.uniform(*self.bounds)
                node = tree.nn.nearest(target)
            else:
                node, target = self.guide.choose(tree.nn, self.target_rng)
            self.edges.load(i, tree.state[node])
            self.slot_target[i] = target
            self.slot_node[i], self.slot_steps[i] = node, 0
            self.slot_hist[i], self.slot_prev[i] = tree.history[node], tree.prev_action[node]
            self.live[i] = True

    def propose(self, idx: np.ndarray) -> np.ndarray:
        """One proposer call for the live edges ``idx`` (k,) -> (k, h, A) actions in the robot's bounds."""
        proposer, k = self.proposer, idx.size
        query = self.robot.proposal_query(self.slot_hist[idx], self.slot_prev[idx], self.slot_target[idx])
        t0 = time.perf_counter()
        chunk = proposer.propose(query, self.proposer_rng)
        self.t_prop += time.perf_counter() - t0
        chunk = np.asarray(chunk, dtype=np.float64)
        want = (k, self.C, self.robot.action_dim)
        if chunk.shape != want:
            raise ValueError(f"proposer {proposer_name(proposer)} returned shape {chunk.shape} for {k} queries, "
                             f"expected {want}")
        if not np.all(np.isfinite(chunk)):
            raise ValueError(f"proposer {proposer_name(proposer)} returned NaN or inf actions")
        return self.robot.clip(chunk[:, : self.h])

    def step(self, idx: np.ndarray, acts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The robot executes ``acts`` (k, h, A) on the live edges ``idx``: (codes (k, h), at_goal (k, h), n_exec (k,))."""
        t1 = time.perf_counter()
        h, L = self.h, self.rrt.edge_steps
        # Python ints and lists: a plan makes this call per env step or two, on one to 16 edges.
        starts = self.slot_steps[idx].tolist()
        counts = [min(h, L - s0) for s0 in starts]
        slot_actions, slot_states, xy = self.slot_actions, self.slot_states, self.robot.xy
        out = []
        for j, (i, s0, n) in enumerate(zip(idx.tolist(), starts, counts)):
            slot_actions[i, s0 : s0 + n] = acts[j, :n]
            out.append(slot_states[i, s0 : s0 + n])
        codes = self.edges.step(idx, acts, out)
        new_xy = np.empty((idx.size, h, 2))
        for j, states in enumerate(out):
            n = len(states)
            new_xy[j, :n] = xy(states)
            if n < h:
                new_xy[j, n:] = new_xy[j, n - 1]  # padding, masked below
        n_exec = np.array(counts, dtype=np.int64)
        self.env_steps += sum(counts)
        at_goal = self.robot.at_goal(new_xy)
        if min(counts, default=h) < h:
            at_goal &= np.arange(h)[None, :] < n_exec[:, None]
        self.t_phys += time.perf_counter() - t1
        return codes, at_goal, n_exec

    def commit(self, idx: np.ndarray, codes: np.ndarray, at_goal: np.ndarray, n_exec: np.ndarray) -> bool:
        """Outcomes in slot order: discard collisions, advance, commit completed edges; True at the goal."""
        H, L = self.H, self.rrt.edge_steps
        for j, i in enumerate(idx):
            t_event, event = first_event(codes[j], at_goal[j])
            if event in ("collision", "flip"):
                self.live[i] = False
                if event == "flip":
                    self.flipped += 1
                else:
                    self.collided += 1
                if self.retire_after:
                    self._count_failure(int(self.slot_node[i]))
                continue
            reached = event == "goal"
            s0 = int(self.slot_steps[i])
            s1 = s0 + (t_event + 1 if reached else int(n_exec[j]))
            states = self.slot_states[i]
            self.slot_hist[i] = np.concatenate([self.slot_hist[i], self.robot.features(states[s0:s1])])[-H:]
            self.slot_prev[i] = self.slot_actions[i, s1 - 1]
            self.slot_steps[i] = s1
            if (reached or s1 == L) and self._complete(i, s1, reached):
                return True
        return False

    def _count_failure(self, node: int) -> None:
        """Revision 2: a node whose edges keep failing leaves the nearest-node search."""
        n_fail = self.failures.get(node, 0) + 1
        self.failures[node] = n_fail
        tree = self.tree
        if n_fail == self.retire_after and len(tree) - len(tree.nn.retired) > 1:
            tree.nn.retire(node)
            self.retired += 1
            if self.guide is not None:
                self.guide.retire(node)

    def _complete(self, i: int, s1: int, reached: bool) -> bool:
        """Slot ``i``'s edge ended after ``s1`` steps (in the goal region when ``reached``): add it to
        the tree (anytime: a goal edge is kept as a solution instead); True when the search ends."""
        self.live[i] = False
        self.kept += 1
        states, tree, robot = self.slot_states[i], self.tree, self.robot
        edge_xy, parent = robot.xy(states[:s1]).copy(), int(self.slot_node[i])
        if self.rrt.anytime:
            edge_cost = self.cost[parent] + path_length(np.concatenate([tree.nn.points[parent][None], edge_xy]))
            if reached:
                # A goal edge is a solution, not a node: growing from inside the goal disk
                # would only waste the goal-biased iterations that follow.
                if self.best is None or edge_cost < self.best["cost"]:
                    if self.best is None:
                        self.t_solution, self.cpu_solution = self.meter.elapsed(), self.meter.cpu()
                    self.best = {"parent": parent, "actions": self.slot_actions[i, :s1].copy(), "xy": edge_xy,
                                 "state": states[s1 - 1].copy(), "cost": edge_cost}
                    self.improvements.append([self.meter.cpu(), self.meter.elapsed(), edge_cost])
                return False
            self.cost.append(edge_cost)
        node = tree.add(robot.xy(states[s1 - 1]), states[s1 - 1].copy(), self.slot_hist[i].copy(),
                        self.slot_prev[i].copy(), parent, self.slot_actions[i, :s1].copy(), edge_xy)
        if self.guide is not None:
            self.guide.add(node, robot.xy(states[s1 - 1]))
        if reached:
            self.goal_node = node
            self.t_solution, self.cpu_solution = self.meter.elapsed(), self.meter.cpu()
            return True
        return False

    def assemble(self, status: str) -> PlanResult:
        """The verified result: the path to the goal (an anytime run's shortest goal edge), or to the
        node nearest the goal, replayed from the start; the tree for the figures."""
        ended_by = status  # what stopped the search; an anytime run that found the goal still reports "goal"
        tree, best, robot, rrt = self.tree, self.best, self.robot, self.rrt
        success = self.goal_node is not None or best is not None
        if best is not None:
            status = "goal"
        end = self.goal_node if self.goal_node is not None else best["parent"] if best is not None else tree.nn.brute_force(self.goal_xy)
        chain = tree.chain(end)
        edges_a = [tree.edge_actions[c] for c in chain] + ([best["actions"]] if best is not None else [])
        edges_xy = [tree.edge_xy[c] for c in chain] + ([best["xy"]] if best is not None else [])
        node_states = [tree.state[c] for c in chain] + ([best["state"]] if best is not None else [])
        actions = np.concatenate([np.empty((0, robot.action_dim))] + edges_a)
        planned_xy = np.concatenate([robot.xy(self.root)[None]] + edges_xy)
        ends = np.cumsum([len(a) for a in edges_a]).astype(np.int64)  # state index of each node

        t2 = time.perf_counter()
        snapshots, identical = check_replay(robot, rrt.seed, actions, planned_xy, ends, node_states, success)
        t_replay = time.perf_counter() - t2

        xy = tree.nn.points.astype(np.float32)
        offsets = np.concatenate([[0], np.cumsum([len(e) for e in tree.edge_xy])]).astype(np.int64)
        edge_xy = np.concatenate(tree.edge_xy).astype(np.float32)
        wall = self.meter.elapsed()
        return PlanResult(
            success=success, status=status, snapshots=snapshots, actions=actions,
            length=path_length(robot.xy(snapshots)), wall_time=wall, time_to_solution=self.t_solution,
            iterations=self.n_iter, tree_size=len(tree),
            time_breakdown={"proposer": self.t_prop, "physics": self.t_phys, "replay": t_replay,
                            "rest": max(0.0, wall - self.t_prop - self.t_phys - t_replay)},
            params=rrt.params(self.budget),
            stats={"rounds": self.rounds, "proposer_calls": self.rounds, "edges_kept": self.kept,
                   "edges_collided": self.collided, "edges_flipped": self.flipped,
                   "edges_abandoned": int(self.live.sum()), "env_steps": self.env_steps,
                   **({"nodes_retired": self.retired} if rrt.revision >= 2 else {}),
                   "cpu_time": self.meter.cpu(), "cpu_time_to_solution": self.cpu_solution,
                   "time_polls": self.meter.time_polls,
                   **({"improvements": self.improvements, "ended_by": ended_by} if rrt.anytime else {})},
            replay_identical=identical,
            tree_xy=xy, tree_parent=np.asarray(tree.parent, dtype=np.int32), tree_edge_xy=edge_xy, tree_edge_offsets=offsets,
        )


def check_replay(robot: Robot, seed: int, actions: np.ndarray, planned_xy: np.ndarray, ends, node_states,
                 success: bool, who: str = "planner") -> tuple[np.ndarray, bool]:
    """Replay ``actions`` (T, A) from the start of ``robot``'s scenario in a fresh environment
    (``robot.replay``); raise :class:`ReplayMismatch` unless it is the planned trajectory.

    The planner (``who``, for the messages) kept each state's xy (``planned_xy``, (T + 1, 2), maze
    units, world) and full states at some of them (``node_states``, the states at step indices
    ``ends``): the replay must end as planned (the goal for a ``success``, no event otherwise) and
    match both. Returns the replayed states (the result's) and whether they match bit for bit.
    """
    rep = robot.replay(actions)
    expected = "goal" if success else "running"
    where = f"{robot.scenario.name}, seed {seed}, {len(actions)} actions"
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


def plan_rrt(problem: "Robot | Scenario | str", proposer: ActionProposer, budget: "Budget | float | None" = None, *,
             iterations: int | None = None, dgb: float = 0.85, seed: int = 42, **kwargs) -> PlanResult:
    """One-call form: ``KinodynamicRRT(problem, proposer, dgb=..., seed=..., **kwargs).plan(budget, iterations)``."""
    return KinodynamicRRT(problem, proposer, dgb=dgb, seed=seed, **kwargs).plan(budget, iterations)

"""The kinodynamic RRT: determinism, replay verification, proposer protocol, nearest neighbours, results."""

import numpy as np
import pytest
from conftest import SMALL_MAP

from ditree_gym.envs.planning import Replay, replay
from ditree_gym.envs.scenarios import make_scenario
from ditree_gym.params import SUCCESS_RADIUS
from ditree_gym.planners import (
    Budget,
    KinodynamicRRT,
    PlanResult,
    ProposalQuery,
    ReplayMismatch,
    UniformControlProposer,
    plan_rrt,
)
from ditree_gym.planners.nearest import GridNearest

# The goal one cell east of the start: the uniform proposer solves it in a few dozen edges.
TINY = make_scenario(SMALL_MAP, (1, 1), (1, 2), name="Tiny")
SOLVING_SEED = 1  # a seed whose uniform-control run reaches TINY's goal within the budgets used here; the
#                  tests that rely on it assert that success, so a change of the planner shows up as a failure


@pytest.fixture(scope="module")
def solved():
    return plan_rrt(TINY, UniformControlProposer(), iterations=200, seed=SOLVING_SEED)


class ConstantProposer:
    """Records every query; proposes a constant small torque (the ant stays upright)."""

    name = "constant"

    def __init__(self, history=3, chunk=5, action_horizon=2, value=0.1):
        self.history, self.chunk, self.action_horizon, self.value = history, chunk, action_horizon, value
        self.queries = []

    def propose(self, query, rng):
        self.queries.append(query)
        return np.full((len(query), self.chunk, 8), self.value)


# ----- proposer ------------------------------------------------------------------------------------

def test_uniform_proposer_is_piecewise_constant_and_seeded():
    p = UniformControlProposer(hold_steps=8)
    q = ProposalQuery(np.zeros((3, 1, 15)), np.zeros((3, 1, 14)), np.zeros((3, 8)), np.zeros((3, 2)), np.zeros((3, 20, 20)))
    a = p.propose(q, np.random.default_rng(5))
    assert a.shape == (3, 64, 8) and a.min() >= -1 and a.max() <= 1
    assert np.all(a[:, :8] == a[:, :1]) and not np.all(a[:, 8] == a[:, 7])
    assert np.array_equal(a, p.propose(q, np.random.default_rng(5)))
    assert p.action_horizon == p.chunk == 64 and p.history == 1


def test_queries_carry_history_previous_action_target_and_map():
    prop = ConstantProposer()
    res = KinodynamicRRT(TINY, prop, dgb=1.0, seed=0, edge_steps=6, batch=2).plan(iterations=2)
    assert len(prop.queries) == 3 == res.stats["rounds"]  # 6 steps / horizon 2, one call for both edges
    first, second = prop.queries[0], prop.queries[1]
    assert first.qpos.shape == (2, 3, 15) and first.qvel.shape == (2, 3, 14) and first.local_map.shape == (2, 20, 20)
    root_q = first.qpos[0, 0]
    assert np.all(first.qpos == root_q) and np.all(first.prev_action == 0)  # root: earliest state repeated, no action
    assert np.allclose(first.target_xy, TINY.goal_xy)  # DGB 1: always the goal
    assert np.array_equal(first.local_map[0], TINY.maze.local_map(root_q[:2], 0.0))
    # After two executed actions the history is [root, s1, s2] and the previous action is the one executed.
    edge_states = res.snapshots  # the path to the node nearest the goal: one whole 6-step edge
    assert np.array_equal(second.qpos[0, 0], root_q)
    assert np.array_equal(second.qpos[0, 1:], edge_states[1:3, 1:16])
    assert np.all(second.prev_action == 0.1)


def test_bad_proposers_are_refused():
    class NoAttrs:
        def propose(self, q, rng):
            return None

    with pytest.raises(TypeError, match="not an ActionProposer"):
        KinodynamicRRT(TINY, NoAttrs())
    with pytest.raises(ValueError, match="action_horizon 9 exceeds its chunk 5"):
        KinodynamicRRT(TINY, ConstantProposer(action_horizon=9))
    wrong = ConstantProposer()
    wrong.propose = lambda q, rng: np.zeros((len(q), 4, 8))
    with pytest.raises(ValueError, match="returned shape"):
        KinodynamicRRT(TINY, wrong).plan(iterations=1)
    nan = ConstantProposer(value=np.nan)
    with pytest.raises(ValueError, match="NaN"):
        KinodynamicRRT(TINY, nan).plan(iterations=1)


# ----- bad input ------------------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, message", [
    ({"dgb": -0.1}, "DGB must be a number in \\[0, 1\\]"), ({"dgb": 1.5}, "DGB"), ({"seed": -1}, "seed"),
    ({"edge_steps": 0}, "edge_steps"), ({"batch": 0}, "batch"), ({"anytime": "yes"}, "anytime must be True or False"),
])
def test_bad_planner_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        KinodynamicRRT(TINY, UniformControlProposer(), **kwargs)


@pytest.mark.parametrize("kwargs, message", [
    ({}, "no planning budget"), ({"seconds": 0}, "positive number of seconds"), ({"seconds": -3.0}, "seconds"),
    ({"seconds": float("inf")}, "seconds"), ({"iterations": 0}, "positive integer"), ({"iterations": 2.5}, "integer"),
])
def test_bad_budgets(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Budget(**kwargs)


def test_unknown_scenario_and_missing_budget():
    with pytest.raises(KeyError, match="unknown scenario 'Nope'"):
        KinodynamicRRT("Nope", UniformControlProposer())
    with pytest.raises(ValueError, match="no planning budget"):
        KinodynamicRRT(TINY, UniformControlProposer()).plan()


# ----- determinism ----------------------------------------------------------------------------------

def test_same_seed_same_run_bit_for_bit_and_another_seed_differs():
    a = plan_rrt(TINY, UniformControlProposer(), iterations=24, seed=7)
    b = plan_rrt(TINY, UniformControlProposer(), iterations=24, seed=7)
    c = plan_rrt(TINY, UniformControlProposer(), iterations=24, seed=8)
    assert a.iterations == b.iterations == 24
    for field in ("snapshots", "actions", "tree_xy", "tree_parent", "tree_edge_xy"):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field
    assert not np.array_equal(a.tree_xy[1:4], c.tree_xy[1:4])


def test_a_time_budget_run_is_a_prefix_of_the_iteration_run():
    timed = plan_rrt(TINY, UniformControlProposer(), budget=0.25, seed=3, dgb=0.0)
    assert timed.status in ("time", "goal")  # a fast machine may solve it in time; the prefix holds either way
    counted = plan_rrt(TINY, UniformControlProposer(), iterations=timed.iterations, seed=3, dgb=0.0)
    k = timed.tree_size
    assert counted.tree_size >= k and np.array_equal(counted.tree_xy[:k], timed.tree_xy)


def test_an_anytime_run_keeps_the_shortest_solution_and_is_seeded():
    first = plan_rrt(TINY, UniformControlProposer(), iterations=400, seed=SOLVING_SEED)
    runs = [KinodynamicRRT(TINY, UniformControlProposer(), seed=SOLVING_SEED, anytime=True).plan(iterations=400)
            for _ in range(2)]
    a, b = runs
    assert first.success and first.params.get("anytime") is None  # first-solution runs keep their identity
    assert a.success and a.status == "goal" and a.stats["ended_by"] == "iterations" and a.iterations == 400
    assert a.params["anytime"] is True and a.identity != first.identity
    assert np.array_equal(a.actions, b.actions)
    assert [i[2] for i in a.stats["improvements"]] == [i[2] for i in b.stats["improvements"]]  # [cpu s, wall s, length]
    # The first solution is the first-solution run's; each improvement is shorter than the one before.
    imp = a.stats["improvements"]
    assert imp[0][2] == pytest.approx(first.length, rel=1e-9)
    assert all(later[2] < earlier[2] for earlier, later in zip(imp, imp[1:]))
    assert a.length == pytest.approx(imp[-1][2], rel=1e-9) and a.length <= first.length
    # The returned trajectory is the replay of its actions, to the goal.
    rep = replay(TINY, a.actions)
    assert rep.status == "goal" and np.array_equal(rep.snapshots, a.snapshots)
    # Goal edges are solutions, not nodes: nothing grows from inside the goal disk.
    assert a.tree_size < a.stats["edges_kept"] + 1


# ----- success and its verification -------------------------------------------------------------------

def test_a_success_replays_identically_in_a_fresh_environment(solved):
    assert solved.success and solved.status == "goal" and solved.replay_identical
    rep = replay(TINY, solved.actions)
    assert rep.status == "goal" and np.array_equal(rep.snapshots, solved.snapshots)
    assert rep.length == pytest.approx(solved.length)
    dist = np.linalg.norm(solved.xy - TINY.goal_xy, axis=1)
    assert dist[-1] <= SUCCESS_RADIUS and np.all(dist[:-1] > SUCCESS_RADIUS)  # the goal edge stops at the goal
    assert solved.time_to_solution <= solved.wall_time
    tb = solved.time_breakdown
    assert set(tb) == {"proposer", "physics", "replay", "rest"}
    assert sum(tb.values()) == pytest.approx(solved.wall_time, rel=1e-6)
    assert solved.params["seed"] == SOLVING_SEED and solved.params["proposer"] == "uniform"


def test_the_path_is_the_concatenation_of_edges_along_the_parent_chain(solved):
    chain, node = [], solved.tree_size - 1  # the goal node is the last one added
    while node > 0:
        chain.append(node)
        node = int(solved.tree_parent[node])
    edges = np.concatenate([solved.edge_xy(n) for n in chain[::-1]])
    assert np.array_equal(edges, solved.xy[1:].astype(np.float32))


def test_a_replay_mismatch_is_an_error(monkeypatch):
    from ditree_gym.robots.ant import AntRobot

    def broken(robot, actions):
        rep = replay(robot.scenario, actions)
        return Replay(rep.snapshots, rep.actions, "collision", rep.length)

    monkeypatch.setattr(AntRobot, "replay", broken)
    with pytest.raises(ReplayMismatch, match="replays with status 'collision'"):
        plan_rrt(TINY, UniformControlProposer(), iterations=200, seed=SOLVING_SEED)

    def shifted(robot, actions):
        rep = replay(robot.scenario, actions)
        return Replay(rep.snapshots + 1e-6, rep.actions, rep.status, rep.length)

    monkeypatch.setattr(AntRobot, "replay", shifted)
    with pytest.raises(ReplayMismatch, match="differ from the planner's"):
        plan_rrt(TINY, UniformControlProposer(), iterations=200, seed=SOLVING_SEED)


def test_a_failure_returns_the_path_nearest_the_goal():
    res = plan_rrt(TINY, UniformControlProposer(), iterations=4, seed=0)
    assert not res.success and res.status == "iterations" and res.time_to_solution is None
    nearest = np.argmin(np.linalg.norm(res.tree_xy.astype(float) - TINY.goal_xy, axis=1))
    assert np.allclose(res.xy[-1], res.tree_xy[nearest], atol=1e-5)
    assert res.replay_identical


# ----- results on disk --------------------------------------------------------------------------------

def test_result_save_load_round_trip(solved, tmp_path):
    npz, js = solved.save(tmp_path / "run")
    assert npz.name == "run.npz" and js.name == "run.json"
    back = PlanResult.load(tmp_path / "run", scenario=TINY)  # a full success is checked at its goal
    for field in ("snapshots", "actions", "tree_xy", "tree_parent", "tree_edge_xy", "tree_edge_offsets"):
        assert np.array_equal(getattr(back, field), getattr(solved, field)), field
    assert back.summary() == solved.summary()


def test_loading_an_incomplete_result_fails(solved, tmp_path):
    from ditree_gym.planners import ResultLoadError

    _, js = solved.save(tmp_path / "run")
    js.unlink()
    with pytest.raises(ResultLoadError, match="has no run.json beside it: an interrupted save"):
        PlanResult.load(tmp_path / "run")


# ----- nearest neighbours -----------------------------------------------------------------------------

def test_grid_nearest_equals_brute_force():
    rng = np.random.default_rng(0)
    index = GridNearest(cell=2.0)
    pts = np.concatenate([rng.uniform(-30, 30, (600, 2)), rng.normal(5, 1.5, (600, 2))])
    pts = np.concatenate([pts, pts[:50]])  # exact duplicates: ties must go to the smaller index
    queries = np.concatenate([rng.uniform(-60, 60, (300, 2)), pts[:40], rng.normal(5, 2, (200, 2))])
    for k, p in enumerate(pts):
        index.add(p)
        if k % 25 == 0:  # interleaved with insertions, including a tiny index
            for q in queries[:: 17]:
                assert index.nearest(q) == index.brute_force(q)
    for q in queries:
        d = np.linalg.norm(pts - q, axis=1)
        assert index.nearest(q) == index.brute_force(q) == int(np.flatnonzero(d == d.min())[0])


def test_grid_nearest_needs_points():
    index = GridNearest()
    with pytest.raises(ValueError, match="empty"):
        index.nearest((0, 0))
    with pytest.raises(ValueError, match="finite"):
        index.add((np.nan, 0))

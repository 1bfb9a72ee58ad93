"""Issue 22: the faster paths give the bits of the paths they replaced, threads never change a plan,
and a new planner revision is a new run while the committed results stay revision 1.

The digest table (``tests/test_digests.py``) pins whole plans; these tests pin the pieces, so a
failure names the piece: the portable arithmetic against its reference formulation (the code as it
was before it was rewritten for fewer numpy calls), the replay against a loop of ``env.step``, the
propagator against the gym step, and the thread settings of a caller.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ditree_gym import numerics as nx

ROOT = Path(__file__).resolve().parent.parent


# ----- reference formulations (the portable arithmetic as first written, one array per step) ------
def ref_exact_matmul(x, w):
    x = np.asarray(x, dtype=np.float64)
    if x.size and not np.all(np.isfinite(x)):
        raise ValueError("NaN")
    top = np.max(np.abs(x), axis=-1, keepdims=True) if x.shape[-1] else np.zeros(x.shape[:-1] + (1,))
    a = np.full(top.shape, nx.MAX_INPUT_BITS, dtype=np.int64)
    if w.colsum > 0:
        busy = top > 0
        room = np.frexp(2.0 ** 53 / np.where(busy, top * w.colsum, 1.0))[1].astype(np.int64) - 2
        a = np.where(busy, np.minimum(a, room), a)
    up = ((a + 1023) << 52).view(np.float64)
    down = ((1023 - a - w.bits) << 52).view(np.float64)
    return (np.rint(x * up) @ w.q) * down


def ref_tree_sum(x, axis=-1):
    x = np.moveaxis(np.asarray(x, dtype=np.float64), axis, -1)
    n = x.shape[-1]
    width = 1 << (n - 1).bit_length()
    if width != n:
        x = np.concatenate([x, np.zeros(x.shape[:-1] + (width - n,))], axis=-1)
    while x.shape[-1] > 1:
        half = x.shape[-1] // 2
        x = x[..., :half] + x[..., half:]
    return x[..., 0]


def ref_layer_norm(x, eps=1e-5):
    n = x.shape[-1]
    mean = ref_tree_sum(x) / n
    d = x - mean[..., None]
    var = ref_tree_sum(d * d) / n
    return d / np.sqrt(var + eps)[..., None]


def ref_exp(x):
    x = np.clip(np.asarray(x, dtype=np.float64), -708.0, 708.0)
    k = np.rint(x * nx._LOG2E)
    r = (x - k * nx._LN2_HI) - k * nx._LN2_LO
    p = np.full_like(r, nx._EXP_COEF[-1])
    for c in reversed(nx._EXP_COEF[:-1]):
        p = p * r + c
    return p * ((k.astype(np.int64) + 1023) << 52).view(np.float64)


def ref_silu(x):
    return x * (1.0 / (1.0 + ref_exp(-x)))


def bits(a) -> bytes:
    a = np.asarray(a)
    return str(a.shape).encode() + np.ascontiguousarray(a, dtype=np.float64).tobytes()


@pytest.mark.parametrize("shape", [(1, 384), (16, 384), (3, 7), (5,), (2, 3, 17), (1, 1)])
def test_portable_arithmetic_equals_its_reference_formulation_bit_for_bit(shape):
    rng = np.random.default_rng(sum(shape))
    for trial in range(25):
        x = rng.standard_normal(shape) * 10.0 ** rng.uniform(-8, 3)
        if trial % 5 == 0:
            x[..., 0] = 0.0
        if trial % 7 == 0 and len(shape) > 1:
            x[0] = 0.0  # an all-zero row
        assert bits(nx.exp(np.clip(x, -700, 700))) == bits(ref_exp(np.clip(x, -700, 700)))
        assert bits(nx.silu(x)) == bits(ref_silu(x))
        assert bits(nx.tree_sum(x)) == bits(ref_tree_sum(x))
        assert bits(nx.layer_norm(x)) == bits(ref_layer_norm(x))
        w = rng.standard_normal((shape[-1], 9)) * 10.0 ** rng.uniform(-3, 2)
        q = nx.QuantizedWeights(w)
        assert bits(nx.exact_matmul(x, q)) == bits(ref_exact_matmul(x, q))
        b = rng.standard_normal(9)
        assert bits(nx.ExactLinear(w.T, b)(x)) == bits(ref_exact_matmul(x, q) + b)
    with pytest.raises(ValueError, match="NaN or inf"):
        nx.exact_matmul(np.array([[1.0, np.nan]]), nx.QuantizedWeights(np.ones((2, 3))))
    with pytest.raises(ValueError, match="NaN or inf"):
        nx.exact_matmul(np.array([[1.0, 2.0], [np.inf, 0.0]]), nx.QuantizedWeights(np.ones((2, 3))))


# ----- the one step loop ---------------------------------------------------------------------------
def _committed_actions(scenario: str, label: str = "seed42-dgb0.85-rs1") -> np.ndarray:
    with np.load(ROOT / "results" / "study" / "factorial" / scenario / f"{label}.npz") as data:
        return data["actions"].astype(np.float64)


@pytest.mark.parametrize("tail", ["none", "random"])
def test_the_fast_replay_is_a_loop_of_env_step(tail):
    """A committed success replays to the goal, and the same actions with a random tail into a
    collision or a flip: the same states, status and length either way."""
    from ditree_gym.envs.planning import replay, replay_by_steps

    acts = _committed_actions("Narrow")
    if tail == "random":
        acts[200:] = np.random.default_rng(3).uniform(-1, 1, acts[200:].shape)
    fast, slow = replay("Narrow", acts), replay_by_steps("Narrow", acts)
    assert fast.status == slow.status and (tail == "random" or fast.status == "goal")
    assert fast.snapshots.tobytes() == slow.snapshots.tobytes() and fast.actions.tobytes() == slow.actions.tobytes()
    assert fast.length == slow.length


def test_propagate_and_the_gym_step_run_the_same_loop():
    """``AntDynamics.propagate`` (wall-free model, chunked checks) and the env's ``step`` (full
    model, one step at a time) end at the same step with the same states."""
    from ditree_gym.envs.dynamics import AntDynamics
    from ditree_gym.envs.planning import replay_by_steps
    from ditree_gym.envs.scenarios import get_scenario
    from ditree_gym.envs.validity import StateValidity

    acts = _committed_actions("Shapes2")[:300]
    acts[150:] = np.random.default_rng(5).uniform(-1, 1, acts[150:].shape)
    by_steps = replay_by_steps("Shapes2", acts)  # a loop of the env's step
    scenario = get_scenario("Shapes2")
    prop = AntDynamics().propagate(by_steps.snapshots[0], acts, StateValidity(scenario.maze, scenario.goal_xy))
    status, states = by_steps.status, by_steps.snapshots[1:]
    assert prop.status == status and len(prop) == len(states)
    assert prop.snapshots.tobytes() == states.tobytes()


# ----- threads -------------------------------------------------------------------------------------
def test_a_plan_is_the_same_under_one_and_two_caller_threads_which_come_back_afterwards():
    """The caller's torch and BLAS thread counts (1 or 2) change neither the plan (its digest is
    the table's) nor, after the plan, the caller's settings; during the plan the sampler runs on one
    thread of each."""
    import torch
    from threadpoolctl import threadpool_info, threadpool_limits

    from ditree_gym import digests
    from ditree_gym.sampler import FlowProposer

    table = digests.read_table()
    seen = []
    original = FlowProposer.propose

    def spy(self, query, rng):
        blas = [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]
        seen.append((torch.get_num_threads(), max(blas) if blas else 1))
        return original(self, query, rng)

    before = torch.get_num_threads()
    FlowProposer.propose = spy
    try:
        for threads in (1, 2):
            with threadpool_limits(limits=threads, user_api="blas"):
                torch.set_num_threads(threads)
                entry = digests.make_plan("Narrow")
                assert torch.get_num_threads() == threads  # restored
                blas = [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]
                assert not blas or max(blas) == threads
            assert entry == table["plan:Narrow"], f"caller threads {threads}"
    finally:
        FlowProposer.propose = original
        torch.set_num_threads(before)
    assert seen and set(seen) == {(1, 1)}


# ----- revisions -----------------------------------------------------------------------------------
def test_planner_revisions_are_part_of_a_runs_identity_and_old_results_are_revision_1():
    from ditree_gym.budget import Budget
    from ditree_gym.planners.params import EDGE_BATCH
    from ditree_gym.planners.proposer import UniformControlProposer
    from ditree_gym.planners.results import identity_mismatch, read_sidecar
    from ditree_gym.planners.rrt import KinodynamicRRT

    budget = Budget(iterations=4)
    one = KinodynamicRRT("Narrow", UniformControlProposer()).params(budget)
    two = KinodynamicRRT("Narrow", UniformControlProposer(), revision=2).params(budget)
    assert "planner_revision" not in one and one["batch"] == EDGE_BATCH  # revision 1: the identity results always had
    assert two["planner_revision"] == 2 and two["batch"] == 1  # revision 2 grows one edge at a time
    assert set(identity_mismatch(one, two)) == {"planner_revision", "batch"}
    one1 = KinodynamicRRT("Narrow", UniformControlProposer(), batch=1).params(budget)
    assert set(identity_mismatch(one1, two)) == {"planner_revision"}
    assert KinodynamicRRT("Narrow", UniformControlProposer(), revision=2, batch=1).batch == 1
    with pytest.raises(ValueError, match="one edge at a time"):
        KinodynamicRRT("Narrow", UniformControlProposer(), revision=2, batch=EDGE_BATCH)
    # a committed candidate (no revision key) is a revision-1 run, and never one of revision 2
    saved = read_sidecar(ROOT / "results" / "study" / "factorial" / "Narrow" / "seed42-dgb0.85-rs1")
    assert "planner_revision" not in saved["params"]
    assert "planner_revision" in identity_mismatch(saved["params"], dict(saved["params"], planner_revision=2))
    for bad in (0, 3, "2", True, 1.5):
        with pytest.raises(ValueError, match="revision"):
            KinodynamicRRT("Narrow", UniformControlProposer(), revision=bad)


def test_revision_2_is_seeded_and_replays_exactly():
    from ditree_gym.budget import Budget
    from ditree_gym.planners.proposer import proposer_factory
    from ditree_gym.planners.rrt import KinodynamicRRT

    proposer = proposer_factory("flow")[1](1.0)
    a, b = (KinodynamicRRT("Narrow", proposer, revision=2, seed=42).plan(Budget(iterations=6)) for _ in range(2))
    assert a.actions.tobytes() == b.actions.tobytes() and a.tree_edge_xy.tobytes() == b.tree_edge_xy.tobytes()
    assert a.replay_identical and a.params["planner_revision"] == 2 and a.params["batch"] == 1
    assert a.stats["proposer_calls"] == a.stats["rounds"] and a.stats["edges_abandoned"] == 0
    assert "nodes_retired" in a.stats and "nodes_retired" not in KinodynamicRRT("Narrow", proposer).plan(Budget(iterations=2)).stats


def test_revision_2_retires_a_node_whose_edges_keep_failing(monkeypatch):
    """The classical uniform proposer fails often (Narrow, 40 edges: about 25 collide or flip): in
    revision 2 a node is retired at its third failed edge and never chosen again; revision 1
    retires nothing."""
    from ditree_gym.budget import Budget
    from ditree_gym.planners.nearest import GridNearest
    from ditree_gym.planners.params import RETIRE_AFTER_FAILURES
    from ditree_gym.planners.proposer import UniformControlProposer
    from ditree_gym.planners.rrt import KinodynamicRRT

    events = []
    nearest, retire = GridNearest.nearest, GridNearest.retire
    monkeypatch.setattr(GridNearest, "nearest", lambda self, xy: events.append(("pick", nearest(self, xy))) or events[-1][1])
    monkeypatch.setattr(GridNearest, "retire", lambda self, i: (events.append(("retire", i)), retire(self, i))[1])
    res = KinodynamicRRT("Narrow", UniformControlProposer(), revision=2, seed=3).plan(Budget(iterations=40))
    st = res.stats
    retired = [i for kind, i in events if kind == "retire"]
    assert st["nodes_retired"] == len(retired) >= 1 and len(set(retired)) == len(retired)
    assert st["nodes_retired"] * RETIRE_AFTER_FAILURES <= st["edges_collided"] + st["edges_flipped"]
    gone = set()
    for kind, i in events:
        if kind == "retire":
            gone.add(i)
        else:
            assert i not in gone
    events.clear()
    one = KinodynamicRRT("Narrow", UniformControlProposer(), seed=3, batch=1).plan(Budget(iterations=40))
    assert not [e for e in events if e[0] == "retire"] and "nodes_retired" not in one.stats


def test_physics_threads_change_nothing_but_the_elapsed_time():
    from ditree_gym.budget import Budget
    from ditree_gym.planners.proposer import UniformControlProposer
    from ditree_gym.planners.rrt import KinodynamicRRT

    runs = [KinodynamicRRT("Shapes2", UniformControlProposer(), seed=5, physics_threads=t).plan(Budget(iterations=40))
            for t in (1, 2)]
    a, b = runs
    assert a.actions.tobytes() == b.actions.tobytes() and a.tree_edge_xy.tobytes() == b.tree_edge_xy.tobytes()
    assert a.stats["env_steps"] == b.stats["env_steps"] and a.stats["edges_collided"] == b.stats["edges_collided"]
    assert "physics_threads" not in a.params and b.params["physics_threads"] == 2
    from ditree_gym.planners.results import identity_mismatch

    assert identity_mismatch(a.params, b.params) == {}


def test_the_committed_digests_still_come_from_revision_1():
    """The digest table's plans (tests/test_digests.py re-makes them all) are revision-1 runs: a
    new default revision would have to rewrite the table, and say so."""
    from ditree_gym.planners.params import DEFAULT_PLANNER_REVISION

    assert DEFAULT_PLANNER_REVISION == 1
    table = json.loads((ROOT / "results" / "digests" / "digests.json").read_text())
    assert "planner_revision" not in table["plan"]


def test_the_fast_disk_test_answers_as_the_mazes_own():
    """Random points (off the map too), points on the cell grid at and around the radius, and the
    states of a committed trajectory: the same booleans as ``MazeMap.disk_collides``."""
    from ditree_gym.envs.planning import replay
    from ditree_gym.envs.scenarios import get_scenario
    from ditree_gym.envs.validity import StateValidity

    rng = np.random.default_rng(11)
    for name in ("Narrow", "Shapes2", "RandHugeEasy"):
        sc = get_scenario(name)
        v = StateValidity(sc.maze, sc.goal_xy)
        lo, hi = sc.maze.bounds
        pts = rng.uniform(np.asarray(lo) - 3, np.asarray(hi) + 3, (5000, 2))
        grid = np.round(pts / sc.maze.scale) * sc.maze.scale
        r = v.collision_radius
        edge = grid + rng.choice([-r, r, 0.0, -r - 1e-9, r + 1e-9, -r + 1e-7, 2.0], size=pts.shape)
        for p in (pts, edge, pts.reshape(50, 100, 2)):
            assert np.array_equal(v.disk_collides(p), sc.maze.disk_collides(p, r))
    sc = get_scenario("Narrow")
    v = StateValidity(sc.maze, sc.goal_xy)
    xy = replay("Narrow", _committed_actions("Narrow")).xy
    assert np.array_equal(v.disk_collides(xy), sc.maze.disk_collides(xy, v.collision_radius))


def test_grid_nearest_skips_retired_points_as_a_brute_force_scan_does():
    from ditree_gym.planners.nearest import GridNearest

    rng = np.random.default_rng(2)
    nn = GridNearest()
    pts = rng.uniform(-20, 20, (400, 2))
    for p in pts:
        nn.add(p)
    for i in rng.choice(400, 150, replace=False):
        nn.retire(int(i))
    nn.retire(int(next(iter(nn.retired))))  # twice is once
    assert len(nn.retired) == 150
    for q in rng.uniform(-40, 40, (300, 2)):
        got = nn.nearest(q)
        assert got not in nn.retired and got == nn.brute_force(q, active_only=True)
    assert nn.brute_force(pts[next(iter(nn.retired))]) in nn.retired  # the plain scan still sees every point
    with pytest.raises(IndexError):
        nn.retire(400)
    small = GridNearest()
    small.add((0.0, 0.0)), small.add((1.0, 0.0))
    small.retire(0)
    with pytest.raises(ValueError, match="last active"):
        small.retire(1)

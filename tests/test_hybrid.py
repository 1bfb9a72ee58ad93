"""H-Graph hybridization: the geometric graph on hand-made pools with known answers, the lazy search,
pool cleaning, and the kinodynamic contract on a small real pool (the output replays to the goal)."""

import json
import math

import numpy as np
import pytest

from ditree_gym.envs.dynamics import ant_layout
from ditree_gym.envs.planning import replay
from ditree_gym.envs.scenarios import make_scenario
from ditree_gym.hybrid import (ExpertTracker, HGraph, HybridResult, KinodynamicVerifier, PoolError, PoolTrajectory,
                               Verdict, align, gain_pct, hybridize, hybridize_xy, load_trajectories, prepare_pool,
                               save_pool)
from ditree_gym.hybrid.params import DELTA
from ditree_gym.metrics import path_length
from ditree_gym.robots import as_robot


def polyline(points, step=0.05):
    """Densely sampled polyline through ``points``; every corner is a sample."""
    pts = np.asarray(points, dtype=float)
    out = [pts[:1]]
    for a, b in zip(pts[:-1], pts[1:]):
        n = max(1, math.ceil(np.linalg.norm(b - a) / step))
        out.append(a + (np.arange(1, n + 1) / n)[:, None] * (b - a))
    return np.concatenate(out)


# Two zig-zags from (0, 0) to (40, 0) that cross on the x-axis at x = 10, 20, 30: A is straight on
# [0, 10] and [20, 30] and bumps up elsewhere, B is straight where A bumps and bumps down where A is
# straight. Each is 20 + 4 x 5 sqrt(2) long; the fused path A, B, A, B is the straight line, 40,
# the absolute minimum. At each crossing both run straight along the axis, so no bridge cuts a corner.
ZIG_A = polyline([(0, 0), (10, 0), (15, 5), (20, 0), (30, 0), (35, 5), (40, 0)])
ZIG_B = polyline([(0, 0), (5, -5), (10, 0), (20, 0), (25, -5), (30, 0), (40, 0)])
ZIG_LENGTH = 20 + 20 * math.sqrt(2)


def test_zigzag_pool_fuses_into_the_straight_line():
    assert path_length(ZIG_A) == pytest.approx(ZIG_LENGTH) and path_length(ZIG_B) == pytest.approx(ZIG_LENGTH)
    res = hybridize_xy([ZIG_A, ZIG_B])
    assert res.length == pytest.approx(40.0, abs=1e-9)
    assert path_length(res.xy) == pytest.approx(40.0, abs=1e-9)
    assert [s.candidate for s in res.route.segments] == [0, 1, 0, 1]
    assert np.allclose(res.xy[0], (0, 0)) and np.allclose(res.xy[-1], (40, 0)) and np.allclose(res.xy[:, 1], 0)
    for b in res.route.bridges:  # every bridge joins different candidates within delta, forward in x
        assert b.src[0] != b.dst[0] and b.distance <= DELTA
    for s in res.route.segments:
        assert s.start <= s.stop
    assert res.candidate_bridges > 0 and res.n_states == len(res.xy)


def test_strategies_agree_on_the_same_pool_and_alignment_tries_fewer_bridges():
    radius = hybridize_xy([ZIG_A, ZIG_B], strategy="radius")
    aligned = hybridize_xy([ZIG_A, ZIG_B], strategy="alignment")
    assert radius.length == pytest.approx(40.0, abs=1e-9)
    assert aligned.length == pytest.approx(40.0, abs=1e-9)
    assert 0 < aligned.candidate_bridges < radius.candidate_bridges
    with pytest.raises(ValueError, match="strategy"):
        hybridize_xy([ZIG_A, ZIG_B], strategy="nearest")


def test_alignment_matches_shared_stretches_and_skips_a_loop():
    line = polyline([(0, 0), (10, 0)], step=0.1)
    pairs = align(line, line, gap_cost=0.12)
    assert np.array_equal(pairs, np.column_stack([np.arange(len(line))] * 2))
    loop = polyline([(0, 0), (5, 0), (5, 3), (6, 3), (6, 0), (10, 0)], step=0.1)
    pairs = align(line, loop, gap_cost=0.12)
    assert np.all(np.diff(pairs, axis=0) > 0)  # monotone in both paths
    assert np.linalg.norm(line[pairs[:, 0]] - loop[pairs[:, 1]], axis=1).max() < 0.24
    assert not np.any(loop[pairs[:, 1], 1] > 0.5)  # the loop's far side is never matched


def test_single_candidate_and_candidates_that_never_meet_give_the_best_candidate():
    one = hybridize_xy([ZIG_A])
    assert one.length == pytest.approx(ZIG_LENGTH) and one.candidate_bridges == 0 and not one.route.bridges
    # Rays from the start in different directions, both ending in the "goal region" (shapes only).
    short = polyline([(0, 0), (10, 0)])
    long_ = polyline([(0, 0), (0, 10), (10, 10)])
    res = hybridize_xy([long_, short])
    assert not res.route.bridges and res.route.segments[0].candidate == 1
    assert res.length == pytest.approx(10.0)
    assert res.candidate_bridges > 0  # only beside the shared start, where no bridge can help


def test_geometric_pools_are_filtered_and_errors_are_clear():
    failed = PoolTrajectory(np.zeros((len(ZIG_B) - 1, 8)), np.zeros((len(ZIG_B), 0)), ZIG_B, success=False, label="B")
    res = hybridize_xy([ZIG_A, failed])
    assert res.length == pytest.approx(ZIG_LENGTH) and res.dropped == [("B", "not successful")]
    with pytest.raises(PoolError, match="empty"):
        hybridize_xy([])
    with pytest.raises(PoolError, match="no successful candidate"):
        hybridize_xy([failed])
    with pytest.raises(PoolError, match="shape"):
        hybridize_xy([np.zeros((5, 3))])


class RejectNear:
    """Fake verifier: checks a route's bridges in order, like the real one, and rejects every bridge
    with an end within ``radius`` of ``point``. Remembers each bridge it judged."""

    def __init__(self, graph, point, radius):
        self.graph, self.point, self.radius = graph, np.asarray(point, float), radius
        self.judged: dict = {}
        self.rejected: list = []

    def __call__(self, route):
        new = 0
        for k, b in enumerate(route.bridges):
            key = (b.src, b.dst)
            if key not in self.judged:
                ends = [self.graph.paths[c][i] for c, i in (b.src, b.dst)]
                self.judged[key] = min(np.linalg.norm(e - self.point) for e in ends) < self.radius
                new += 1
            if self.judged[key]:
                self.rejected.append(key)
                return Verdict(False, failed=k, verified=new, reason=f"near {self.point}")
        return Verdict(True, verified=new, payload="ok")


def test_lazy_search_rejects_researches_and_counts():
    graph = HGraph([ZIG_A, ZIG_B])
    fake = RejectNear(graph, (10, 0), 0.35)  # the crossing at x = 10 is unusable
    out = graph.search(fake, reject_window=0)
    assert out.status == "ok" and out.verdict.payload == "ok"
    # Best without the first crossing: A's straight, A's bump, A's straight, B's straight.
    assert out.route.length == pytest.approx(30 + 10 * math.sqrt(2), abs=1e-9)
    assert [s.candidate for s in out.route.segments] == [0, 1]
    assert out.rounds == out.bridges_rejected + 1 == len(fake.rejected) + 1
    assert out.bridges_verified == len(fake.judged)
    assert out.bridges_removed == out.bridges_rejected  # window 0: exactly the failed edges
    assert out.bridges_verified < graph.n_candidate_bridges / 3  # lazy: most bridges are never checked
    for key in fake.rejected:
        assert not graph.graph.has_edge(graph.node(key[0]), graph.node(key[1]))


def test_lazy_search_window_and_budget():
    graph = HGraph([ZIG_A, ZIG_B])
    out = graph.search(RejectNear(graph, (10, 0), 0.35), reject_window=2)
    assert out.route.length == pytest.approx(30 + 10 * math.sqrt(2), abs=1e-9)
    assert out.bridges_removed >= out.bridges_rejected
    budget = HGraph([ZIG_A, ZIG_B]).search(lambda route: Verdict(False, failed=0, verified=1), max_rounds=3)
    assert budget.status == "budget" and budget.rounds == 3
    with pytest.raises(RuntimeError, match="without naming"):
        HGraph([ZIG_A, ZIG_B]).search(lambda route: Verdict(False))


def test_gain_definition_is_the_papers():
    # Table I, Rand. XLarge Easy: best 65.27, H-Graph 60.03 -> +8.0 %.
    assert gain_pct(65.27, 60.03) == pytest.approx(8.03, abs=0.01)
    assert gain_pct(None, 60.0) is None and gain_pct(50.0, 55.0) == pytest.approx(-10.0)


# ----- a small real pool -------------------------------------------------------------------------

OPEN_ROOM = [[1] * 7] + [[1, 0, 0, 0, 0, 0, 1] for _ in range(3)] + [[1] * 7]  # 3 x 5 free cells


@pytest.fixture(scope="module")
def real_pool():
    """Three expert runs from (-8, 0) to the goal cell at (8, 0), each via its own waypoints: A runs
    straight, then loops up; B loops down, then runs straight along A's first stretch; C crosses both
    diagonally. A's first half plus B's second half is about 25 % shorter than either."""
    scenario = make_scenario(OPEN_ROOM, (2, 1), (2, 5), name="OpenRoom")
    robot = as_robot(scenario)
    layout = robot.layout
    policy = ExpertTracker().policy
    routes = {"A": [(-4, 0), (2, 0), (4, 4), (6.5, 4)], "B": [(-5, -4), (-2, -4), (-1, 0), (2, 0), (5, 0)],
              "C": [(-3, 3), (3, -3)]}
    pool = []
    for label, waypoints in routes.items():
        targets = [np.array(w, float) for w in waypoints] + [scenario.goal_xy]
        s, states, actions, k = robot.start_state(), [], [], 0
        states.append(s)
        for _ in range(600):
            while k < len(targets) - 1 and np.linalg.norm(layout.xy(s) - targets[k]) < 0.6:
                k += 1
            prop = robot.propagate(s, policy.act(s[layout.qpos], s[layout.qvel], targets[k])[None])
            s = prop.snapshots[-1]
            states.append(s)
            actions.append(prop.actions[-1])
            if prop.status != "running":
                break
        pool.append(PoolTrajectory(np.array(actions), np.array(states), success=prop.status == "goal", label=label))
    assert all(c.success for c in pool)
    return scenario, pool


@pytest.fixture(scope="module")
def fused(real_pool):
    """The real pool hybridized once (shared by the tests that only read the result)."""
    scenario, pool = real_pool
    return hybridize(pool, scenario, baseline_length=max(c.length for c in pool))


def test_real_pool_fuses_and_the_output_replays_to_the_goal(real_pool, fused, tmp_path):
    scenario, pool = real_pool
    lengths = [c.length for c in pool]
    result = fused
    rep = replay(scenario, result.actions)
    assert rep.status == "goal" and result.status == "goal"
    assert result.length == rep.length  # the reported length is the replay's
    assert np.array_equal(result.snapshots, rep.snapshots)
    assert result.length <= min(lengths)  # never worse than the best candidate
    assert result.best_individual == pytest.approx(min(lengths)) and result.pool_mean == pytest.approx(np.mean(lengths))
    assert result.gain_vs_best_pct == pytest.approx(gain_pct(min(lengths), rep.length))
    assert result.gain_vs_baseline_pct >= result.gain_vs_best_pct
    assert result.n_candidates == 3 and result.candidate_bridges > 0 and result.bridges_verified >= 1
    assert result.bridges_verified < result.candidate_bridges
    # On this pool a fused route exists and beats the best candidate clearly (measured ~23 %).
    assert not result.fallback and result.source == "hgraph" and result.gain_vs_best_pct > 5
    assert result.replay_state_error == 0.0  # verifier's execution and the fresh replay agree bit for bit
    # Save / load round trip (npz + json sidecar).
    path = result.save(tmp_path / "fused")
    meta = json.loads(path.read_text())
    assert meta["arrays"]["file"] == "fused.npz" and meta["length"] == result.length and meta["n_states"] == result.n_states
    back = HybridResult.load(tmp_path / "fused")
    assert np.array_equal(back.actions, result.actions) and back.summary() == result.summary()
    dotted = result.save(tmp_path / "hgraph-dgb0.15")  # a dot in the stem is part of the name, not a suffix
    assert dotted.name == "hgraph-dgb0.15.json" and HybridResult.load(tmp_path / "hgraph-dgb0.15").length == result.length


def test_real_pool_with_alignment_and_a_custom_tracker(real_pool):
    scenario, pool = real_pool

    class Counting(ExpertTracker):
        calls = 0

        def track(self, *args, **kwargs):
            Counting.calls += 1
            return super().track(*args, **kwargs)

    result = hybridize(pool, scenario, strategy="alignment", tracker=Counting(), verify_replay=False)
    assert result.strategy == "alignment" and Counting.calls == result.bridges_verified >= 1
    assert replay(scenario, result.actions).status == "goal"


def test_degenerate_real_pools_fall_back_to_the_best_candidate(real_pool):
    scenario, pool = real_pool
    a = pool[0]
    single = hybridize([a], scenario)
    assert single.fallback and "single" in single.fallback_reason and single.source == "A"
    assert np.array_equal(single.actions, a.actions) and single.length == pytest.approx(a.length)
    twins = hybridize([a, PoolTrajectory(a.actions, a.snapshots, label="A again")], scenario, verify_replay=False)
    # Twins leave nothing to splice: either no bridge verifies, or one does (a bridge between two
    # nearby states of the same path) and the re-tracked route is no shorter. Either way the result
    # is the best candidate itself (which of the two depends on the tracker's last bits).
    assert twins.fallback and np.array_equal(twins.actions, a.actions)
    assert ("no bridge" in twins.fallback_reason and twins.bridges_verified == 0) or "not shorter" in twins.fallback_reason
    failed = PoolTrajectory(pool[1].actions[:50], pool[1].snapshots[:51], success=False, label="B cut")
    res = hybridize([failed, a], scenario, verify_replay=False)
    assert res.dropped == [["B cut", "not successful"]] and res.n_candidates == 2 and res.n_successful == 1


def test_pool_errors_are_clear(real_pool):
    scenario, pool = real_pool
    with pytest.raises(PoolError, match="empty"):
        hybridize([], scenario)
    with pytest.raises(PoolError, match="no successful candidate"):
        hybridize([PoolTrajectory(pool[0].actions, pool[0].snapshots, success=False)], scenario)
    cut = PoolTrajectory(pool[0].actions[:40], pool[0].snapshots[:41], label="claims success")
    with pytest.raises(PoolError, match="from the goal"):
        hybridize([cut], scenario)
    with pytest.raises(PoolError, match="actions must have shape"):
        prepare_pool([PoolTrajectory(pool[0].actions[:, :4], pool[0].snapshots)])
    moved = pool[1].snapshots.copy()
    moved[:, ant_layout().qpos.start] += 0.5
    with pytest.raises(PoolError, match="different state"):
        prepare_pool([pool[0], PoolTrajectory(pool[1].actions, moved)])
    with pytest.raises(PoolError, match="not a candidate"):
        prepare_pool([object()])


def test_verifier_caches_prefixes(real_pool):
    scenario, pool = real_pool
    graph = HGraph([c.xy for c in pool])
    verifier = KinodynamicVerifier(pool, as_robot(scenario), bridge_steps=7)
    route = graph.shortest_route()
    assert route.bridges
    first = verifier(route)
    steps = verifier.simulated_steps
    again = verifier(route)
    assert first.verified == len(route.bridges) and again.verified == 0 and verifier.simulated_steps == steps
    assert verifier.cache_hits >= len(route.segments) and np.array_equal(first.payload.actions, again.payload.actions)


def test_pool_folder_round_trip(real_pool, tmp_path):
    _, pool = real_pool
    save_pool(tmp_path / "pool", pool, meta={"scenario": "OpenRoom"})
    back = load_trajectories(tmp_path / "pool")
    assert [c.label for c in back] == ["A", "B", "C"]
    assert all(np.array_equal(x.snapshots, y.snapshots) and np.array_equal(x.actions, y.actions) for x, y in zip(pool, back))
    with pytest.raises(PoolError, match="not found"):
        load_trajectories(tmp_path / "nowhere")
    # A planner study's folder: candidates named by label, with dots (seed42-dgb0.15-rs1), no pool.json.
    for c, label in zip(pool, ("seed42-dgb0.15-rs1", "seed42-dgb0.5-rs1", "seed42-dgb0.85-rs1")):
        PoolTrajectory(c.actions, c.snapshots, label=label).save(tmp_path / "study" / label)
    assert [c.label for c in load_trajectories(tmp_path / "study")] == ["seed42-dgb0.15-rs1", "seed42-dgb0.5-rs1", "seed42-dgb0.85-rs1"]


# ----- the H-Graph agent ---------------------------------------------------------------------------

def _stub_pool_agent(scenario, trajectories, successes):
    """A pool agent that 'plans' by returning the given trajectories (no planner runs)."""
    from ditree_gym.agents import Agent, RunSpec
    from ditree_gym.planners import PlanResult, PoolResult

    class StubPool(Agent):
        name, pool = "stub", True

        def candidates(self):
            return [RunSpec(s, 0.85, 1.0) for s in (42, 142, 242)][: len(trajectories)]

        def plan(self, problem, budget=None, *, iterations=None, out=None, progress=None):
            runs = [PlanResult(ok, "goal" if ok else "iterations", c.snapshots, c.actions, c.length, 0.0, None, 1, 1, {},
                               {"seed": r.seed, "dgb": r.dgb, "rs": r.rs})
                    for c, r, ok in zip(trajectories, self.candidates(), successes)]
            return PoolResult(self.name, scenario.name, runs, reference=self.reference())

    return StubPool(proposer="uniform", iterations=1)


def test_hgraph_agent_plans_the_pool_then_fuses_it(real_pool, tmp_path):
    from ditree_gym.agents import HGraphAgent, make_hgraph_agent

    scenario, pool = real_pool
    agent = HGraphAgent(_stub_pool_agent(scenario, pool, [True] * 3), {"strategy": "alignment"})
    assert agent.name == "hgraph-stub" and agent.hybrid_config.edge_steps == agent.inner.edge_steps
    result = agent.plan(scenario, out=tmp_path)
    assert isinstance(result, HybridResult) and result.status == "goal" and result.strategy == "alignment"
    assert result.baseline_length == pytest.approx(pool[0].length)  # the pool's seed 42, DGB 0.85 run
    assert (tmp_path / scenario.name / "hgraph-stub.json").is_file()
    action, cursor = agent.predict(np.zeros(27))
    assert np.array_equal(action, result.actions[0]) and cursor[0] == 1
    nothing = HGraphAgent(_stub_pool_agent(scenario, pool[:2], [False, False])).plan(scenario)
    assert nothing.status == "no_pool" and not nothing.success and math.isnan(nothing.length)
    with pytest.raises(ValueError, match="pool agent"):
        HGraphAgent("baseline")
    with pytest.raises(ValueError, match="unknown H-Graph parameters"):
        HGraphAgent(_stub_pool_agent(scenario, pool, [True] * 3), {"radius": 1})
    shipped = make_hgraph_agent("hgraph-rs", proposer="uniform")
    assert shipped.inner.name == "rs-sweep" and shipped.reference() == "seed42-dgb0.85-rs0.5"
    assert make_hgraph_agent("hgraph-factorial").inner.name == "factorial"


def test_real_bridges_that_fail_are_removed_until_the_best_candidate_is_left(real_pool):
    scenario, pool = real_pool
    # A tracker can never keep within 0.05 units of a swaying route: every bridge fails, lazily.
    result = hybridize(pool, scenario, drift_tolerance=0.05, bridge_drift_tolerance=0.05, verify_replay=False)
    assert result.fallback and "uses no bridge once" in result.fallback_reason
    assert result.bridges_rejected == result.bridges_verified == result.rounds >= 1
    assert result.bridges_removed >= result.bridges_rejected and result.bridges_verified < result.candidate_bridges
    assert all("strayed" in why for why in result.rejection_reasons)
    best = min(pool, key=lambda c: c.length)  # the fallback is the shortest candidate, whichever it is
    assert result.source == best.label and result.length == pytest.approx(best.length)


def test_make_agent_builds_the_hgraph_agents():
    from ditree_gym.agents import HGraphAgent, agent_names, make_agent

    agent = make_agent("hgraph-rs", proposer="uniform")
    assert isinstance(agent, HGraphAgent) and agent.name == "hgraph-rs" and agent.inner.name == "rs-sweep"
    assert agent.proposer_name == "uniform" and agent.reference() == "seed42-dgb0.85-rs0.5"
    aligned = make_agent("hgraph-factorial", proposer="uniform", hgraph={"strategy": "alignment"})
    assert aligned.hybrid_config.strategy == "alignment" and aligned.inner.name == "factorial"
    assert {"hgraph-factorial", "hgraph-rs"} <= set(agent_names())
    with pytest.raises(KeyError, match="unknown agent 'hgraph-nope'; known: .*hgraph-factorial, hgraph-guided, hgraph-rs"):
        make_agent("hgraph-nope")
    with pytest.raises(KeyError, match="known: .*rrt, .*hgraph-factorial"):
        make_agent("nope")


def test_hybrid_figure_marks_the_bridges_used(real_pool, fused, tmp_path):
    from ditree_gym.hybrid.plots import plot_hybrid, used_bridges, write_hybrid_artifacts

    scenario, pool = real_pool
    bridges = used_bridges(fused, pool)
    assert len(bridges) == len(fused.route) - 1 >= 1
    assert all(np.linalg.norm(a - b) <= fused.delta + 1e-9 for a, b in bridges)  # bridges join states within delta
    fig = plot_hybrid(scenario, fused, pool, path=tmp_path / "fused.png", name="hgraph-test")
    title = fig.axes[0].get_title()
    assert "3/3 candidates solved" in title and f"H-Graph {fused.length:.2f}" in title and "gain +" in title
    assert (tmp_path / "fused.png").stat().st_size > 5000
    written = write_hybrid_artifacts(scenario, fused, pool, tmp_path, name="hgraph-test", video=False)
    assert [p.name for p in written] == ["hgraph-test.npz", "hgraph-test.json", "hgraph-test.png"]
    assert HybridResult.load(tmp_path / "OpenRoom" / "hgraph-test").length == fused.length
    single = hybridize(pool[:1], scenario, verify_replay=False)  # a fallback: no bridge marked, the reason in the title
    fig = plot_hybrid(scenario, single, pool[:1], path=tmp_path / "single.png")
    assert not used_bridges(single, pool[:1]) and "fallback to A" in fig.axes[0].get_title()


def test_hgraph_agent_ctrl_c_keeps_the_pool_and_fuses_nothing(real_pool):
    from ditree_gym.agents import HGraphAgent

    scenario, pool = real_pool
    inner = _stub_pool_agent(scenario, pool, [True] * 3)
    planned = inner.plan

    def interrupted(*args, **kwargs):
        res = planned(*args, **kwargs)
        res.interrupted = True
        return res

    inner.plan = interrupted
    agent = HGraphAgent(inner)
    with pytest.raises(KeyboardInterrupt):
        agent.plan(scenario)
    assert agent.result is None and agent.pool_results[scenario.name].interrupted
    assert agent.study([scenario], progress=False) == {}  # a study stops there, as for a pool agent


def test_hgraph_agent_reuses_its_fused_result_only_while_candidates_and_config_are_unchanged(tmp_path, monkeypatch):
    """The one reuse rule for fused results: planning resumes the pool, and fusing it again is
    skipped while the saved fused result was made from the same candidate files by the same config."""
    import ditree_gym.agents.hgraph as hgraph_module
    from ditree_gym.agents import HGraphAgent
    from conftest import SMALL_MAP

    tiny = make_scenario(SMALL_MAP, (1, 1), (1, 2), name="Tiny")
    first = HGraphAgent("seed-only", proposer="uniform", seeds=(1, 2), dgb=0.5).plan(tiny, iterations=400, out=tmp_path)
    side = tmp_path / "Tiny" / "hgraph-seed-only.json"
    assert side.is_file() and first.n_candidates == 2
    calls = []
    real = hgraph_module.hybridize
    monkeypatch.setattr(hgraph_module, "hybridize", lambda *a, **k: calls.append(1) or real(*a, **k))
    again = HGraphAgent("seed-only", proposer="uniform", seeds=(1, 2), dgb=0.5).plan(tiny, iterations=400, out=tmp_path)
    assert calls == [] and np.array_equal(again.actions, first.actions) and again.length == first.length
    # Another H-Graph config is another fused result: fused again (and saved in place of the old one).
    HGraphAgent("seed-only", {"drift_tolerance": 0.7}, proposer="uniform", seeds=(1, 2), dgb=0.5).plan(
        tiny, iterations=400, out=tmp_path)
    assert calls == [1]
    # An edited fused sidecar is named and fused again, never shown.
    meta = json.loads(side.read_text())
    meta["length"] = 1.0
    side.write_text(json.dumps(meta))
    with pytest.warns(UserWarning, match="edited after it was saved"):
        HGraphAgent("seed-only", {"drift_tolerance": 0.7}, proposer="uniform", seeds=(1, 2), dgb=0.5).plan(
            tiny, iterations=400, out=tmp_path)
    assert calls == [1, 1]

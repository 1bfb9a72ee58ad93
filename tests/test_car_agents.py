"""The car (``ditree_gym/robots/car.py``) planned by the Ant's agents, planners, H-Graph and shortcut,
unchanged: the seams that took the Ant's constants now take the robot's (its action bounds, its
collision and success radii) or the maze's scale, and stay bit for bit the Ant's at its scale."""

from __future__ import annotations

import functools
from dataclasses import asdict

import numpy as np
import pytest

from ditree_gym.agents import make_agent
from ditree_gym.envs import make_scenario
from ditree_gym.envs.scenarios import get_scenario, scenario_summary
from ditree_gym.hybrid import HybridConfig, ShortcutConfig, hybridize, shortcut
from ditree_gym.hybrid import params as P
from ditree_gym.hybrid.core import made_with
from ditree_gym.params import COLLISION_RADIUS, SUCCESS_RADIUS
from ditree_gym.planners import KinodynamicRRT
from ditree_gym.planners.proposer import UniformControlProposer
from ditree_gym.robots.car import CarSpec, CarTracker
from ditree_gym.sampler.query import ProposalQuery

SPEC = CarSpec()
#: A loop of 1 m corridors round a 2 x 2 block: start top left, goal bottom right, two ways round.
LOOP = [[1, 1, 1, 1, 1, 1], [1, 0, 0, 0, 0, 1], [1, 0, 1, 1, 0, 1], [1, 0, 1, 1, 0, 1], [1, 0, 0, 0, 0, 1],
        [1, 1, 1, 1, 1, 1]]
SCENARIO = make_scenario(LOOP, (1, 1), (4, 4), name="CarLoop", scale=1.0)
#: Edges per run: the uniform RRT solves the loop in 600-900 of them (seeds 0-2, dgb 0.3), well under a second each.
ITERATIONS = 1500
POOL_SEEDS = (0, 1, 2)


def robot():
    return SPEC.build(SCENARIO)


def replays_to_goal(result, rob) -> bool:
    rep = rob.replay(result.actions)
    return rep.status == "goal" and np.array_equal(rep.snapshots, result.snapshots)


def region_bound(rob) -> float:
    """No successful trajectory of the car is shorter (its inscribed disc, its goal region)."""
    return SCENARIO.geodesic_lower_bound(rob.collision_radius) - rob.success_radius


@functools.lru_cache(maxsize=None)
def pool() -> tuple:
    return tuple(KinodynamicRRT(SCENARIO, UniformControlProposer(), robot=SPEC, seed=s, dgb=0.3).plan(iterations=ITERATIONS)
                 for s in POOL_SEEDS)


# ----- the seams, at the Ant's scale and at the car's -----------------------------------------------

def test_uniform_proposer_spans_the_robots_bounds_and_keeps_the_ants_draws():
    prop = UniformControlProposer()
    rob = robot()
    hist = np.tile(rob.features(rob.start_state()[None]), (256, 1, 1))
    q = rob.proposal_query(hist, np.zeros((256, 2)), np.zeros((256, 2)))
    np.testing.assert_array_equal(q.action_low, [-10, -2])
    a = prop.propose(q, np.random.default_rng(0))
    assert a.shape == (256, prop.chunk, 2)
    assert (a >= rob.action_low).all() and (a <= rob.action_high).all()
    # the whole box is explored, not the Ant's [-1, 1] inside it (before: |u1| <= 1, a tenth of its range)
    assert a[..., 0].min() < -9.5 and a[..., 0].max() > 9.5 and a[..., 1].min() < -1.9 and a[..., 1].max() > 1.9
    # The Ant's bounds (or none) draw exactly what they always drew: rng.uniform(-1, 1), the same bits.
    base = dict(qpos=np.zeros((5, 1, 15)), qvel=np.zeros((5, 1, 14)), prev_action=np.zeros((5, 8)),
                target_xy=np.zeros((5, 2)), local_map=np.zeros((5, 20, 20)))
    none = prop.propose(ProposalQuery(**base), np.random.default_rng(7))
    ant = prop.propose(ProposalQuery(**base, action_low=-np.ones(8), action_high=np.ones(8)), np.random.default_rng(7))
    segments = -(-prop.chunk // prop.hold_steps)
    direct = np.repeat(np.random.default_rng(7).uniform(-1.0, 1.0, size=(5, segments, 8)), prop.hold_steps, axis=1)
    assert np.array_equal(none, direct) and np.array_equal(ant, direct)


def test_geodesic_defaults_are_the_ants_only_in_the_ants_mazes():
    ant = get_scenario("Narrow")
    assert ant.geodesic_lower_bound() == ant.geodesic_lower_bound(COLLISION_RADIUS)
    assert np.array_equal(ant.geodesic_path(), ant.geodesic_path(COLLISION_RADIUS))
    row = scenario_summary(ant)
    assert row["geodesic_to_goal_region"] == round(ant.geodesic_lower_bound() - SUCCESS_RADIUS, 3)
    with pytest.raises(ValueError, match="collision radius"):
        SCENARIO.geodesic_lower_bound()  # the Ant's 1.2 units is no bound in a 1 m maze
    rob = robot()
    row = scenario_summary(SCENARIO, robot=rob)
    assert row["geodesic_to_goal_region"] == round(region_bound(rob), 3)


def test_post_processing_defaults_follow_the_maze_scale_and_are_the_ants_at_its_scale():
    # At the Ant's scale nothing changes: the same fields, the same identity of a saved result.
    assert HybridConfig.for_scale(4.0) == HybridConfig() and ShortcutConfig.for_scale(4.0) == ShortcutConfig()
    assert made_with(HybridConfig.for_scale(4.0)) == made_with(HybridConfig())
    assert HybridConfig.for_scale(4.0, strategy="alignment") == HybridConfig(strategy="alignment")
    # At 1 m cells, a quarter of each Ant length; delta was already a fraction of the cell.
    h, s = HybridConfig.for_scale(1.0), ShortcutConfig.for_scale(1.0)
    assert h.delta_for(SCENARIO) == pytest.approx(0.03) and h.bridge_penalty == pytest.approx(0.03)
    assert h.drift_tolerance == pytest.approx(0.2) and h.bridge_drift_tolerance == pytest.approx(0.3)
    assert s.margins == pytest.approx((0.075, 0.15)) and s.min_saving == pytest.approx(0.015)
    assert h.min_track_speed == pytest.approx(0.1) and h.grace_steps == P.TRACK_GRACE_STEPS  # steps are not scaled
    assert HybridConfig.for_scale(1.0, drift_tolerance=0.5).drift_tolerance == 0.5  # a given field is kept
    # The H-Graph agent given a dict of fields resolves the others per the robot's maze.
    agent = make_agent("hgraph-factorial", proposer="uniform", robot=SPEC, hgraph={"strategy": "radius"})
    got = agent.config_for(SCENARIO)
    assert got == HybridConfig.for_scale(1.0, edge_steps=agent.edge_steps, strategy="radius")
    ant_agent = make_agent("hgraph-factorial", proposer="uniform")
    assert ant_agent.config_for(get_scenario("Narrow")) is ant_agent.hybrid_config
    assert asdict(ant_agent.hybrid_config) == asdict(HybridConfig(edge_steps=ant_agent.edge_steps))


# ----- the agents on the car --------------------------------------------------------------------

def test_rrt_agent_plans_the_car_and_replays_to_the_goal():
    agent = make_agent("rrt", robot=SPEC, seed=0)
    res = agent.plan(SCENARIO, iterations=ITERATIONS)
    rob = robot()
    assert res.success and res.replay_identical and replays_to_goal(res, rob)
    assert res.params["robot"] == SPEC.identity() and res.params["proposer"] == "uniform"
    assert res.length >= region_bound(rob)


def test_h_graph_fuses_a_car_pool_with_the_car_tracker():
    rob = robot()
    cands = pool()
    assert all(c.success and replays_to_goal(c, rob) for c in cands)
    best = min(c.length for c in cands)
    fused = hybridize(list(cands), SCENARIO, robot=rob, tracker=CarTracker(wall_margins=P.VERIFIER_WALL_MARGINS))
    assert fused.status == "goal" and fused.robot == SPEC.identity()
    rep = rob.replay(fused.actions)
    assert rep.status == "goal" and np.array_equal(rep.snapshots, fused.snapshots)
    assert fused.length <= best and fused.length >= region_bound(rob)
    assert fused.delta == pytest.approx(0.03)  # the car's delta: 0.03 x 1 m cells
    # The default tracker is the robot's (the car's) and the default config the car scale's: the same result.
    again = hybridize(list(cands), SCENARIO, robot=SPEC)
    assert np.array_equal(again.actions, fused.actions)


def test_shortcut_shortens_a_car_trajectory_and_replays():
    rob = robot()
    best = min(pool(), key=lambda c: c.length)
    cut = shortcut(best, SCENARIO, robot=rob)
    rep = rob.replay(cut.actions)
    assert cut.status == "goal" and rep.status == "goal" and np.array_equal(rep.snapshots, cut.snapshots)
    assert cut.length <= best.length and cut.length >= region_bound(rob)


def test_guided_planner_plans_the_car_with_the_uniform_proposer():
    rob = robot()
    res = KinodynamicRRT(rob, UniformControlProposer(), seed=0, dgb=0.85, revision=2, guided=True).plan(iterations=ITERATIONS)
    assert res.success and replays_to_goal(res, rob)
    assert res.params["guidance"]["resolution"] == SPEC.lead_resolution
    assert res.length >= region_bound(rob)

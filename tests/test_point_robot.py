"""The robot seam, proven with a second robot: a point mass (``tests/point_robot.py``) planned by
the same planner, agent, H-Graph and shortcut classes as the Ant, every result replayed."""

from __future__ import annotations

import pickle
from dataclasses import replace

import numpy as np
import pytest

from point_robot import L_MAZE, PointSpec
from ditree_gym.agents import make_agent
from ditree_gym.budget import Budget
from ditree_gym.envs import make_scenario
from ditree_gym.planners import KinodynamicRRT, PlanResult
from ditree_gym.planners.proposer import proposer_factory
from ditree_gym.robots import as_robot, robot_spec

SCENARIO = make_scenario(L_MAZE, (1, 1), (3, 1), name="PointL")
SPEC = PointSpec()


def uniform():
    return proposer_factory("point-uniform")[1](1.0)


def replays_to_goal(result, robot) -> bool:
    rep = robot.replay(result.actions)
    return rep.status == "goal" and np.array_equal(rep.snapshots, result.snapshots)


def test_robot_spec_is_a_value_found_by_name_and_identity():
    assert robot_spec("point") == SPEC == pickle.loads(pickle.dumps(SPEC))
    assert robot_spec(SPEC.identity()) == SPEC and robot_spec({"name": "point", "vmax": 2.0}).vmax == 2.0
    assert robot_spec(None) == robot_spec("ant")  # a run without the key is the Ant's
    with pytest.raises(KeyError, match="unknown robot 'truck'"):
        robot_spec("truck")
    with pytest.raises(ValueError, match="robot 'point': bad parameters"):
        robot_spec({"name": "point", "wheels": 4})
    with pytest.raises(ValueError, match="give one or the other"):
        as_robot(SPEC.build(SCENARIO), "ant")
    with pytest.raises(ValueError, match="build it for that scenario"):
        as_robot("Narrow", SPEC.build(SCENARIO))
    live = SPEC.build(SCENARIO)
    assert as_robot(SCENARIO, live) is live and as_robot(live) is live
    # Bad input to the robot's own dynamics is named where it enters.
    with pytest.raises(ValueError, match=r"not finite: actions\[1, 0\] = nan"):
        live.propagate(live.start_state(), [[0.0, 0.0], [np.nan, 0.0]])
    with pytest.raises(ValueError, match=r"actions must have shape \(T, 2\)"):
        live.propagate(live.start_state(), np.zeros((3, 8)))
    with pytest.raises(ValueError, match=r"a point state is a \(4,\) float vector"):
        live.propagate(np.zeros(5), np.zeros((1, 2)))


def test_the_ants_learned_sampler_is_refused_for_another_robot():
    with pytest.raises(ValueError, match="proposer 'flow' is a learned sampler, and robot 'point' ships none"):
        make_agent("baseline", robot=SPEC)
    with pytest.raises(ValueError, match="proposer 'flow-torch' is a learned sampler"):
        make_agent("guided", robot=SPEC, proposer="flow-torch")


def test_point_robot_plans_with_the_uniform_rrt_bit_for_bit():
    robot = SPEC.build(SCENARIO)
    a = KinodynamicRRT(SCENARIO, uniform(), seed=3, dgb=0.3, robot=SPEC).plan(iterations=600)
    b = KinodynamicRRT(robot, uniform(), seed=3, dgb=0.3).plan(iterations=600)
    assert a.success and a.replay_identical and replays_to_goal(a, robot)
    assert np.array_equal(a.actions, b.actions) and np.array_equal(a.tree_edge_xy, b.tree_edge_xy)
    assert a.actions.shape[1] == 2 and a.snapshots.shape[1] == 4 and a.params["edge_steps"] == SPEC.edge_steps
    # The robot is part of the identity: recorded, with no MuJoCo version (it has no simulator).
    assert a.params["robot"] == SPEC.identity() and "mujoco" not in a.params
    assert a.identity["robot"] == SPEC.identity()
    assert np.allclose(a.xy[-1], a.snapshots[-1, :2]) and robot.at_goal(a.xy[-1])


def test_point_robot_plans_with_the_guided_node_choice():
    robot = SPEC.build(SCENARIO)
    res = KinodynamicRRT(robot, uniform(), seed=1, dgb=0.85, revision=2, guided=True).plan(iterations=600)
    assert res.success and res.params["guidance"]["lead"] == "grid-dijkstra" and replays_to_goal(res, robot)
    # The lead inflates the walls by the point's own disk, not the Ant's.
    assert res.length >= SCENARIO.geodesic_lower_bound(SPEC.radius) - SPEC.success_radius


def test_point_robot_pool_agent_saves_reloads_and_resumes(tmp_path):
    agent = make_agent("seed-only", proposer="point-uniform", robot=SPEC, seeds=(1, 2, 3), dgb=0.3)
    assert agent.edge_steps == SPEC.edge_steps and agent.config()["robot"] == SPEC.identity()
    pool = agent.plan(SCENARIO, iterations=600, out=tmp_path)
    robot = SPEC.build(SCENARIO)
    assert sum(c.success for c in pool.candidates) >= 2
    for cand in pool.candidates:
        loaded = PlanResult.load(tmp_path / "PointL" / cand.label, scenario=SCENARIO)
        assert np.array_equal(loaded.actions, cand.actions) and loaded.params["robot"] == SPEC.identity()
        if cand.success:
            assert replays_to_goal(loaded, robot)
    again = make_agent("seed-only", proposer="point-uniform", robot=SPEC, seeds=(1, 2, 3), dgb=0.3)
    resumed = again.plan(SCENARIO, iterations=600, out=tmp_path)
    assert [c.actions.tobytes() for c in resumed.candidates] == [c.actions.tobytes() for c in pool.candidates]
    # The Ant's agent of the same labels is another run: the folder refuses it.
    from ditree_gym.agents import ResultClash
    with pytest.raises(ResultClash, match="robot"):
        make_agent("seed-only", proposer="point-uniform", seeds=(1, 2, 3), dgb=0.3).plan(SCENARIO, iterations=600,
                                                                                           out=tmp_path)


def test_point_robot_run_config_reaches_a_worker_unchanged():
    from ditree_gym.agents.registry import plan_job, plan_job_of

    agent = make_agent("baseline", proposer="point-uniform", robot=SPEC, seed=3, dgb=0.3)
    job = plan_job_of(agent, SCENARIO, agent.candidates()[0], Budget(iterations=600), "PointL/x")
    kwargs = pickle.loads(pickle.dumps(job.kwargs))  # what a process or Ray worker receives
    sent, got = job.kwargs["config"], kwargs["config"]
    assert got.scenario.fingerprint == sent.scenario.fingerprint and replace(got, scenario=sent.scenario) == sent
    assert got.robot == SPEC
    product = plan_job(**kwargs)
    assert product.sidecar["params"]["robot"] == SPEC.identity() and product.sidecar["success"]


def test_point_robot_h_graph_agent_and_shortcut_replay(tmp_path):
    from ditree_gym.hybrid import HybridResult, shortcut

    robot = SPEC.build(SCENARIO)
    agent = make_agent("hgraph-factorial", proposer="point-uniform", robot=SPEC, seeds=(1, 2, 3, 4), dgbs=(0.3,))
    fused = agent.plan(SCENARIO, iterations=600, out=tmp_path)
    assert isinstance(fused, HybridResult) and fused.robot == SPEC.identity()
    rep = robot.replay(fused.actions)
    assert rep.status == "goal" and np.array_equal(rep.snapshots, fused.snapshots)
    # Fused from three successful candidates by bridges the point's tracker executed: shorter than the best.
    assert len(fused.candidate_lengths) >= 2 and not fused.fallback and fused.length < min(fused.candidate_lengths)
    cut = shortcut(fused, SCENARIO, robot=SPEC)
    rep = robot.replay(cut.actions)
    assert rep.status == "goal" and np.array_equal(rep.snapshots, cut.snapshots)
    assert cut.length < fused.length
    # The fused result reloads and replays as the point robot, not the Ant.
    again = make_agent("hgraph-factorial", proposer="point-uniform", robot=SPEC, seeds=(1, 2, 3, 4), dgbs=(0.3,))
    reused = again.plan(SCENARIO, iterations=600, out=tmp_path)
    assert np.array_equal(reused.actions, fused.actions) and reused.robot == SPEC.identity()

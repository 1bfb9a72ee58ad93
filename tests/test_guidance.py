"""Workspace guidance (ditree_gym/planners/guidance.py) and the guided DiTree agent."""

import numpy as np
import pytest
from conftest import SMALL_MAP

from ditree_gym.agents import make_agent
from ditree_gym.envs.maze import MazeMap
from ditree_gym.envs.scenarios import make_scenario
from ditree_gym.planners import Budget, UniformControlProposer
from ditree_gym.planners.guidance import Lead, lead_for
from ditree_gym.planners.results import IDENTITY_KEYS, PlanResult, identity_mismatch
from ditree_gym.planners.rrt import KinodynamicRRT

SCALE = 4.0


def cell_xy(walls, rc):
    return MazeMap.parse(walls).cell_to_xy(rc)


def test_the_lead_goes_around_the_wall():
    """SMALL_MAP is an L-corridor: from (1, 1) the goal (3, 1) is 8 units straight down through a wall;
    the route runs right along row 1, down column 3 and back along row 3."""
    walls = np.array(SMALL_MAP, dtype=bool)
    start, goal = cell_xy(SMALL_MAP, (1, 1)), cell_xy(SMALL_MAP, (3, 1))
    lead = Lead(walls, goal, scale=SCALE)
    assert np.linalg.norm(goal - start) == pytest.approx(8.0)
    # The disk's route: two 8-unit legs and the 8-unit drop, less the corners cut (>= 20), grid overhead < 8%.
    assert 20.0 < float(lead.cost_to_go(start)) < 24.0 * 1.08
    target = lead.lead_target(start, lookahead=6.0)
    straight = start + 6.0 * (goal - start) / np.linalg.norm(goal - start)  # the straight line's point: in the wall
    assert lead.is_free(straight[None]).tolist() == [False]
    assert target[0] > start[0] + 4.0 and abs(target[1] - start[1]) < 1.0  # along the corridor, to the right
    assert lead.is_free(target[None]).tolist() == [True]
    # From the bottom of column 3 the lead turns toward the goal; near the goal the target is the goal.
    below = lead.lead_target(cell_xy(SMALL_MAP, (3, 3)), lookahead=6.0)
    assert below[0] < cell_xy(SMALL_MAP, (3, 3))[0] - 4.0
    assert np.array_equal(lead.lead_target(goal + [0.5, 0.0]), goal)
    # Cost-to-go falls along the route.
    route = [cell_xy(SMALL_MAP, rc) for rc in [(1, 1), (1, 2), (1, 3), (2, 3), (3, 3), (3, 2), (3, 1)]]
    costs = lead.cost_to_go(np.array(route))
    assert np.all(np.diff(costs) < 0) and costs[-1] == pytest.approx(0.0, abs=0.5)


def test_an_unreachable_goal_is_refused_before_planning():
    walls = np.array(SMALL_MAP, dtype=bool)
    walls[2, 3] = True  # cut the L: rows 1 and 3 no longer meet
    lead = Lead(walls, cell_xy(walls, (3, 1)), scale=SCALE, name="scenario 'Cut'")
    with pytest.raises(ValueError, match="scenario 'Cut': the goal .* cannot be reached from the start"):
        lead.check_reachable(cell_xy(walls, (1, 1)))
    assert np.isinf(lead.cost_to_go(cell_xy(walls, (1, 1))))
    with pytest.raises(ValueError, match="not clear of the walls"):
        Lead(walls, cell_xy(walls, (0, 0)), scale=SCALE)  # a goal inside a wall


def test_the_planner_checks_the_lead_before_planning(monkeypatch):
    """KinodynamicRRT(guided=True) builds the lead and runs its reachability check (tested above on a
    cut map; a Scenario with a goal cut off cannot be built) in its constructor, before any planning."""
    import ditree_gym.planners.guidance as guidance

    sc = make_scenario(SMALL_MAP, (1, 1), (3, 1), name="Reach")
    lead_for(sc)  # reachable: no error
    checked = []

    def refuse(lead, start_xy):
        checked.append(np.asarray(start_xy).tolist())
        raise ValueError(f"{lead.name}: the goal cannot be reached from the start")

    monkeypatch.setattr(guidance.Lead, "check_reachable", refuse)
    with pytest.raises(ValueError, match="scenario 'Reach'"):
        KinodynamicRRT(sc, UniformControlProposer(), revision=2, guided=True)
    assert checked == [sc.start_xy.tolist()]
    with pytest.raises(ValueError, match="needs planner revision 2"):
        KinodynamicRRT(sc, UniformControlProposer(), guided=True)


def test_the_guided_agent_plans_to_the_goal_and_records_its_identity(tmp_path):
    """The learned sampler, guided, reaches the goal of the L-corridor in a few edges;
    the result replays, carries ``guidance`` and is another run than the unguided planner's."""
    sc = make_scenario(SMALL_MAP, (1, 1), (3, 1), name="SmallL")
    agent = make_agent("guided")
    assert agent.revision == 2 and agent.config()["guided"] is True
    res = agent.plan(sc, iterations=40, out=tmp_path)
    assert res.success and res.replay_identical
    assert "guidance" in IDENTITY_KEYS and res.params["guidance"]["lookahead"] > 0
    assert res.params["planner_revision"] == 2
    loaded = PlanResult.load(tmp_path / "SmallL" / agent.candidates()[0].label, scenario=sc)  # replayed from the start
    assert loaded.success and loaded.params["guidance"] == res.params["guidance"]
    cand, budget = agent.candidates()[0], Budget(iterations=40)
    unguided = make_agent("baseline", revision=2).run_params(sc, cand, budget)
    assert "guidance" not in unguided and "guidance" not in make_agent("baseline").run_params(sc, cand, budget)
    assert set(identity_mismatch(res.params, unguided)) == {"guidance", "proposer_identity"}  # and its Euler steps
    with pytest.raises(ValueError, match="planner revision 2"):
        make_agent("guided", revision=1)


def test_a_guided_pool_fuses_with_h_graph(tmp_path):
    """``hgraph-guided``: the guided planner's seeds as a pool (``guided-seeds``), every candidate
    guided and revision 2, fused by H-Graph into a result that replays and is never longer than the
    pool's best."""
    sc = make_scenario(SMALL_MAP, (1, 1), (3, 1), name="SmallL")
    pool_agent = make_agent("guided-seeds", seeds=[42, 142])
    assert pool_agent.pool and all(pool_agent.run_params(sc, c, Budget(iterations=40))["guidance"]
                                   for c in pool_agent.candidates())
    with pytest.raises(ValueError, match="planner revision 2"):
        make_agent("guided-seeds", revision=1)
    fused = make_agent("hgraph-guided", seeds=[42, 142]).plan(sc, iterations=40, out=tmp_path)
    pool = PlanResult.load(tmp_path / "SmallL" / pool_agent.candidates()[0].label, scenario=sc)
    assert pool.params["guidance"] and pool.params["planner_revision"] == 2
    assert fused.success and fused.n_successful == 2 and fused.length <= fused.best_individual + 1e-9


def test_the_guided_agents_sample_with_their_own_euler_steps_and_say_so():
    """Guided runs integrate the flow with GUIDED_EULER_STEPS (1), recorded in the proposer's identity, so
    they are never taken for runs of the sampler's own 2 steps; the baseline keeps 2."""
    from ditree_gym.planners.params import GUIDED_EULER_STEPS
    from ditree_gym.planners.proposer import UniformControlProposer, with_euler_steps
    from ditree_gym.sampler.params import EULER_STEPS

    sc, budget = make_scenario(SMALL_MAP, (1, 1), (3, 1), name="SmallL"), Budget(iterations=5)
    for name in ("guided", "guided-seeds"):
        agent = make_agent(name)
        assert agent.run_params(sc, agent.candidates()[0], budget)["proposer_identity"]["euler_steps"] == GUIDED_EULER_STEPS
    base = make_agent("baseline")
    assert base.run_params(sc, base.candidates()[0], budget)["proposer_identity"]["euler_steps"] == EULER_STEPS != GUIDED_EULER_STEPS
    flow = base.make_proposer(1.0)
    one = with_euler_steps(flow, 1)
    assert one.steps == 1 and one.identity["euler_steps"] == 1 and flow.steps == EULER_STEPS  # a copy, the original kept
    uniform = UniformControlProposer()
    assert with_euler_steps(uniform, 1) is uniform  # nothing to integrate
    with pytest.raises(ValueError, match="positive integer"):
        with_euler_steps(flow, 0)
    bare = with_euler_steps(flow, 2)
    del bare.identity
    with pytest.raises(ValueError, match="does not record its Euler steps"):
        with_euler_steps(bare, 1)

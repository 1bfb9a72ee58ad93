"""In-plan physics: a plan's edges, stepped two actions per call, give the bits of one long propagation.

A guided plan steps each edge ``action_horizon`` (2) env steps per call through the Ant's edge batch
(:class:`~ditree_gym.robots.ant.AntEdges`) and judges the sub-steps of each call with the box test
of :meth:`StateValidity._box_clear <ditree_gym.envs.validity.StateValidity>` before the per-point one.
These tests hold both to the plain references: :meth:`AntRobot.propagate` of the same actions from the
same snapshot (states, codes, the goal) and :meth:`MazeMap.disk_collides` (every pose's verdict).
"""

from __future__ import annotations

import numpy as np
import pytest

from ditree_gym.envs.dynamics import first_event, smooth_random_actions
from ditree_gym.envs.maze import MazeMap
from ditree_gym.envs.scenarios import get_scenario
from ditree_gym.envs.validity import CLEAR_MARGIN, COLLISION, FLIP, VALID, StateValidity, torso_up_z
from ditree_gym.robots.ant import AntSpec

EDGE, H = 64, 2  # the planner's edge length and the flow sampler's action horizon


def _starts(robot):
    """Narrow's start cell has walls above, below and to the left, its goal cell a free cell to the
    left: starts 0.03 clear of a wall (collisions, a flip), in the open, and just outside the goal."""
    sc = robot.scenario
    near = [robot.dynamics.initial_snapshot(sc.start_xy + np.array(off)) for off in ([0, 0.77], [0, -0.77], [-0.77, 0])]
    return near + [robot.dynamics.initial_snapshot(sc.start_xy),
                   robot.dynamics.initial_snapshot(sc.goal_xy - np.array([robot.success_radius + 0.03, 0.0]))]


def _in_plan(batch, slot, start, actions, h=H):
    """Step ``actions`` (T, 8) from ``start`` in ``slot`` of ``batch``, ``h`` per call as a plan does,
    until a call's codes show a collision or flip: (states (n, S), codes (n,)) of the steps run."""
    states, codes = np.full((len(actions), len(start)), np.nan), np.zeros(len(actions), dtype=np.int64)
    batch.load(slot, start)
    for s in range(0, len(actions), h):
        n = min(h, len(actions) - s)
        got = batch.step(np.array([slot]), actions[None, s : s + h], [states[s : s + n]])
        assert got.shape == (1, h) and got.dtype == codes.dtype
        assert (got[0, n:] == VALID).all()  # beyond the edge's end: VALID by the EdgeBatch contract
        codes[s : s + n] = got[0, :n]
        if (got[0, :n] != VALID).any():
            return states[: s + n], codes[: s + n]
    return states, codes


def test_two_steps_a_call_give_the_states_codes_and_goal_of_one_propagation():
    robot = AntSpec().build(get_scenario("Narrow"))
    seen = set()
    with robot.edges(1) as batch:
        for start in _starts(robot):
            for seed in range(4):
                actions = smooth_random_actions(np.random.default_rng(seed), EDGE, amplitude=1.0, knot_every=4)
                ref = robot.propagate(start, actions, stop_at_goal=False)
                states, codes = _in_plan(batch, 0, start, actions)
                t, status = first_event(codes, None)
                assert (t, status) == (ref.event_step, ref.status)
                # The in-plan run stops at the end of the call holding the event: its states up to the
                # event are the propagation's, bit for bit (the propagation ends at the event).
                n = len(ref)
                assert np.array_equal(states[:n], ref.snapshots)
                goal = robot.at_goal(robot.xy(states))
                assert np.array_equal(goal[:n], robot.at_goal(ref.xy))
                # What the planner decides from the codes and goal flags: the propagation's own stop.
                stop = robot.propagate(start, actions, stop_at_goal=True)
                assert first_event(codes, goal) == (stop.event_step, stop.status)
                seen.add(stop.status)
                seen.add(status)
    assert {"collision", "flip", "goal", "running"} <= seen  # every outcome was exercised


@pytest.mark.parametrize("threads", [1, 2])
def test_several_slots_and_short_last_calls_match_the_propagation(threads):
    """Three slots stepped together, edges of 7 actions (the last call executes one of two), slots
    refilled as they collide: each slot's states and codes as its own propagation's."""
    robot = AntSpec().build(get_scenario("Narrow"))
    starts = _starts(robot)
    rng = np.random.default_rng(5)
    with robot.edges(3, threads) as batch:
        for round_ in range(4):
            picks = [starts[(round_ + j) % len(starts)] for j in range(3)]
            # 8 actions of which the 7th is an edge's last: the last call passes 2 and executes 1.
            acts = np.stack([smooth_random_actions(rng, 8, amplitude=1.0, knot_every=2) for _ in range(3)])
            states = np.full((3, 7, len(picks[0])), np.nan)
            codes = np.zeros((3, 7), dtype=np.int64)
            for j, p in enumerate(picks):
                batch.load(j, p)
            live = [0, 1, 2]
            for s in range(0, 7, H):
                n = min(H, 7 - s)
                slots = np.array(live)
                got = batch.step(slots, acts[slots, s : s + H], [states[j, s : s + n] for j in live])
                assert (got[:, n:] == VALID).all()
                codes[slots, s : s + n] = got[:, :n]
                live = [j for j, row in zip(live, got) if (row[:n] == VALID).all()]
            for j, p in enumerate(picks):
                ref = robot.propagate(p, acts[j, :7], stop_at_goal=False)
                assert first_event(codes[j][: len(ref)], None) == (ref.event_step, ref.status)
                assert np.array_equal(states[j, : len(ref)], ref.snapshots)
        # A short call whose one executed step collides (the disk starts 0.1 into the wall above):
        # the step it did not execute is VALID, though its padded sub-steps repeat the colliding pose.
        inside = robot.dynamics.initial_snapshot(robot.scenario.start_xy + np.array([0.0, 0.9]))
        for j in range(3):
            batch.load(j, inside if j == 1 else starts[3])
        out = np.empty((3, 2, len(inside)))
        got = batch.step(np.arange(3), rng.uniform(-1, 1, (3, 2, 8)), [out[0], out[1, :1], out[2]])
        assert got[1].tolist() == [COLLISION, VALID] and (got[[0, 2]] == VALID).all()


def _reference_codes(validity, poses):
    """The per-point verdicts: the maze's own disk test, a flip outranking a collision."""
    codes = np.where(validity.maze.disk_collides(poses[..., :2], validity.collision_radius), COLLISION, VALID)
    return np.where(torso_up_z(poses[..., 3:7]) < validity.flip_up_z, FLIP, codes)


def _clusters(maze, radius, rng, n):
    """``n`` batches of 10 poses (xy spread over at most 0.2 units, as the sub-steps of two env
    steps are) centred on random points, points on the cell grid offset by the radius (the
    margin band and both sides of it), cell edges and corners, and points off the map."""
    lo, hi = maze.bounds
    s, r = maze.scale, radius
    centres = rng.uniform(np.asarray(lo) - 2, np.asarray(hi) + 2, (n, 2))
    grid = np.round(centres / s) * s
    offsets = rng.choice([r, -r, 0.0, r + 1e-9, r - 1e-9, r + 2 * CLEAR_MARGIN, r + 3 * CLEAR_MARGIN, r + 1e-3,
                          r - 1e-3, s / 2, r + 0.1], size=(n, 2)) * rng.choice([-1.0, 1.0], size=(n, 2))
    centres[n // 2 :] = (grid + offsets)[n // 2 :]
    # A quarter on the edge between two free cells, the ant crossing it (jittered along the edge).
    cells = maze.free_cells()
    pick, step = cells[rng.integers(len(cells), size=n // 4)], np.array([[0, 1], [1, 0]])[rng.integers(2, size=n // 4)]
    mid = (maze.cell_to_xy(pick) + maze.cell_to_xy(pick + step)) / 2
    along = np.where(step[:, :1] == 1, [[1.0, 0.0]], [[0.0, 1.0]])  # a row step: the edge runs along x
    centres[: n // 4] = mid + along * rng.uniform(-0.4 * s, 0.4 * s, (n // 4, 1))
    spread = rng.choice([0.0, 1e-6, 0.05, 0.2], size=(n, 1, 1))
    xy = centres[:, None, :] + spread * rng.uniform(-0.5, 0.5, (n, 10, 2))
    quat = rng.normal(size=(n, 10, 4))
    quat[rng.uniform(size=n) < 0.8] = (1.0, 0.02, -0.01, 0.3)  # most batches upright
    quat /= np.linalg.norm(quat, axis=-1, keepdims=True)
    z = np.full((n, 10, 1), 0.75)
    return np.concatenate([xy, z, quat], axis=-1)


@pytest.mark.parametrize("name", ["Narrow", "Shapes2", "RandHugeEasy", "tight"])
def test_the_box_test_gives_every_pose_the_per_point_verdict(name):
    if name == "tight":  # cells narrower than the disk: the box test must never decide
        maze = MazeMap.parse([[1, 1, 1, 1], [1, 0, 0, 1], [1, 0, 1, 1], [1, 1, 1, 1]], scale=1.0)
        validity = StateValidity(maze, maze.cell_to_xy((1, 1)))
    else:
        sc = get_scenario(name)
        validity = StateValidity(sc.maze, sc.goal_xy)
    rng = np.random.default_rng(31)
    poses = _clusters(validity.maze, validity.collision_radius, rng, 300 if name == "tight" else 1500)
    decided = pointwise = 0
    for batch in poses:
        got = validity.classify(batch)
        want = _reference_codes(validity, batch)
        assert got.dtype == want.dtype and np.array_equal(got, want), batch
        assert np.array_equal(validity.disk_collides(batch[:, :2]),
                              validity.maze.disk_collides(batch[:, :2], validity.collision_radius))
        clear = validity._box_clear(batch[:, :2])
        decided += clear
        lo, hi = batch[:, :2].min(axis=0), batch[:, :2].max(axis=0)
        pointwise += clear and validity._rect_clear(*lo, *hi) is None
    # The test exercised every path: batches the box test decided (on their box, and point by point
    # across cell edges) and batches it left to the per-point array test.
    if name == "tight":
        assert decided == 0
    else:
        assert 50 < decided < len(poses) - 50 and pointwise > 20
    # Shapes other than (10, 7): one pose, a (2, 5, 7) block, none.
    for shaped in (poses[0, 0], poses[:2, :5], poses[0, :0]):
        assert np.array_equal(validity.classify(shaped), _reference_codes(validity, shaped))



def test_the_planners_step_reports_the_propagations_goal_and_steps():
    """``_Search.step`` (what a plan times as physics) on edges of 7 env steps, 2 per call (the last
    call executes 1), started just outside the goal: its codes, goal flags and step counts are those
    of one propagation of the edge's actions, and the states it keeps are the propagation's."""
    from ditree_gym.budget import Budget
    from ditree_gym.planners.proposer import UniformControlProposer
    from ditree_gym.planners.rrt import KinodynamicRRT, _Search

    rrt = KinodynamicRRT("Narrow", UniformControlProposer(action_horizon=H), revision=2, edge_steps=7)
    robot, L = rrt.robot, 7
    rng = np.random.default_rng(7)
    goals = edges = 0
    with robot.edges(1) as batch:
        search = _Search(rrt, Budget.of(None, 1), batch)
        for start in _starts(robot)[3:] * 3:
            actions = smooth_random_actions(rng, 8, amplitude=1.0, knot_every=2)  # the 8th is never executed
            batch.load(0, start)
            search.slot_steps[0] = 0
            codes, goal, n_done = [], [], []
            for s in range(0, L, H):
                c, g, n = search.step(np.zeros(1, dtype=np.int64), actions[None, s : s + H])
                assert c.shape == g.shape == (1, H) and n.dtype == np.int64 and g.dtype == bool
                assert not g[0, n[0]:].any() and (c[0, n[0]:] == VALID).all()
                codes += c[0, : n[0]].tolist()
                goal += g[0, : n[0]].tolist()
                n_done.append(int(n[0]))
                search.slot_steps[0] = s + n[0]
            ref = robot.propagate(start, actions[:L], stop_at_goal=False)
            edges += 1
            assert n_done == [2, 2, 2, 1] and search.env_steps == L * edges
            assert first_event(np.array(codes), None) == (ref.event_step, ref.status)
            k = len(ref)
            assert goal[:k] == robot.at_goal(ref.xy).tolist()
            assert np.array_equal(search.slot_states[0, :k], ref.snapshots)
            assert np.array_equal(search.slot_actions[0, :L], actions[:L])
            goals += any(goal)
    assert goals > 0

"""DiTree's car as a robot (``ditree_gym/robots/car.py``): its equations, bounds, portability,
collision discs, start headings, edge batch, tracker and a plan with the uniform proposer."""

from __future__ import annotations

import hashlib
import math
import pickle

import numpy as np
import pytest

from ditree_gym.envs import make_scenario
from ditree_gym.envs.scenarios import get_scenario, load_scenarios
from ditree_gym.envs.validity import COLLISION, VALID
from ditree_gym.planners import KinodynamicRRT
from ditree_gym.planners.proposer import UniformControlProposer
from ditree_gym.robots import as_robot, robot_spec
from ditree_gym.robots.car import (CAR_LAYOUT, START_HEADING_DEG, CarSpec, car_discs, car_rollout, car_scenario,
                                   car_step)

SPEC = CarSpec()

#: sha256 of the 500 states (little-endian float64) of :func:`_digest_states`, computed once
#: (x86-64, numpy's float64 arithmetic): the car's dynamics give these bits on every machine.
TRAJECTORY_DIGEST = "1cd9a3a58fe37345a928d2a97d864067d5626eaf0fb5dfaddf37bc1130d303cc"

#: A corridor of three free cells (1 m each) on row 1, x in [-1.5, 1.5], y in [-0.5, 0.5], closed by walls.
CORRIDOR = [[1, 1, 1, 1, 1], [1, 0, 0, 0, 1], [1, 1, 1, 1, 1]]
#: An L-shaped corridor: right along the top, down, left along the bottom.
L_MAZE = [[1, 1, 1, 1, 1], [1, 0, 0, 0, 1], [1, 1, 1, 0, 1], [1, 0, 0, 0, 1], [1, 1, 1, 1, 1]]


def expected_step(s, a, spec=SPEC):
    """One Euler step by the formulas, in Python floats and the math module (independent of the code)."""
    x, y, psi, v, d, delta = (float(c) for c in s)
    u1 = min(max(float(a[0]), -10.0), 10.0)
    u2 = min(max(float(a[1]), -2.0), 2.0)
    fx = (spec.Cm1 - spec.Cm2 * v) * d - spec.Cr2 * v ** 2 - spec.Cr0 * math.tanh(5 * v)
    nxt = [x + spec.dt * v * math.cos(psi + spec.C1 * delta), y + spec.dt * v * math.sin(psi + spec.C1 * delta),
           psi + spec.dt * v * spec.C2 * delta, v + spec.dt * fx / spec.m * math.cos(spec.C1 * delta),
           d + spec.dt * u1, delta + spec.dt * u2]
    nxt[3] = min(max(nxt[3], 0.0), 10.0)
    nxt[4] = min(max(nxt[4], -1.0), 1.0)
    nxt[5] = min(max(nxt[5], -0.4), 0.4)
    return np.array(nxt)


# ----- the spec ------------------------------------------------------------------------------------

def test_spec_is_a_registered_value_with_ditrees_constants():
    assert robot_spec("car") == SPEC == pickle.loads(pickle.dumps(SPEC)) == robot_spec(SPEC.identity())
    ident = SPEC.identity()
    assert ident["name"] == "car" and ident["revision"] == 1
    assert (ident["m"], ident["C1"], ident["C2"], ident["Cm1"], ident["Cm2"], ident["Cr0"], ident["Cr2"]) == \
        (0.043, 0.5, 15.5, 0.28, 0.05, 0.011, 0.006)
    assert SPEC.edge_steps == 64 and SPEC.sampler == "flow" and SPEC.sampler_folder == "car_sampler" and SPEC.action_dim == 2
    assert SPEC.lead_resolution == 0.125 and SPEC.lead_lookahead == 2.0  # the Ant's 0.5 and 8 units / 4
    assert SPEC.layout == CAR_LAYOUT and CAR_LAYOUT.size == 6
    with pytest.raises(ValueError, match="revision 1 only"):
        CarSpec(revision=2)
    robot = SPEC.build(get_scenario("Narrow"))
    assert robot.record() == {"robot": ident}
    np.testing.assert_array_equal(robot.action_low, [-10, -2])
    np.testing.assert_array_equal(robot.action_high, [10, 2])
    # full lock turns on 1 / (C2 delta_max) = 0.16 m
    assert abs(1 / (SPEC.C2 * SPEC.delta_max) - 0.16) < 2e-3


# ----- the equations and the bounds ----------------------------------------------------------------

@pytest.mark.parametrize("state, action", [
    ([0.3, -0.2, 0.7, 1.5, 0.4, 0.2], [3.0, -1.0]),
    ([-2.0, 5.0, -3.9, 3.2, -0.7, -0.35], [-7.5, 1.5]),
    ([1.0, 1.0, 40.0, 0.05, 0.02, 0.1], [0.0, 0.0]),  # heading far from [-pi, pi]: range reduction
    ([0.0, 0.0, 0.0, 0.0, 1.0, 0.0], [10.0, 2.0]),  # at rest, full throttle
])
def test_one_step_is_the_formulas(state, action):
    got = car_step(np.array(state), np.array(action), SPEC)
    np.testing.assert_allclose(got, expected_step(state, action), rtol=0, atol=1e-12)


def test_the_bounds_are_enforced():
    # actions beyond the bounds act as the bounds
    s = np.array([0.0, 0.0, 0.5, 1.0, 0.2, 0.1])
    np.testing.assert_array_equal(car_step(s, np.array([50.0, -9.0]), SPEC), car_step(s, np.array([10.0, -2.0]), SPEC))
    # no reverse: full brake from a crawl stops at v = 0 and stays there
    s = np.array([0.0, 0.0, 0.0, 0.01, -1.0, 0.0])
    for _ in range(20):
        s = car_step(s, np.array([-10.0, 0.0]), SPEC)
        assert s[3] >= 0.0
    assert s[3] == 0.0
    # D and delta saturate at their bounds
    s = car_step(np.array([0.0, 0.0, 0.0, 1.0, 0.99, 0.39]), np.array([10.0, 2.0]), SPEC)
    assert s[4] == 1.0 and s[5] == 0.4
    s = car_step(np.array([0.0, 0.0, 0.0, 1.0, -0.99, -0.39]), np.array([-10.0, -2.0]), SPEC)
    assert s[4] == -1.0 and s[5] == -0.4
    # random driving never leaves the box
    rng = np.random.default_rng(3)
    states = car_rollout(np.zeros(6), rng.uniform([-10, -2], [10, 2], size=(2000, 2)), SPEC)
    assert states[:, 3].min() >= 0 and states[:, 3].max() <= 10
    assert np.abs(states[:, 4]).max() <= 1 and np.abs(states[:, 5]).max() <= 0.4
    # top speed at D = 1 is about 3.7 m/s
    s = np.array([0.0, 0.0, 0.0, 0.0, 1.0, 0.0])
    for _ in range(1000):
        s = car_step(s, np.zeros(2), SPEC)
    assert 3.6 < s[3] < 3.8


def test_vectorised_steps_equal_single_steps_bit_for_bit():
    rng = np.random.default_rng(5)
    states = np.concatenate([rng.uniform(-3, 3, (2, 3, 3)), rng.uniform(0, 4, (2, 3, 1)),
                             rng.uniform(-1, 1, (2, 3, 1)), rng.uniform(-0.4, 0.4, (2, 3, 1))], axis=-1)
    actions = rng.uniform([-10, -2], [10, 2], size=(2, 3, 2))
    batch = car_step(states, actions, SPEC)
    for i in range(2):
        for j in range(3):
            np.testing.assert_array_equal(batch[i, j], car_step(states[i, j], actions[i, j], SPEC))


def _digest_states() -> np.ndarray:
    rng = np.random.default_rng(2024)
    acts = np.repeat(rng.uniform(SPEC.action_low, SPEC.action_high, size=(50, 2)), 10, axis=0)
    return car_rollout(np.array([0.0, 0.0, 0.3, 0.0, 0.0, 0.0]), acts, SPEC)


def test_trajectories_are_deterministic_and_portable():
    a, b = _digest_states(), _digest_states()
    assert a.shape == (500, 6) and a.tobytes() == b.tobytes()
    assert hashlib.sha256(a.astype("<f8").tobytes()).hexdigest() == TRAJECTORY_DIGEST


# ----- collision, goal and the scenario ------------------------------------------------------------

def test_driving_into_a_wall_stops_at_the_first_overlapping_step():
    robot = SPEC.build(make_scenario(CORRIDOR, (1, 1), (1, 3), name="CarCorridor", scale=1.0))
    start = robot.start_state()
    assert start.tolist() == [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # cell (1, 1) centre, heading +x
    acts = np.tile([10.0, 0.0], (300, 1))
    free = car_rollout(start, acts, SPEC)
    # the right wall's face is at x = 1.5: the front disc (0.075 ahead, radius 0.1) overlaps it once x > 1.325
    expected = int(np.argmax(free[:, 0] > 1.5 - SPEC.disc_offset - SPEC.disc_radius))
    assert expected > 0
    prop = robot.propagate(start, acts, stop_at_goal=False)
    assert prop.status == "collision" and prop.event_step == expected and len(prop) == expected + 1
    np.testing.assert_array_equal(prop.snapshots, free[: expected + 1])
    assert robot.codes(prop.snapshots[:expected]).tolist() == [VALID] * expected
    # with the goal checked, the same run stops in the goal region first (goal cell centre x = 1.0, 0.5 m)
    prop = robot.propagate(start, acts)
    assert prop.status == "goal" and abs(prop.xy[-1, 0] - 1.0) <= 0.5 < abs(prop.xy[-2, 0] - 1.0)


def test_the_discs_follow_the_heading():
    psi = 1.1
    s = np.array([0.2, -0.3, psi, 0.0, 0.0, 0.0])
    front, rear = car_discs(s, SPEC)
    off = 0.075 * np.array([math.cos(psi), math.sin(psi)])
    np.testing.assert_allclose(front, s[:2] + off, atol=1e-15)
    np.testing.assert_allclose(rear, s[:2] - off, atol=1e-15)
    robot = SPEC.build(make_scenario(CORRIDOR, (1, 1), (1, 3), name="CarCorridor", scale=1.0))
    # in the corridor (y in [-0.5, 0.5]), pointing straight up at y = 0.3: the front disc reaches
    # 0.3 + 0.175 < 0.5, clear; at y = 0.33 it reaches 0.505: a collision, though the centre is 0.17 m off
    up = math.pi / 2
    assert robot.codes(np.array([0.0, 0.3, up, 0, 0, 0])) == VALID
    assert robot.codes(np.array([0.0, 0.33, up, 0, 0, 0])) == COLLISION
    # the same point lying along the corridor is clear: only the heading moved the discs
    assert robot.codes(np.array([0.0, 0.33, 0.0, 0, 0, 0])) == VALID
    # pointing down, the rear disc is the one that reaches the top wall
    assert robot.codes(np.array([0.0, 0.33, -up, 0, 0, 0])) == COLLISION
    # batched codes keep the leading shape
    assert robot.codes(np.zeros((4, 3, 6)) + np.array([0.0, 0.0, 0, 0, 0, 0])).shape == (4, 3)


def test_car_scenarios_keep_the_cells_at_one_metre():
    for name, ant in load_scenarios().items():
        robot = SPEC.build(ant)
        car = robot.scenario
        assert car.maze.scale == 1.0 and car.name == name
        assert car.start_cell == ant.start_cell and car.goal_cell == ant.goal_cell
        np.testing.assert_array_equal(car.maze.walls, ant.maze.walls)
        assert car.fingerprint != ant.fingerprint
        assert car_scenario(car) is car
        start = robot.start_state()
        np.testing.assert_array_equal(start[:2], car.maze.cell_to_xy(car.start_cell))
        assert start[2] == math.radians(START_HEADING_DEG.get(name, 0.0)) and start[3:].tolist() == [0, 0, 0]
        assert robot.codes(start) == VALID
    assert START_HEADING_DEG["RaceTrack"] == 270 and START_HEADING_DEG["RandHugeMedium"] == 90
    # a custom maze starts at heading 0, even under a benchmark's name
    boxes = load_scenarios()["Boxes"]
    other = make_scenario(CORRIDOR, (1, 1), (1, 3), name="Boxes", scale=1.0)
    assert SPEC.build(other).start_state()[2] == 0.0 and SPEC.build(boxes).start_state()[2] == math.radians(45)
    # as_robot builds the car of a named scenario; a live car is checked against the scenario it is given for
    car = as_robot("Narrow", "car")
    assert car.spec == SPEC and car.scenario.maze.scale == 1.0


# ----- the planners' interfaces ----------------------------------------------------------------------

def test_edge_batch_equals_propagate_slot_by_slot():
    robot = SPEC.build(make_scenario(L_MAZE, (1, 1), (3, 1), name="CarL", scale=1.0))
    rng = np.random.default_rng(11)
    starts = [robot.start_state(), np.array([0.0, 1.0, 0.3, 1.2, 0.3, 0.1]), np.array([1.0, 0.5, -1.6, 0.8, 0.0, -0.2])]
    h = 12
    chunks = [rng.uniform([-10, -2], [10, 2], size=(3, h, 2)) for _ in range(3)]
    counts = [[h, h - 5, h], [h, h, 3], [h, 7, h]]
    with robot.edges(4) as edges:
        slots = np.array([2, 0, 3])
        for j, i in enumerate(slots):
            edges.load(int(i), starts[j])
        ran = [[] for _ in range(3)]
        codes_all = [[] for _ in range(3)]
        for acts, n in zip(chunks, counts):
            out = [np.empty((n[j], 6)) for j in range(3)]
            codes = edges.step(slots, acts, out)
            assert codes.shape == (3, h)
            for j in range(3):
                ran[j].append((acts[j, : n[j]], out[j]))
                codes_all[j].append(codes[j, : n[j]])
                assert (codes[j, n[j]:] == VALID).all()
    for j in range(3):
        actions = np.concatenate([a for a, _ in ran[j]])
        states = np.concatenate([s for _, s in ran[j]])
        prop = robot.propagate(starts[j], actions, stop_at_goal=False)
        want = robot.codes(car_rollout(starts[j], actions, SPEC))
        np.testing.assert_array_equal(np.concatenate(codes_all[j]), want)
        n = len(prop)
        np.testing.assert_array_equal(states[:n], prop.snapshots)  # bit for bit, up to its first collision


def test_replay_refuses_bad_actions_and_query_is_well_formed():
    robot = SPEC.build(get_scenario("Narrow"))
    with pytest.raises(ValueError, match=r"shape \(T, 2\)"):
        robot.replay(np.zeros((5, 8)))
    with pytest.raises(ValueError, match="finite"):
        robot.replay(np.array([[0.0, np.nan]]))
    with pytest.raises(ValueError, match=r"\[-2.0, 2.0\] for control 1 .*actions\[1, 1\] = 3.0"):
        robot.replay(np.array([[0.0, 0.0], [0.0, 3.0]]))
    rep = robot.replay(np.zeros((10, 2)))
    assert rep.status == "running" and rep.snapshots.shape == (11, 6) and rep.layout == CAR_LAYOUT
    hist = np.tile(robot.features(robot.start_state()[None]), (2, 3, 1))
    q = robot.query(hist, np.zeros((2, 2)), np.zeros((2, 2)))
    assert q.qpos.shape == (2, 3, 3) and q.qvel.shape == (2, 3, 3) and q.local_map.shape == (2, 20, 20)
    assert q.action_dim == 2 and len(q) == 2


@pytest.mark.parametrize("name", ["Narrow", "Shapes2"])
def test_tracker_drives_the_route_to_the_goal(name):
    robot = SPEC.build(get_scenario(name))
    start = robot.start_state()
    # the wall-hugging geodesic at the car's collision radius: the first attempt (carrot on the route)
    # clips a corner, the carrot held 0.15 m off the walls then follows it (measured on all 15 scenarios)
    route = robot.scenario.geodesic_path(robot.collision_radius)
    tracker = robot.tracker()
    prop = tracker.track(start, route, robot, 5000, np.random.default_rng(0))
    assert prop.status == "goal"
    assert (robot.codes(prop.snapshots) == VALID).all() and prop.snapshots[:, 3].max() <= 1.0 + 1e-9
    rep = robot.replay(prop.actions)
    assert rep.status == "goal" and np.array_equal(rep.snapshots[1:], prop.snapshots)
    bound = robot.scenario.geodesic_lower_bound(robot.collision_radius) - robot.success_radius
    assert bound <= rep.length <= 1.1 * (bound + robot.success_radius)


def test_rrt_with_the_uniform_proposer_plans_the_car():
    scenario = make_scenario(L_MAZE, (1, 1), (3, 1), name="CarL", scale=1.0)
    result = KinodynamicRRT(scenario, UniformControlProposer(), robot=SPEC, seed=0, dgb=0.5).plan(iterations=600)
    assert result.success and result.replay_identical
    robot = SPEC.build(scenario)
    rep = robot.replay(result.actions)
    assert rep.status == "goal" and np.array_equal(rep.snapshots, result.snapshots)
    assert result.params["robot"] == SPEC.identity()

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from ditree_gym.envs.dynamics import CHECK_CHUNK, AntDynamics, ant_xml_path, smooth_random_actions
from ditree_gym.envs.planning import PlanningWrapper
from ditree_gym.params import COLLISION_RADIUS, SUCCESS_RADIUS


def make(name="Shapes2", **kwargs):
    env = PlanningWrapper(gym.make(f"DiTreeAntMaze-{name}", **kwargs))
    env.reset(seed=0)
    return env


def test_restore_in_the_middle_of_a_long_rollout_is_bit_exact():
    env = make("Shapes", terminate_on_collision=False)
    actions = smooth_random_actions(np.random.default_rng(7), 1000)
    states, middle = [], None
    for t, a in enumerate(actions):
        if t == 500:
            middle = env.get_state()
        env.step(a)
        states.append(env.get_state())
    states = np.array(states)
    assert np.abs(np.diff(states[:, 1:3], axis=0)).sum() > 1.0  # the ant really moved
    env.step(np.ones(8))  # wander off, then come back
    env.set_state(middle)
    replay = []
    for a in actions[500:]:
        env.step(a)
        replay.append(env.get_state())
    assert np.array_equal(np.array(replay), states[500:])
    # A fresh environment from the same seed reproduces the whole rollout too.
    fresh = make("Shapes", terminate_on_collision=False)
    again = []
    for a in actions:
        fresh.step(a)
        again.append(fresh.get_state())
    assert np.array_equal(np.array(again), states)


def test_snapshot_layout_matches_mujoco():
    env = make("Narrow")
    for a in smooth_random_actions(np.random.default_rng(2), 20):
        env.step(a)
    snap, data, layout = env.get_state(), env.unwrapped.data, env.dynamics.layout
    assert snap.shape == (layout.size,)
    assert snap[layout.time] == data.time > 0
    assert np.array_equal(snap[layout.qpos], data.qpos) and np.array_equal(env.qpos(snap), data.qpos)
    assert np.array_equal(snap[layout.qvel], data.qvel) and np.array_equal(env.qvel(snap), data.qvel)
    assert np.array_equal(snap[layout.warmstart], data.qacc_warmstart)


def test_initial_snapshot_equals_the_reset_state():
    env = make("Shapes2")
    assert np.array_equal(env.dynamics.initial_snapshot(env.scenario.start_xy), env.get_state())
    turned = env.qpos(env.dynamics.initial_snapshot(env.scenario.start_xy, yaw=np.pi / 2))
    assert np.allclose(turned[3:7], [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])


def test_the_solver_warm_start_is_part_of_the_snapshot():
    env = make("Narrow")
    actions = smooth_random_actions(np.random.default_rng(1), 300)
    for a in actions[:100]:
        env.step(a)
    snap = env.get_state()
    layout = env.dynamics.layout
    assert np.any(snap[layout.warmstart] != 0)
    cold = snap.copy()
    cold[layout.warmstart] = 0.0
    warm_run = env.propagate(snap, actions[100:], stop_at_goal=False)
    cold_run = env.propagate(cold, actions[100:], stop_at_goal=False)
    # Dropping the warm start changes the dynamics (in the low bits), which is why it is kept.
    assert not np.array_equal(warm_run.qpos, cold_run.qpos)


@pytest.mark.parametrize("name", ["Narrow", "Shapes2", "RandHugeMedium"])
def test_wall_free_propagation_equals_the_full_maze_model(name):
    env = make(name)
    start = env.get_state()
    actions = smooth_random_actions(np.random.default_rng(3), 400, amplitude=0.8)
    fast = env.propagate(start, actions)
    assert fast.status in ("running", "collision", "flip") and len(fast) > 50
    stepped = []
    for a in fast.actions:
        env.step(a)
        stepped.append(env.get_state())
    n = fast.event_step if not fast.valid else len(fast)
    assert np.array_equal(np.array(stepped)[:n], fast.snapshots[:n])


def test_collision_radius_exceeds_the_ants_reach():
    """The premise of wall-free propagation: no ant geom reaches the disk's edge (plus contact margin)."""
    model = mujoco.MjModel.from_xml_path(ant_xml_path())
    data = mujoco.MjData(model)
    torso = model.body("torso").id
    lo, hi = model.jnt_range[1:, 0], model.jnt_range[1:, 1]
    rng = np.random.default_rng(0)
    reach = 0.0
    for _ in range(3000):
        data.qpos[:] = 0.0
        data.qpos[3] = 1.0
        data.qpos[7:] = rng.uniform(lo - 0.05, hi + 0.05)  # a little past the soft joint limits
        mujoco.mj_kinematics(model, data)
        for g in range(model.ngeom):
            if model.geom_bodyid[g] == 0:
                continue
            size, margin = model.geom_size[g], model.geom_margin[g]
            if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE:
                axis = data.geom_xmat[g].reshape(3, 3)[:, 2]
                ends = data.geom_xpos[g] + np.outer([-size[1], size[1]], axis)
            else:
                ends = data.geom_xpos[g][None]
            reach = max(reach, float(np.linalg.norm(ends - data.xpos[torso], axis=1).max() + size[0] + margin))
    assert 1.0 < reach < COLLISION_RADIUS


def test_propagation_stops_at_a_wall():
    env = make("Narrow")
    start = env.get_state()
    snap = start.copy()
    layout = env.dynamics.layout
    snap[layout.qpos.start + 1] += 1.0  # 1.0 unit below the wall above: inside the disk
    result = env.propagate(snap, np.zeros((20, 8)))
    assert result.status == "collision" and result.event_step == 0 and len(result.valid_snapshots) == 0
    assert len(result) == 1 and result.simulated == CHECK_CHUNK  # validity is checked per chunk: its cost
    # Sliding the ant towards that wall stops exactly at the first colliding state.
    result = env.propagate(start, np.zeros((30, 8)))
    assert result.status == "running" and len(result) == 30 and result.simulated == 30
    moving = start.copy()
    moving[layout.qvel.start + 1] = 3.0  # 3 units/s towards the wall 2 units away
    result = env.propagate(moving, np.zeros((40, 8)))
    assert result.status == "collision"
    k = result.event_step
    assert not env.validity.maze.disk_collides(result.xy[:k], COLLISION_RADIUS).any()
    assert 0 < k < 40


def test_propagation_stops_at_the_goal_and_detects_flips():
    env = make("Narrow")
    snap = env.get_state()
    layout = env.dynamics.layout
    near_goal = snap.copy()
    near_goal[layout.qpos.start : layout.qpos.start + 2] = env.goal_xy - [SUCCESS_RADIUS - 0.05, 0.0]
    result = env.propagate(near_goal, np.zeros((50, 8)))
    assert result.status == "goal" and result.event_step == len(result) - 1
    flipped = snap.copy()
    flipped[layout.qpos.start + 3 : layout.qpos.start + 7] = [0.0, 1.0, 0.0, 0.0]
    result = env.propagate(flipped, np.zeros((5, 8)))
    assert result.status == "flip" and result.event_step == 0
    free = env.propagate(near_goal, np.zeros((50, 8)), stop_at_goal=False)
    assert free.status == "running" and len(free) == 50


def test_batch_equals_one_by_one():
    env = make("Boxes")
    rng = np.random.default_rng(5)
    start = env.get_state()
    actions = np.stack([smooth_random_actions(rng, 64) for _ in range(4)])
    batch = env.propagate_batch(np.stack([start] * 4), actions)
    for b, a in zip(batch, actions):
        single = env.propagate(start, a)
        assert np.array_equal(b.snapshots, single.snapshots) and b.status == single.status


def test_propagation_leaves_the_environment_state_alone():
    env = make("Boxes")
    before = env.get_state()
    env.propagate(before, np.full((10, 8), 0.5))
    assert np.array_equal(env.get_state(), before)


def test_bad_propagation_inputs():
    env = make("Narrow")
    s = env.get_state()
    with pytest.raises(ValueError, match="snapshot"):
        env.propagate(s[:-1], np.zeros((3, 8)))
    with pytest.raises(ValueError, match="NaN"):
        env.propagate(np.full_like(s, np.nan), np.zeros((3, 8)))
    with pytest.raises(ValueError, match=r"shape \(T, 8\)"):
        env.propagate(s, np.zeros((3, 7)))
    with pytest.raises(ValueError, match="NaN"):
        env.propagate(s, np.full((3, 8), np.inf))
    with pytest.raises(ValueError, match="same B"):
        env.propagate_batch(np.stack([s, s]), np.zeros((3, 4, 8)))
    with pytest.raises(ValueError, match="snapshot"):
        env.set_state(s[:10])
    with pytest.raises(ValueError, match="frame_skip"):
        AntDynamics(frame_skip=0)
    with pytest.raises(TypeError, match="DiTreeAntMazeEnv"):
        PlanningWrapper(gym.make("Pendulum-v1"))


def test_local_map_bounds_and_length():
    env = make("Narrow")
    s = env.get_state()
    m = env.local_map_of(s)
    assert m.shape == (20, 20) and 0 < m.mean() < 1
    assert np.array_equal(m, env.local_map(env.qpos(s)[:2], 0.0))  # the ant starts facing +x
    lo, hi = env.bounds
    assert np.all(lo < env.scenario.start_xy) and np.all(env.scenario.start_xy < hi)
    assert env.path_length(np.array([[0, 0], [3, 4], [3, 5]])) == pytest.approx(6.0)
    assert env.geodesic_lower_bound >= env.scenario.straight_line_distance


def test_replay_in_a_fresh_environment():
    from ditree_gym.envs.planning import replay

    env = make("Narrow")
    start = env.get_state()
    result = env.propagate(start, smooth_random_actions(np.random.default_rng(4), 200))
    again = replay("Narrow", result.actions)
    # The fresh full-model environment visits exactly the propagated states and ends the same way.
    assert np.array_equal(again.snapshots[0], start) and np.array_equal(again.snapshots[1:], result.snapshots)
    assert again.status == ("running" if result.status == "running" else result.status)
    assert again.length == pytest.approx(env.path_length(np.vstack([env.qpos(start)[:2], result.xy])))
    with pytest.raises(ValueError, match=r"\(T, 8\)"):
        replay("Narrow", np.zeros((3, 4)))

"""Open-floor goal-reaching environment for training the Ant locomotion expert.

The expert is trained on exactly the Ant that the project's AntMaze environments simulate:
gymnasium's ``ant.xml`` (AntMaze adds only static wall boxes, which never touch a valid state, so
on open floor the dynamics are identical), ``FRAME_SKIP`` MuJoCo steps per action (dt = 0.05 s,
20 Hz), gear 150 and actions in [-1, 1]^8. Each action sets ``data.ctrl[:] = a`` and steps MuJoCo
``FRAME_SKIP`` times, which is what gymnasium's ``MujocoEnv.do_simulation`` does.

Units: lengths are AntMaze units (MuJoCo metres), times are simulated seconds. "World frame" is the
MuJoCo world frame (z up); "heading frame" is the world frame rotated about z by the torso yaw, so
its +x axis is the ant's heading projected onto the floor.

All tuning constants of the expert live in the block below, each with the reason for its value.
"""

from __future__ import annotations


import gymnasium as gym
import mujoco
import numpy as np

from ditree_gym.envs.dynamics import ant_xml_path
from ditree_gym.envs.validity import torso_up_z, torso_yaw
from ditree_gym.params import FLIP_UP_Z, FRAME_SKIP

# --------------------------------------------------------------------------------------------
# Tuning constants (the only place these numbers are written).
# --------------------------------------------------------------------------------------------

#: Goals farther than this from the torso are shown to the policy at this distance, in their true
#: direction. Beyond ~2 units (about 2 s of walking) the exact distance does not change what the
#: ant should do (walk towards it), and saturating makes any goal -- the 1-4 unit training goals,
#: the 1-8 unit evaluation goals, a BFS waypoint a maze cell away -- look like one seen in training.
GOAL_OBS_RADIUS: float = 2.0

#: Training goals are drawn this far from the torso (uniform in distance, uniform direction): far
#: enough that the ant must walk, near enough that many goals fit in one episode.
GOAL_MIN_DIST: float = 1.0
GOAL_MAX_DIST: float = 4.0

#: A training goal counts as reached within this distance of the torso centre; it is the radius of
#: the evaluation, so the policy learns to arrive, not only to head the right way.
GOAL_REACH_RADIUS: float = 0.5

#: A goal not reached after this many steps (10 s) is replaced, like OGBench's periodic resampling,
#: so a stuck or overshooting episode keeps producing fresh goals. A 4-unit goal behind the ant
#: needs ~5 s at ~1 unit/s including the turn, so 10 s is slack, not a cut-off for normal walking.
GOAL_TIMEOUT_STEPS: int = 200

#: Training episode length (50 s simulated): many goals per episode while keeping episodes short
#: enough that PPO sees fresh starts (and their joint noise) often.
EPISODE_STEPS: int = 1000

#: Reward for progress: decrease in goal distance per second (units/s), so the per-step scale is the
#: walking speed (~1), like gymnasium Ant's forward-velocity reward.
PROGRESS_WEIGHT: float = 1.0

#: One-off bonus when a goal is reached: makes arriving (rather than circling close by) worth
#: something, while staying small against the progress reward (20 per unit walked, since progress
#: is counted per second at 20 steps per second).
GOAL_BONUS: float = 5.0

#: Per-step bonus for not having flipped. Without it the negative control cost would make an
#: early flip (ending the episode) attractive; 0.5 keeps it below the walking reward (~1/step) so
#: standing still is never the best policy.
ALIVE_BONUS: float = 0.5

#: One-off penalty when the ant flips (the episode then terminates): flips are collisions for
#: DiTree, so the expert must avoid them even at the cost of speed. Phase 1 of training (from
#: scratch) uses 20: large against one step's reward, small enough not to make early exploration
#: timid.
FLIP_PENALTY: float = 20.0

#: Phase 2 (fine-tuning the phase-1 policy) raises the flip penalty to 200, about the discounted
#: value of 100 steps of walking: phase 1 ended at ~1.5 units/s but flipped in ~2% of open-floor
#: runs, always mid-stride at full speed, and the demonstrations must not contain flips.
FINETUNE_FLIP_PENALTY: float = 200.0

#: Progress reward is capped at this goal-directed speed (units/s). None (phase 1) leaves it
#: uncapped. Phase 2 caps it at 1.3: faster gaits earn nothing more, so the policy may trade the
#: risky top speed (where the flips happened) for stability, while staying above the ~1.2 units/s
#: the maze navigator plans with. Observed: the cap alone barely slowed the gait (reach speed on
#: 5-8 unit goals stayed ~1.7 units/s); the flip rate fell from ~1.5% to ~0.3-0.5% of 1-8 unit
#: runs, mostly through the larger flip penalty.
FINETUNE_SPEED_CAP: float = 1.3

#: Control cost weight on sum(a^2): smaller than gymnasium Ant's 0.5 (whose policies run with far
#: larger forward reward), large enough to discourage bang-bang gaits that jolt the torso.
CTRL_COST_WEIGHT: float = 0.1

#: Reset noise: joint angles and torso height get U(-s, s), velocities N(0, s^2) -- gymnasium
#: Ant's reset_noise_scale, so training starts look like AntMaze resets. The yaw is uniform so the
#: policy sees every absolute torso orientation (the quaternion is part of its observation).
RESET_NOISE: float = 0.1

# --------------------------------------------------------------------------------------------

#: Layout of the 29-D expert observation (see :func:`expert_observation`).
OBS_LAYOUT: list[tuple[str, int, int]] = [
    ("torso_z", 0, 1),
    ("torso_quat_wxyz", 1, 5),
    ("joint_angles", 5, 13),
    ("qvel", 13, 27),
    ("goal_heading_frame_squashed", 27, 29),
]
OBS_DIM: int = 29
ACT_DIM: int = 8


def is_flipped(qpos: np.ndarray) -> np.ndarray:
    """True where the torso up axis points below ``FLIP_UP_Z``; qpos (..., >=7) -> bool (...)."""
    return torso_up_z(np.asarray(qpos)[..., 3:7]) < FLIP_UP_Z


def expert_observation(qpos: np.ndarray, qvel: np.ndarray, goal_xy: np.ndarray, portable: bool = False) -> np.ndarray:
    """Observation of the expert policy (pure function, batched or not).

    Args:
        qpos: (15,) or (N, 15) Ant qpos, world frame: torso x, y, z (units), torso quaternion
            (w, x, y, z), 8 joint angles (rad) in actuator-independent qpos order.
        qvel: (14,) or (N, 14) Ant qvel: torso linear velocity (units/s, world frame), torso
            angular velocity (rad/s, body frame, MuJoCo's free-joint convention), 8 joint
            velocities (rad/s).
        goal_xy: (2,) or (N, 2) goal position (units, world frame). A (2,) goal is broadcast over
            a batch.
        portable: the heading's cosine and sine from the quaternion without trigonometry
            (:func:`ditree_gym.numerics.heading`): the same bits on every machine.

    Returns:
        (29,) or (N, 29) float32: ``qpos[2:15]`` (13) and ``qvel`` (14) -- exactly the 27-D
        ``observation`` of gymnasium-robotics AntMaze without contact forces -- then the goal
        relative to the torso, rotated into the heading frame (x ahead, y left), scaled as
        ``rel * min(1, GOAL_OBS_RADIUS / |rel|)`` so goals beyond ``GOAL_OBS_RADIUS`` units appear
        at that distance in their true direction.
    """
    qpos = np.asarray(qpos, dtype=np.float64)
    qvel = np.asarray(qvel, dtype=np.float64)
    goal_xy = np.asarray(goal_xy, dtype=np.float64)
    single = qpos.ndim == 1
    if qpos.shape[-1] != 15 or qvel.shape[-1] != 14 or goal_xy.shape[-1] != 2:
        raise ValueError(
            f"expected qpos (...,15), qvel (...,14), goal_xy (...,2); got {qpos.shape}, {qvel.shape}, {goal_xy.shape}"
        )
    qpos2, qvel2 = np.atleast_2d(qpos), np.atleast_2d(qvel)
    goal2 = np.broadcast_to(np.atleast_2d(goal_xy), (qpos2.shape[0], 2))
    rel = goal2 - qpos2[:, :2]
    if portable:
        from ditree_gym.numerics import heading

        c, s = heading(qpos2[:, 3:7])
    else:
        yaw = torso_yaw(qpos2[:, 3:7])
        c, s = np.cos(yaw), np.sin(yaw)
    # World -> heading frame is a rotation by -yaw.
    rel_h = np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]], axis=-1)
    dist = np.linalg.norm(rel_h, axis=-1, keepdims=True)
    scale = np.minimum(1.0, GOAL_OBS_RADIUS / np.maximum(dist, 1e-9))
    obs = np.concatenate([qpos2[:, 2:15], qvel2, rel_h * scale], axis=-1).astype(np.float32)
    return obs[0] if single else obs


def load_ant_model() -> mujoco.MjModel:
    """A fresh copy of gymnasium's Ant model (:func:`~ditree_gym.envs.dynamics.ant_xml_path`), unchanged."""
    return mujoco.MjModel.from_xml_path(ant_xml_path())


def step_ant(model: mujoco.MjModel, data: mujoco.MjData, action: np.ndarray) -> None:
    """One control step: ``data.ctrl[:] = clip(action, -1, 1)`` then ``FRAME_SKIP`` MuJoCo steps.

    Args:
        action: (8,) actuator commands (dimensionless, scaled by gear 150 in the model).
    """
    data.ctrl[:] = np.clip(action, -1.0, 1.0)
    mujoco.mj_step(model, data, nstep=FRAME_SKIP)


def reset_ant(model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator, yaw: float | None = None) -> None:
    """Fresh start at the origin: model ``qpos0`` with ``RESET_NOISE`` on joints, height and velocity.

    Args:
        yaw: torso yaw in radians (world frame); uniform random when None.
    """
    mujoco.mj_resetData(model, data)
    qpos = model.qpos0.copy()
    if yaw is None:
        yaw = rng.uniform(-np.pi, np.pi)
    qpos[3:7] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
    qpos[2] += rng.uniform(-RESET_NOISE, RESET_NOISE)
    qpos[7:] += rng.uniform(-RESET_NOISE, RESET_NOISE, size=model.nq - 7)
    data.qpos[:] = qpos
    data.qvel[:] = RESET_NOISE * rng.standard_normal(model.nv)
    mujoco.mj_forward(model, data)


def sample_goal(rng: np.random.Generator, center_xy: np.ndarray, dmin: float, dmax: float) -> np.ndarray:
    """(2,) goal (units, world frame) uniform in distance [dmin, dmax] and direction around ``center_xy`` (2,)."""
    r = rng.uniform(dmin, dmax)
    a = rng.uniform(-np.pi, np.pi)
    return np.asarray(center_xy, dtype=np.float64) + r * np.array([np.cos(a), np.sin(a)])


class AntGoalEnv(gym.Env):
    """Open-floor Ant with random goals ``GOAL_MIN_DIST``-``GOAL_MAX_DIST`` units away.

    Observation: (29,) float32, :func:`expert_observation`. Action: (8,) in [-1, 1].
    Reward per step: ``PROGRESS_WEIGHT`` * (decrease in goal distance) / dt (capped at
    ``speed_cap`` units/s unless None) + ``ALIVE_BONUS``
    - ``CTRL_COST_WEIGHT`` * |a|^2, + ``GOAL_BONUS`` when the goal is reached (a new goal is then
    drawn; also after ``GOAL_TIMEOUT_STEPS``), - ``flip_penalty`` (default ``FLIP_PENALTY``) and
    termination on a flip.
    Truncated after ``EPISODE_STEPS`` steps.
    """

    metadata = {"render_modes": []}

    def __init__(self, episode_steps: int = EPISODE_STEPS, flip_penalty: float = FLIP_PENALTY,
                 speed_cap: float | None = None):
        self.model = load_ant_model()
        self.data = mujoco.MjData(self.model)
        self.dt = self.model.opt.timestep * FRAME_SKIP
        self.episode_steps = episode_steps
        self.flip_penalty = float(flip_penalty)
        self.speed_cap = None if speed_cap is None else float(speed_cap)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (ACT_DIM,), np.float32)
        self.goal = np.zeros(2)
        self._t = 0
        self._goal_t = 0

    def _obs(self) -> np.ndarray:
        return expert_observation(self.data.qpos, self.data.qvel, self.goal)

    def _dist(self) -> float:
        return float(np.linalg.norm(self.goal - self.data.qpos[:2]))

    def _new_goal(self) -> None:
        self.goal = sample_goal(self.np_random, self.data.qpos[:2], GOAL_MIN_DIST, GOAL_MAX_DIST)
        self._goal_t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        reset_ant(self.model, self.data, self.np_random)
        self._t = 0
        self._new_goal()
        return self._obs(), {"goal": self.goal.copy()}

    def step(self, action):
        action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        d_prev = self._dist()
        step_ant(self.model, self.data, action)
        self._t += 1
        self._goal_t += 1
        d = self._dist()
        speed = (d_prev - d) / self.dt  # goal-directed speed, units/s
        if self.speed_cap is not None:
            speed = min(speed, self.speed_cap)
        reward = PROGRESS_WEIGHT * speed + ALIVE_BONUS - CTRL_COST_WEIGHT * float(action @ action)
        info = {"goal": self.goal.copy(), "dist": d, "reached": False}
        flipped = bool(is_flipped(self.data.qpos))
        if flipped:
            reward -= self.flip_penalty + ALIVE_BONUS
        elif d < GOAL_REACH_RADIUS:
            reward += GOAL_BONUS
            info["reached"] = True
            self._new_goal()
        elif self._goal_t >= GOAL_TIMEOUT_STEPS:
            self._new_goal()
        info["flipped"] = flipped
        truncated = self._t >= self.episode_steps
        return self._obs(), float(reward), flipped, truncated, info

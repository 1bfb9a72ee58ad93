"""What the flow-matching model sees: the conditioning features, computed one way for training and planning.

Every quantity is expressed in the *heading frame* of the newest state (x forward, y left, origin
at the torso), so the model never sees absolute position or heading: a chunk that walks around a
corner in one maze means the same in any other maze and orientation.

Per history state (``STATE_FEATURES`` = 29 numbers):

- torso height z (units);
- torso orientation with the newest state's yaw removed, a unit quaternion (w, x, y, z);
- the 8 joint angles (rad);
- torso linear velocity rotated into the heading frame (units/s, 3);
- torso angular velocity (rad/s, 3; MuJoCo gives a free joint's angular velocity in the body frame already);
- the 8 joint rates (rad/s);
- torso xy displacement from the newest state, heading frame (units, 2; zero for the newest).

Then the previous action (8) and the target: its direction in the heading frame (unit vector, 2)
and its distance squashed by ``tanh(d / TARGET_SCALE)`` (1). The local occupancy map is a
separate input (see :func:`local_maps`).
"""

from __future__ import annotations

import numpy as np

from ditree_gym import numerics as nx
from ditree_gym.envs.maze import MazeMap
from ditree_gym.envs.validity import torso_yaw
from ditree_gym.sampler.params import ACTION_HORIZON, CHUNK, EULER_STEPS, HISTORY, TARGET_SCALE

STATE_FEATURES = 29
ACTION_DIM = 8
TARGET_FEATURES = 3


def condition_size(history: int) -> int:
    """Length of :func:`condition_features`' rows for ``history`` states."""
    return history * STATE_FEATURES + ACTION_DIM + TARGET_FEATURES


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ], axis=-1)


def _rotate(v: np.ndarray, cos: np.ndarray, sin: np.ndarray) -> np.ndarray:
    """Rotate xy vectors ``v`` (..., 2) by ``-yaw`` (world -> heading frame); cos/sin broadcast to v[..., 0]."""
    return np.stack([cos * v[..., 0] + sin * v[..., 1], -sin * v[..., 0] + cos * v[..., 1]], axis=-1)


def condition_features(qpos: np.ndarray, qvel: np.ndarray, prev_action: np.ndarray, target_xy: np.ndarray,
                       portable: bool = False) -> np.ndarray:
    """Conditioning vector of each query.

    ``qpos``: (B, H, 15) and ``qvel``: (B, H, 14), the last H states, oldest first (world frame);
    ``prev_action``: (B, 8) the action that led to the newest state; ``target_xy``: (B, 2) maze
    units, world. Returns (B, :func:`condition_size`\\(H)) float32, heading frame of the newest state.
    ``portable``: the heading's cosine and sine (and their half angles) from the quaternion, and the
    squashing tanh, without libm or numpy's vectorised transcendental functions
    (:mod:`ditree_gym.numerics`): the same bits on every machine, equal to the default to a few ulp.
    """
    qpos = np.asarray(qpos, dtype=np.float64)
    qvel = np.asarray(qvel, dtype=np.float64)
    if qpos.ndim != 3 or qpos.shape[2] != 15 or qvel.shape != qpos.shape[:2] + (14,):
        raise ValueError(f"qpos must be (B, H, 15) and qvel (B, H, 14), got {qpos.shape} and {qvel.shape}")
    b, h = qpos.shape[:2]
    prev_action = np.asarray(prev_action, dtype=np.float64)
    target_xy = np.asarray(target_xy, dtype=np.float64)
    if prev_action.shape != (b, ACTION_DIM) or target_xy.shape != (b, 2):
        raise ValueError(f"prev_action must be ({b}, 8) and target_xy ({b}, 2), got {prev_action.shape} and {target_xy.shape}")
    now = qpos[:, -1]
    if portable:
        cos, sin = nx.heading(now[:, 3:7])
        cos_half, sin_half = nx.half_angle(cos, sin)
    else:
        yaw = torso_yaw(now[:, 3:7])
        cos, sin = np.cos(yaw), np.sin(yaw)
        cos_half, sin_half = np.cos(yaw / 2), np.sin(yaw / 2)
    # Removing the newest yaw: left-multiply by the inverse yaw rotation about world z.
    unyaw = np.stack([cos_half, np.zeros(b), np.zeros(b), -sin_half], axis=-1)
    quat = _quat_mul(np.broadcast_to(unyaw[:, None], (b, h, 4)), qpos[:, :, 3:7])
    quat *= np.where(quat[..., :1] < 0, -1.0, 1.0)  # q and -q are one rotation: keep w >= 0
    c, s = cos[:, None], sin[:, None]
    parts = [
        qpos[:, :, 2:3],
        quat,
        qpos[:, :, 7:15],
        _rotate(qvel[:, :, 0:2], c, s),
        qvel[:, :, 2:3],
        qvel[:, :, 3:6],
        qvel[:, :, 6:14],
        _rotate(qpos[:, :, 0:2] - now[:, None, 0:2], c, s),
    ]
    states = np.concatenate(parts, axis=-1).reshape(b, h * STATE_FEATURES)
    rel = _rotate(target_xy - now[:, 0:2], cos, sin)
    dist = np.sqrt(rel[:, :1] * rel[:, :1] + rel[:, 1:2] * rel[:, 1:2])
    direction = np.divide(rel, dist, out=np.zeros_like(rel), where=dist > 1e-9)
    squash = nx.tanh(dist / TARGET_SCALE) if portable else np.tanh(dist / TARGET_SCALE)
    target = np.concatenate([direction, squash], axis=1)
    return np.concatenate([states, prev_action, target], axis=1).astype(np.float32)


def local_maps(maze: MazeMap, qpos: np.ndarray) -> np.ndarray:
    """Heading-frame occupancy grids of states ``qpos`` (N, 15) in ``maze`` -> (N, 20, 20) float32."""
    qpos = np.asarray(qpos, dtype=np.float64).reshape(-1, 15)
    return maze.local_map(qpos[:, :2], torso_yaw(qpos[:, 3:7]))


class AntConditioning:
    """The Ant's side of :class:`~ditree_gym.sampler.sampler.FlowSampler` and
    :class:`~ditree_gym.sampler.proposer.FlowProposer` (the car's is
    :class:`~ditree_gym.sampler.car.CarConditioning`): its features (:func:`condition_features`), warm
    start (the artifact's fitted :class:`~ditree_gym.sampler.steering.LinearSteering`) and output
    bounds (torques in [-1, 1]). A checkpoint without a ``robot`` entry is the Ant's."""

    robot = "ant"
    history = HISTORY
    action_dim = ACTION_DIM
    chunk = CHUNK
    action_horizon = ACTION_HORIZON
    euler_steps = EULER_STEPS
    cond_dim = condition_size(HISTORY)
    action_low = -1.0
    action_high = 1.0

    def features(self, query, portable: bool = False) -> np.ndarray:
        return condition_features(query.qpos, query.qvel, query.prev_action, query.target_xy, portable=portable)

    def warm_start(self, sampler, query, rng, horizon: int, portable: bool = False) -> np.ndarray:
        return sampler.steering.warm_start(query.qpos[:, -1], query.qvel[:, -1], query.target_xy, rng,
                                           horizon=horizon, portable=portable)

    def has_warm_start(self, sampler) -> bool:
        return sampler.steering is not None


"""State validity and the goal region: when is an Ant state a collision, and when has it arrived.

DiTree's collision model, kept as named parameters: the ant is a disk of ``collision_radius``
against the walls, and a flip (torso z-axis pointing below the horizon) counts as a collision.
The goal is reached when the torso centre is within ``success_radius`` of the goal point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ditree_gym.envs.maze import MazeMap
from ditree_gym.params import COLLISION_RADIUS, FLIP_UP_Z, SUCCESS_RADIUS

#: Codes of :meth:`StateValidity.classify`, also the ``status`` of a propagation.
VALID, COLLISION, FLIP = 0, 1, 2


def torso_up_z(quat) -> np.ndarray:
    """z-component of the torso's up axis. ``quat``: (..., 4) MuJoCo (w, x, y, z) -> (...,), 1 = upright, -1 = upside down."""
    q = np.asarray(quat, dtype=float)
    return 1.0 - 2.0 * (q[..., 1] ** 2 + q[..., 2] ** 2)


def torso_yaw(quat) -> np.ndarray:
    """Heading of the torso about world z, radians. ``quat``: (..., 4) MuJoCo (w, x, y, z) -> (...,)."""
    q = np.asarray(quat, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@dataclass(frozen=True)
class StateValidity:
    """Collision, flip and goal tests for one maze and one goal.

    Arguments: ``maze``; ``goal_xy`` (2,), maze units, world; ``collision_radius`` (units, the
    ant's disk); ``success_radius`` (units); ``flip_up_z`` (the torso-up z below which the ant has
    flipped).
    """

    maze: MazeMap
    goal_xy: np.ndarray
    collision_radius: float = COLLISION_RADIUS
    success_radius: float = SUCCESS_RADIUS
    flip_up_z: float = FLIP_UP_Z

    def __post_init__(self):
        goal = np.asarray(self.goal_xy, dtype=float).reshape(2)
        object.__setattr__(self, "goal_xy", goal)
        for label in ("collision_radius", "success_radius"):
            value = getattr(self, label)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{label} must be a positive number of maze units, got {value!r}")
        if not -1.0 <= self.flip_up_z <= 1.0:
            raise ValueError(f"flip_up_z is a cosine and must lie in [-1, 1], got {self.flip_up_z!r}")

    def classify(self, qpos7) -> np.ndarray:
        """VALID / COLLISION / FLIP per state. ``qpos7``: (..., >=7) torso xyz + quaternion -> (...,) int.

        A flip is reported as FLIP even when the disk also touches a wall.
        """
        q = np.asarray(qpos7, dtype=float)
        codes = np.where(self.maze.disk_collides(q[..., :2], self.collision_radius), COLLISION, VALID)
        return np.where(torso_up_z(q[..., 3:7]) < self.flip_up_z, FLIP, codes)

    def at_goal(self, xy) -> np.ndarray:
        """Whether each point is within ``success_radius`` of the goal. ``xy``: (..., 2), maze units, world -> (...,) bool."""
        return np.linalg.norm(np.asarray(xy, dtype=float) - self.goal_xy, axis=-1) <= self.success_radius

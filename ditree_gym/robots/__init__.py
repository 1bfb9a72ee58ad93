"""Robots: the systems the planners plan for, as values (see :mod:`ditree_gym.robots.base`).

- ``base``: :class:`RobotSpec` (which robot: a frozen, picklable value), :class:`Robot` (one robot in
  one scenario: state, dynamics, validity, conditioning, tracker, identity), :class:`EdgeBatch`, the
  registry (:func:`robot_spec`, :func:`register_robot`, :func:`as_robot`);
- ``ant``: the MuJoCo Ant (:class:`AntSpec`, the default), with its expert as route tracker;
- ``car``: DiTree's car, a dynamic bicycle model in numpy (:class:`CarSpec`), with a pure-pursuit tracker;
- ``tracking``: the :class:`Tracker` protocol, the pure-pursuit attempt loop and the route geometry
  trackers share.
"""

from ditree_gym.robots.base import (DEFAULT_ROBOT, EdgeBatch, Robot, RobotSpec, as_robot, register_robot, robot_names,
                                    robot_spec)
from ditree_gym.robots.tracking import PurePursuitTracker, RouteFollower, Tracker, carrot_off_walls
from ditree_gym.robots import ant  # noqa: E402,F401,I001  (registers the Ant, the default robot, before any lookup)
from ditree_gym.robots import car  # noqa: E402,F401,I001  (registers the car)

__all__ = ["DEFAULT_ROBOT", "EdgeBatch", "PurePursuitTracker", "Robot", "RobotSpec", "RouteFollower", "Tracker",
           "as_robot", "carrot_off_walls", "register_robot", "robot_names", "robot_spec"]

"""A second robot for the test suite: a point mass with a double integrator, in numpy.

It proves the robot seam (``ditree_gym/robots/base.py``): the planners, agents, H-Graph and the
shortcut plan it with the same classes as the Ant, and know nothing of it. Everything is plain
float64 addition, multiplication and clipping (correctly rounded in IEEE arithmetic, so a seed
gives the same trajectory on every machine), and the planner never sees its internals.

State (4,): x, y (maze units, world), vx, vy (units/s). Action (2,): acceleration command in
[-1, 1]^2, times ``accel`` units/s^2, held for ``dt`` s; speed capped at ``vmax`` per axis.
Explicit Euler: v' = clip(v + a accel dt, -vmax, vmax), p' = p + v' dt. Collision: a disk of
``radius`` overlapping a wall, checked after every step. Success: within ``success_radius`` of
the goal. Its tracker is a PD pure-pursuit controller on a carrot along the route.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ditree_gym.envs.dynamics import Propagation, StateLayout, first_event
from ditree_gym.envs.planning import Replay
from ditree_gym.envs.validity import COLLISION, VALID
from ditree_gym.metrics import path_length
from ditree_gym.planners.proposer import UniformControlProposer, register_proposer
from ditree_gym.robots import EdgeBatch, Robot, RobotSpec, register_robot
from ditree_gym.robots.tracking import PurePursuitTracker
from ditree_gym.sampler.query import ProposalQuery

LAYOUT = StateLayout(size=4, time=None, qpos=slice(0, 2), qvel=slice(2, 4), warmstart=slice(0, 0))


@dataclass(frozen=True)
class PointSpec(RobotSpec):
    """A point mass: ``accel`` (units/s^2 at full command), ``vmax`` (units/s per axis), ``dt`` (s per
    action), ``radius`` (units, its disk against the walls), ``success_radius`` (units)."""

    name = "point"
    edge_steps = 10
    action_dim = 2
    lead_resolution = 0.5
    lead_lookahead = 6.0
    accel: float = 4.0
    vmax: float = 3.0
    dt: float = 0.1
    radius: float = 0.6
    success_radius: float = 1.5

    def build(self, scenario) -> "PointRobot":
        return PointRobot(self, scenario)

    @property
    def layout(self) -> StateLayout:
        return LAYOUT


def step(states: np.ndarray, actions: np.ndarray, spec: PointSpec) -> np.ndarray:
    """One Euler step of states (..., 4) under actions (..., 2) in [-1, 1]."""
    v = np.clip(states[..., 2:] + actions * (spec.accel * spec.dt), -spec.vmax, spec.vmax)
    return np.concatenate([states[..., :2] + v * spec.dt, v], axis=-1)


class PointRobot(Robot):
    layout = LAYOUT
    action_dim = 2
    action_low = -np.ones(2)
    action_high = np.ones(2)

    def __init__(self, spec: PointSpec, scenario):
        self.spec, self.scenario = spec, scenario
        self.control_dt = spec.dt
        self.collision_radius = spec.radius
        self.success_radius = spec.success_radius

    def start_state(self) -> np.ndarray:
        return np.array([*self.scenario.start_xy, 0.0, 0.0], dtype=np.float64)

    def codes(self, states: np.ndarray) -> np.ndarray:
        """VALID / COLLISION of states (..., 4)."""
        return np.where(self.maze.disk_collides(states[..., :2], self.spec.radius), COLLISION, VALID)

    def rollout(self, state: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """(T, 4) the state after each action."""
        out = np.empty((len(actions), 4))
        s = state
        for t, a in enumerate(actions):
            s = out[t] = step(s, a, self.spec)
        return out

    def propagate(self, state, actions, stop_at_goal: bool = True) -> Propagation:
        s0, acts = self.check_state(state), self.check_actions(actions)
        states = self.rollout(s0, acts)
        goal = self.at_goal(states[:, :2]) if stop_at_goal else None
        t, status = first_event(self.codes(states), goal)
        if t >= 0:
            return Propagation(states[: t + 1], acts[: t + 1], status, t, LAYOUT)
        return Propagation(states, acts, "running", -1, LAYOUT)

    def edges(self, n: int, threads: int = 1) -> "PointEdges":
        return PointEdges(self, n)

    def replay(self, actions) -> Replay:
        """A fresh run from the start (this robot has no gym environment: its own dynamics are the truth)."""
        acts = self.check_actions(actions)
        start = self.start_state()
        states = self.rollout(start, acts)
        t, status = first_event(self.codes(states), self.at_goal(states[:, :2]))
        n = len(acts) if t < 0 else t + 1
        snaps = np.vstack([start[None], states[:n]])
        return Replay(snaps, acts[:n], status, path_length(snaps[:, :2]), LAYOUT)

    def features(self, states: np.ndarray) -> np.ndarray:
        return np.asarray(states, dtype=np.float64).reshape(-1, 4)

    def query(self, history, prev_action, target_xy) -> ProposalQuery:
        newest = history[:, -1]
        return ProposalQuery(qpos=np.ascontiguousarray(history[..., :2]), qvel=np.ascontiguousarray(history[..., 2:]),
                             prev_action=prev_action, target_xy=target_xy,
                             local_map=self.maze.local_map(newest[:, :2]), action_dim=2)

    def tracker(self, wall_margins: tuple = (None, 0.4)) -> "PointTracker":
        return PointTracker(wall_margins=wall_margins)


class PointEdges(EdgeBatch):
    def __init__(self, robot: PointRobot, n: int):
        self.robot = robot
        self.state = np.zeros((n, 4))

    def load(self, slot: int, state) -> None:
        self.state[slot] = state

    def step(self, slots, actions, out) -> np.ndarray:
        codes = np.full(actions.shape[:2], VALID)
        for j, i in enumerate(slots):
            n = len(out[j])
            out[j][:] = self.robot.rollout(self.state[i], actions[j, :n])
            self.state[i] = out[j][-1]
            codes[j, :n] = self.robot.codes(out[j])
        return codes


class PointTracker(PurePursuitTracker):
    """PD pure pursuit: accelerate toward a carrot ``lookahead`` units ahead on the route, damped."""

    def __init__(self, lookahead: float = 1.0, kp: float = 1.5, kd: float = 1.2, wall_margins: tuple = (None,)):
        super().__init__(lookahead, wall_margins)
        self.kp, self.kd = kp, kd

    def control(self, state, carrot, robot: PointRobot, rng) -> np.ndarray:
        return np.clip((self.kp * (carrot - state[:2]) - self.kd * state[2:]) / robot.spec.accel, -1.0, 1.0)


def point_uniform(rs: float) -> UniformControlProposer:
    """The classical control sampler sized to the point's edges: one 10-action chunk per edge, two holds."""
    del rs
    return UniformControlProposer(chunk=PointSpec.edge_steps, hold_steps=5)


#: An L-shaped corridor, 4-unit cells: right along the top, down, left along the bottom.
L_MAZE = [[1, 1, 1, 1, 1, 1], [1, 0, 0, 0, 0, 1], [1, 1, 1, 1, 0, 1], [1, 0, 0, 0, 0, 1], [1, 1, 1, 1, 1, 1]]

register_robot(PointSpec.name, PointSpec)
register_proposer("point-uniform", point_uniform)

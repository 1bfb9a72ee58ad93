"""The planning wrapper: what a planner uses instead of the gym step loop.

    env = PlanningWrapper(gym.make("DiTreeAntMaze-Shapes2"))
    root = env.reset(seed=0)[0] and env.get_state()
    result = env.propagate(env.get_state(), actions)         # actions: (T, 8)
    env.local_map(result.xy[-1], yaw)                         # (20, 20) occupancy

Snapshots move freely between the gym environment (full maze model, walls rendered) and the
propagation model (walls left out, exact for valid states: see :mod:`ditree_gym.envs.dynamics`).
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from ditree_gym.envs.ant_maze import DiTreeAntMazeEnv
from ditree_gym.envs.dynamics import (CHECK_CHUNK, AntDynamics, Propagation, StateLayout, check_finite, first_event,
                                      run_actions, snapshot_xy, step_codes)
from ditree_gym.envs.scenarios import Scenario, get_scenario
from ditree_gym.envs.validity import StateValidity, torso_yaw
from ditree_gym.metrics import path_length
from ditree_gym.params import LOCAL_MAP_RESOLUTION, LOCAL_MAP_SIZE


class PlanningWrapper(gym.Wrapper):
    """Wraps a :class:`~ditree_gym.envs.ant_maze.DiTreeAntMazeEnv` (any gym wrappers around it are fine).

    Adds exact state save/restore (:meth:`get_state`, :meth:`set_state`), fast propagation of
    action sequences through the true dynamics with collision, flip and goal detection
    (:meth:`propagate`, :meth:`propagate_batch`), local occupancy maps, the sampling bounds and
    the geodesic lower bound of the scenario. ``step``/``reset`` pass through unchanged.
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        base = env.unwrapped
        if not isinstance(base, DiTreeAntMazeEnv):
            raise TypeError(f"PlanningWrapper needs a DiTreeAntMazeEnv inside, got {type(base).__name__}")
        self.base: DiTreeAntMazeEnv = base
        self.dynamics = AntDynamics()
        if self.dynamics.layout != base.layout:
            raise RuntimeError(f"propagation model state layout {self.dynamics.layout} differs from the maze model's {base.layout}")

    # ----- problem facts -----------------------------------------------------------------------
    @property
    def scenario(self) -> Scenario:
        return self.base.scenario

    @property
    def validity(self) -> StateValidity:
        """Collision/flip/goal tests for the current episode's goal."""
        return self.base.validity

    @property
    def goal_xy(self) -> np.ndarray:
        """(2,) current goal, maze units, world."""
        return self.base.goal.copy()

    @property
    def bounds(self) -> np.ndarray:
        """``[[xmin, ymin], [xmax, ymax]]`` of the free space, maze units, world: where steering targets are sampled."""
        return self.scenario.maze.bounds

    @property
    def geodesic_lower_bound(self) -> float:
        """Shortest possible centre path among walls inflated by the collision radius, maze units."""
        return self.scenario.geodesic_lower_bound(self.validity.collision_radius)

    # ----- state save/restore ------------------------------------------------------------------
    def get_state(self) -> np.ndarray:
        """Snapshot of the environment's current state, (S,) float64: qpos, qvel, act, time, warm-start, ..."""
        return self.base.get_snapshot()

    def set_state(self, snapshot) -> None:
        """Restore a snapshot; stepping afterwards reproduces the original continuation bit for bit."""
        self.base.set_snapshot(snapshot)

    def qpos(self, snapshot) -> np.ndarray:
        """(15,) or (N, 15) qpos of snapshots (S,) or (N, S)."""
        return np.asarray(snapshot)[..., self.dynamics.layout.qpos]

    def qvel(self, snapshot) -> np.ndarray:
        """(14,) or (N, 14) qvel of snapshots (S,) or (N, S)."""
        return np.asarray(snapshot)[..., self.dynamics.layout.qvel]

    # ----- propagation -------------------------------------------------------------------------
    def propagate(self, snapshot, actions, stop_at_goal: bool = True) -> Propagation:
        """Run ``actions`` (T, 8) from ``snapshot`` (S,) through the true dynamics; see :class:`Propagation`.

        Does not touch the environment's own state.
        """
        return self.dynamics.propagate(snapshot, actions, self.validity, stop_at_goal)

    def propagate_batch(self, snapshots, actions, stop_at_goal: bool = True) -> list[Propagation]:
        """Batched :meth:`propagate`: ``snapshots`` (B, S), ``actions`` (B, T, 8)."""
        return self.dynamics.propagate_batch(snapshots, actions, self.validity, stop_at_goal)

    # ----- perception and metrics --------------------------------------------------------------
    def local_map(self, xy, yaw=None, size: int = LOCAL_MAP_SIZE, resolution: float = LOCAL_MAP_RESOLUTION) -> np.ndarray:
        """Occupancy around ``xy`` (2,) or (N, 2); see :meth:`~ditree_gym.envs.maze.MazeMap.local_map`."""
        return self.scenario.maze.local_map(xy, yaw, size, resolution)

    def local_map_of(self, snapshot, heading_frame: bool = True) -> np.ndarray:
        """Local map at a snapshot's torso, in its heading frame (or the world's)."""
        q = self.qpos(snapshot)
        return self.local_map(q[..., :2], torso_yaw(q[..., 3:7]) if heading_frame else None)

    @staticmethod
    def path_length(xy) -> float:
        """Sum of xy distances between consecutive states. ``xy``: (T, 2), maze units."""
        return path_length(xy)


@dataclass
class Replay:
    """An action sequence executed from a scenario's start in a fresh environment.

    ``snapshots``: (n + 1, S) states, the start included; ``actions``: (n, 8) the actions executed
    (the replay stops when the episode terminates); ``status``: ``"goal"``, ``"collision"``,
    ``"flip"`` or ``"running"`` (all actions executed, goal not reached); ``length``: xy path length
    of the executed states, maze units; ``layout``: where xy sits in a state (None: the Ant's).
    """

    snapshots: np.ndarray
    actions: np.ndarray
    status: str
    length: float
    layout: StateLayout | None = None

    @property
    def success(self) -> bool:
        return self.status == "goal"

    @property
    def xy(self) -> np.ndarray:
        """(n + 1, 2) position (the Ant's torso centre) of the executed states, maze units, world."""
        return snapshot_xy(self.snapshots) if self.layout is None else self.layout.xy(self.snapshots)


def replay(scenario: "Scenario | str", actions, seed: int = 0) -> Replay:
    """Execute ``actions`` (T, 8) in a fresh gym environment of ``scenario`` (full maze model, walls
    physical) from its exact start. This is the check every reported success passes.

    The environment is reset as a user's would be, then stepped with the project's one step loop
    (:func:`~ditree_gym.envs.dynamics.run_actions`, which the env's ``step`` runs too) in chunks
    of :data:`~ditree_gym.envs.dynamics.CHECK_CHUNK` actions, judged as ``step`` judges: the
    episode ends at the first step that collides or flips, or that ends in the goal region (a
    collision winning a tie, as ``step``'s ``info["success"]`` requires no collision). The same
    physics as a loop of ``env.step``, without building an observation per step
    (``tests/test_speed_equivalence.py`` compares the two).
    """
    acts = np.asarray(actions, dtype=np.float64)
    if acts.ndim != 2 or acts.shape[1] != 8:
        raise ValueError(f"actions must have shape (T, 8), got {acts.shape}")
    check_finite("actions", acts)
    env = DiTreeAntMazeEnv(get_scenario(scenario))
    try:
        env.reset(seed=seed)
        model, data, fs, validity = env.model, env.data, env.ant_env.frame_skip, env.validity
        snapshots = np.empty((len(acts) + 1, env.layout.size))
        snapshots[0] = env.get_snapshot()
        torso = np.empty((CHECK_CHUNK * fs, 7))
        status, n = "running", len(acts)
        for start in range(0, len(acts), CHECK_CHUNK):
            stop = min(start + CHECK_CHUNK, len(acts))
            run_actions(model, data, acts[start:stop], fs, snapshots[start + 1 : stop + 1], torso)
            codes = step_codes(validity, torso[: (stop - start) * fs], fs)
            t, event = first_event(codes, validity.at_goal(snapshot_xy(snapshots[start + 1 : stop + 1])))
            if t >= 0:  # the env here terminates on a collision (its default), as on the goal
                status, n = event, start + t + 1
                break
        snapshots = snapshots[: n + 1]
        return Replay(snapshots, acts[:n], status, path_length(snapshot_xy(snapshots)))
    finally:
        env.close()


def replay_by_steps(scenario: "Scenario | str", actions, seed: int = 0) -> Replay:
    """:func:`replay` as a loop of ``env.step`` (the reference the fast replay is tested against)."""
    acts = np.asarray(actions, dtype=np.float64)
    env = DiTreeAntMazeEnv(get_scenario(scenario))
    try:
        env.reset(seed=seed)
        states, status = [env.get_snapshot()], "running"
        for a in acts:
            _, _, terminated, _, info = env.step(a)
            states.append(env.get_snapshot())
            if terminated:
                status = "goal" if info["success"] else ("flip" if info["flip"] else "collision")
                break
        snapshots = np.array(states)
        return Replay(snapshots, acts[: len(states) - 1], status, path_length(snapshot_xy(snapshots)))
    finally:
        env.close()

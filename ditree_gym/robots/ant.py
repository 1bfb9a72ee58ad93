"""The MuJoCo Ant as a robot: the paper's system, and the default of every planner and agent.

Everything that is the Ant's own is reached from here: its dynamics and snapshots
(:mod:`ditree_gym.envs.dynamics`: MuJoCo's integration state, a wall-free propagation model), its
validity (:mod:`ditree_gym.envs.validity`: the collision disk and the flip test), the replay in the
gym environment (:func:`ditree_gym.envs.planning.replay`), the sampler's conditioning (qpos and
qvel history, the local map in the torso's heading frame), its constants (``ditree_gym/params.py``)
and the shipped goal-reaching expert as its route tracker (:class:`ExpertTracker`).

``AntSpec()`` (revision 1) is what every committed result planned: a run records nothing new for
it (:meth:`AntRobot.record`), so their identities are unchanged.
"""

from __future__ import annotations

import functools
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import mujoco
import numpy as np

from ditree_gym import numerics as nx
from ditree_gym.envs.dynamics import (ACTION_DIM, SNAPSHOT_SPEC, AntDynamics, Propagation, StateLayout, ant_layout,
                                      run_actions, step_codes)
from ditree_gym.envs.planning import Replay, replay
from ditree_gym.envs.scenarios import Scenario
from ditree_gym.envs.validity import VALID, StateValidity
from ditree_gym.params import (CONTROL_DT, EDGE_STEPS, ENV_REVISION, GUIDED_ACTION_HORIZON, LEAD_LOOKAHEAD, LEAD_RESOLUTION, STALL_DISTANCE,
                               STALL_NOISE, STALL_STEPS, TRACK_LOOKAHEAD, TRACK_WALL_MARGINS)
from ditree_gym.robots.base import EdgeBatch, Robot, RobotSpec, register_robot
from ditree_gym.robots.tracking import PurePursuitTracker, carrot_off_walls
from ditree_gym.sampler.query import ProposalQuery


@dataclass(frozen=True)
class AntSpec(RobotSpec):
    """The standard Gymnasium MuJoCo Ant of the AntMaze environments (``gym.make("DiTreeAntMaze-<Scenario>")``).

    8 hinge torques in [-1, 1] held for ``FRAME_SKIP`` MuJoCo steps (0.05 s); maze cells of 4
    units; the collision disk, success radius and flip test of ``ditree_gym/params.py``.
    """

    name = "ant"
    edge_steps = EDGE_STEPS
    sampler = "flow"
    guided_action_horizon = GUIDED_ACTION_HORIZON
    action_dim = ACTION_DIM
    lead_resolution = LEAD_RESOLUTION
    lead_lookahead = LEAD_LOOKAHEAD

    def __post_init__(self):
        if self.revision != 1:
            raise ValueError(f"the Ant has revision 1 only, got revision={self.revision!r}")

    def build(self, scenario: Scenario) -> "AntRobot":
        return AntRobot(self, scenario)

    @property
    def layout(self) -> StateLayout:
        return ant_layout()


class AntRobot(Robot):
    """The Ant in one scenario (see the module docstring and :class:`~ditree_gym.robots.base.Robot`).

    ``dynamics``: its :class:`~ditree_gym.envs.dynamics.AntDynamics` (one ``MjData``: not thread-safe);
    ``validity``: its :class:`~ditree_gym.envs.validity.StateValidity` for the scenario's goal.
    """

    action_dim = ACTION_DIM
    action_low = -np.ones(ACTION_DIM)
    action_high = np.ones(ACTION_DIM)
    control_dt = CONTROL_DT

    def __init__(self, spec: AntSpec, scenario: Scenario):
        self.spec, self.scenario = spec, scenario
        self.dynamics = AntDynamics()
        self.validity = StateValidity(scenario.maze, scenario.goal_xy)
        self.layout = self.dynamics.layout
        self.collision_radius = float(self.validity.collision_radius)
        self.success_radius = float(self.validity.success_radius)

    def start_state(self) -> np.ndarray:
        """(S,) the AntMaze reset snapshot at the start cell, heading +x (what the env's ``reset`` gives)."""
        return self.dynamics.initial_snapshot(self.scenario.start_xy)

    def at_goal(self, xy) -> np.ndarray:
        return self.validity.at_goal(xy)

    def check_state(self, state) -> np.ndarray:
        return self.dynamics.check_snapshot(state)

    def check_actions(self, actions) -> np.ndarray:
        return self.dynamics.check_actions(actions)

    def propagate(self, state, actions, stop_at_goal: bool = True) -> Propagation:
        return self.dynamics.propagate(state, actions, self.validity, stop_at_goal)

    def edges(self, n: int, threads: int = 1) -> "AntEdges":
        return AntEdges(self, n, threads)

    def replay(self, actions) -> Replay:
        return replay(self.scenario, actions)

    def features(self, states: np.ndarray) -> np.ndarray:
        """(n, 29): qpos (15) then qvel (14) of each state."""
        s = np.asarray(states)
        return np.concatenate([s[..., self.layout.qpos], s[..., self.layout.qvel]], axis=-1)

    def query(self, history: np.ndarray, prev_action: np.ndarray, target_xy: np.ndarray) -> ProposalQuery:
        nq = self.layout.qpos.stop - self.layout.qpos.start
        qpos = np.ascontiguousarray(history[..., :nq])
        newest = qpos[:, -1]
        return ProposalQuery(qpos=qpos, qvel=np.ascontiguousarray(history[..., nq:]), prev_action=prev_action,
                             target_xy=target_xy,
                             local_map=self.maze.local_map(newest[:, :2], heading=nx.heading(newest[:, 3:7])))

    def tracker(self, wall_margins: tuple = TRACK_WALL_MARGINS) -> "ExpertTracker":
        return ExpertTracker(wall_margins=wall_margins)

    def record(self) -> dict:
        # Revision 1 records no ``robot`` key: every result made before robots were values is its run.
        return {"env_revision": ENV_REVISION, "mujoco": mujoco.__version__}


class AntEdges(EdgeBatch):
    """Ant edges in flight: each slot owns an ``MjData`` stepped in place with the project's one step
    loop (:func:`~ditree_gym.envs.dynamics.run_actions`); the sub-step torso poses of every slot are
    judged in one vectorised validity call. ``threads`` > 1 steps the slots side by side (MuJoCo
    releases the GIL and each slot writes only its own arrays): the same results, less elapsed time.
    """

    def __init__(self, robot: AntRobot, n: int, threads: int = 1):
        dyn = robot.dynamics
        self.model, self.fs, self.validity = dyn.model, dyn.frame_skip, robot.validity
        self.datas = [mujoco.MjData(self.model) for _ in range(n)]
        self.threads = threads if n > 1 else 1
        self.pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None
        self._sub = np.empty((n, 0, 7))

    def load(self, slot: int, state: np.ndarray) -> None:
        mujoco.mj_setState(self.model, self.datas[slot], state, SNAPSHOT_SPEC)

    def step(self, slots: np.ndarray, actions: np.ndarray, out: list[np.ndarray]) -> np.ndarray:
        k, h = len(slots), actions.shape[1]
        fs, model, datas = self.fs, self.model, self.datas
        if self._sub.shape[1] != h * fs:
            self._sub = np.empty((len(datas), h * fs, 7))
        sub = self._sub
        counts = [len(o) for o in out]

        def physics(js):
            for j in js:
                n, sj = counts[j], sub[j]
                run_actions(model, datas[slots[j]], actions[j, :n], fs, out[j], sj)
                if n < h:  # pad with the last pose; masked below
                    sj[n * fs :] = sj[n * fs - 1]

        if self.pool is None or k < 2:
            physics(range(k))
        else:  # slots interleaved over the threads
            list(self.pool.map(physics, [range(t, k, self.threads) for t in range(self.threads)]))
        codes = step_codes(self.validity, sub[:k].reshape(k * h * fs, 7), fs).reshape(k, h)
        if min(counts, default=h) < h:  # only an edge's last actions come short: most calls skip the mask
            codes[np.arange(h)[None, :] >= np.array(counts)[:, None]] = VALID
        return codes

    def __exit__(self, *exc) -> None:
        if self.pool is not None:
            self.pool.shutdown()


@functools.lru_cache(maxsize=1)
def shipped_expert():
    """The shipped expert in portable numerics (post-processing revision 3): a fused or shortcut
    trajectory is then the same on every machine, as a portable plan is (docs/reproduction.md)."""
    from ditree_gym.expert.policy import ExpertPolicy

    return ExpertPolicy.load(numerics="portable")


class ExpertTracker(PurePursuitTracker):
    """The Ant's route tracker: the goal-reaching expert steered to a carrot ``lookahead`` units
    ahead on the route (:class:`~ditree_gym.robots.tracking.PurePursuitTracker`, whose ``wall_margins``
    are the attempts; the default, route first and then held off the walls, is explained by
    ``TRACK_WALL_MARGINS`` in ``ditree_gym/params.py``).

    ``policy``: anything with ``act(qpos (15,), qvel (14,), target_xy (2,)) -> action (8,)``
    (default: the shipped :class:`~ditree_gym.expert.ExpertPolicy`, loaded on first use). The
    expert is deterministic; when it stalls (moved less than ``stall_distance`` in ``stall_steps``
    steps) Gaussian action noise of ``stall_noise`` is added for ``stall_steps`` steps.
    """

    def __init__(self, policy=None, lookahead: float = TRACK_LOOKAHEAD, stall_steps: int = STALL_STEPS,
                 stall_distance: float = STALL_DISTANCE, stall_noise: float = STALL_NOISE,
                 wall_margins: tuple = TRACK_WALL_MARGINS):
        super().__init__(lookahead, wall_margins)
        self._policy = policy
        self.stall_steps, self.stall_distance, self.stall_noise = int(stall_steps), float(stall_distance), float(stall_noise)

    @property
    def policy(self):
        if self._policy is None:
            self._policy = shipped_expert()
        return self._policy

    def warm_up(self) -> None:
        """Load the expert now (a one-off cost callers keep out of their timings)."""
        self.policy  # noqa: B018

    @staticmethod
    def off_walls(carrot: np.ndarray, robot, margin: float | None) -> np.ndarray:
        """:func:`~ditree_gym.robots.tracking.carrot_off_walls` in ``robot``'s maze and collision radius
        (anything with ``maze`` and ``collision_radius``: a robot or a StateValidity)."""
        return carrot_off_walls(carrot, robot.maze, robot.collision_radius, margin)

    def start_attempt(self) -> None:
        self._recent: deque = deque(maxlen=self.stall_steps + 1)
        self._kick = 0

    def control(self, state: np.ndarray, carrot: np.ndarray, robot: AntRobot, rng: np.random.Generator) -> np.ndarray:
        layout = robot.layout
        action = np.asarray(self.policy.act(state[layout.qpos], state[layout.qvel], carrot), dtype=np.float64)
        recent = self._recent
        recent.append(np.array(layout.xy(state)))
        if self._kick > 0:
            self._kick -= 1
        elif len(recent) > self.stall_steps and np.linalg.norm(recent[-1] - recent[0]) < self.stall_distance:
            self._kick = self.stall_steps
        if self._kick > 0 and self.stall_noise > 0:
            action = np.clip(action + rng.normal(0.0, self.stall_noise, size=action.shape), -1.0, 1.0)
        return action


register_robot(AntSpec.name, AntSpec)

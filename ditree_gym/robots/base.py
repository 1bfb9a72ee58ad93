"""What a planner, a proposer, H-Graph and the shortcut know of the system they plan for: a robot.

A :class:`RobotSpec` is a value (frozen, picklable: a name, a revision, parameters) that says which
robot; :meth:`RobotSpec.build` makes the live :class:`Robot` of one scenario, which carries every
fact and operation the layers above need (OMPL's state space, propagator, validity checker and goal
in one object):

* **state**: a state is one float64 vector of ``layout.size`` numbers; :meth:`Robot.start_state`,
  :meth:`Robot.xy` (the workspace projection the lead, the metrics and H-Graph use);
* **dynamics**: :meth:`Robot.propagate` (a :class:`~ditree_gym.envs.dynamics.Propagation`, stopped
  at the first collision, flip or goal), :meth:`Robot.edges` (edges advanced side by side in place,
  the planners' inner loop) and :meth:`Robot.replay` (the check every reported success passes:
  the actions from the start in a fresh environment);
* **validity and goal**: :meth:`Robot.at_goal`, ``collision_radius`` / ``success_radius`` (maze
  units) and the codes ``VALID`` / ``COLLISION`` / ``FLIP`` of :mod:`ditree_gym.envs.validity`;
* **conditioning**: :meth:`Robot.features` (what a node keeps of each state for the proposer's
  history) and :meth:`Robot.query` (the :class:`~ditree_gym.sampler.query.ProposalQuery` of a batch);
* **tracking**: :meth:`Robot.tracker`, the closed-loop controller behind H-Graph's bridges and the
  shortcut (a :class:`~ditree_gym.robots.tracking.Tracker`);
* **identity and defaults**: :meth:`Robot.record` (what a run's ``params`` records of the robot:
  nothing new for the Ant revision 1, so every committed result keeps its identity), the spec's
  ``edge_steps`` and its shipped sampler.

Robots are found by name (:func:`robot_spec`, :func:`register_robot`): the Ant
(:mod:`ditree_gym.robots.ant`) is the default; a saved run names its robot in ``params["robot"]``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import ClassVar

import numpy as np

from ditree_gym.envs.dynamics import Propagation, StateLayout, check_finite
from ditree_gym.envs.planning import Replay
from ditree_gym.envs.scenarios import Scenario, get_scenario
from ditree_gym.sampler.query import ProposalQuery


@dataclass(frozen=True)
class RobotSpec(ABC):
    """Which robot: a frozen, picklable value; subclasses add their parameters as fields.

    ``name`` and ``revision`` (what a seed means for this robot: a revision changes trajectories)
    with the fields are its :meth:`identity`. ``edge_steps``: the planners' default steps per edge;
    ``sampler``: the name of its shipped flow sampler (None: it has none), in the package's
    ``assets/<sampler_folder>``; ``action_dim``: A, its
    controls per step; ``lead_resolution`` / ``lead_lookahead`` (units): the guided planner's lead
    grid spacing and look-ahead in this robot's workspace; ``guided_action_horizon``: the actions
    of each chunk a guided agent executes per sampler call, where measured for this robot (the Ant:
    ``planners.params.GUIDED_ACTION_HORIZON``), else None (the sampler's own: the car's 8, DiTree's);
    :attr:`layout`: its state layout.
    """

    name: ClassVar[str]
    revision: int = 1
    edge_steps: ClassVar[int] = 64
    sampler: ClassVar[str | None] = None
    sampler_folder: ClassVar[str] = "sampler"
    #: Actions of each chunk the guided agents execute per sampler call (None: the sampler's own).
    guided_action_horizon: ClassVar[int | None] = None
    action_dim: ClassVar[int]
    lead_resolution: ClassVar[float]
    lead_lookahead: ClassVar[float]

    @abstractmethod
    def build(self, scenario: Scenario) -> "Robot":
        """The live robot of ``scenario``."""

    @property
    @abstractmethod
    def layout(self) -> StateLayout:
        """Where position and velocity sit in this robot's state vector (the same in every scenario):
        what a saved result's states are read with."""

    def identity(self) -> dict:
        """``{"name": ..., "revision": ..., <parameters>}``: what a run records of its robot."""
        return {"name": self.name, **asdict(self)}


class EdgeBatch(ABC):
    """``n`` edges in flight, each a robot state advanced in place (the planners' inner loop).

    :meth:`load` puts a state into a slot; :meth:`step` advances several slots by a few actions
    each and judges every step. A context manager: leaving it frees what it holds (threads).
    """

    @abstractmethod
    def load(self, slot: int, state: np.ndarray) -> None:
        """Slot ``slot`` starts from ``state`` (S,)."""

    @abstractmethod
    def step(self, slots: np.ndarray, actions: np.ndarray, out: list[np.ndarray]) -> np.ndarray:
        """Advance ``slots`` (k,): slot ``slots[j]`` executes ``actions[j, :len(out[j])]`` (``actions``:
        (k, h, A), in the action bounds) and writes the state after each action into ``out[j]``
        ((n_j, S), n_j <= h). Returns (k, h) validity codes of each step (``VALID`` beyond n_j)."""

    def __enter__(self) -> "EdgeBatch":
        return self

    def __exit__(self, *exc) -> None:
        return None


class Robot(ABC):
    """One robot in one scenario (see the module docstring). Built by :meth:`RobotSpec.build`.

    Attributes: ``spec``; ``scenario``; ``layout`` (where position and velocity sit in a state);
    ``action_dim``; ``action_low`` / ``action_high`` ((A,) bounds the planners clip to);
    ``control_dt`` (simulated seconds per action); ``collision_radius`` (maze units: the disk the
    free space is inflated by, for the lead, the geodesic bound and a tracker's carrot);
    ``success_radius`` (units); :attr:`maze` (the scenario's map).
    """

    spec: RobotSpec
    scenario: Scenario
    layout: StateLayout
    action_dim: int
    action_low: np.ndarray
    action_high: np.ndarray
    control_dt: float
    collision_radius: float
    success_radius: float

    @property
    def maze(self):
        """The scenario's :class:`~ditree_gym.envs.maze.MazeMap`."""
        return self.scenario.maze

    # ----- state -------------------------------------------------------------------------------
    @abstractmethod
    def start_state(self) -> np.ndarray:
        """(S,) the scenario's start state, as a fresh environment resets to it."""

    def xy(self, states) -> np.ndarray:
        """Workspace position of states (..., S) -> (..., 2), maze units, world."""
        return self.layout.xy(states)

    def at_goal(self, xy) -> np.ndarray:
        """Whether each point (..., 2), maze units, world, is in the goal region -> (...,) bool."""
        d = np.asarray(xy, dtype=float) - np.asarray(self.scenario.goal_xy, dtype=float)
        return np.linalg.norm(d, axis=-1) <= self.success_radius

    def check_state(self, state) -> np.ndarray:
        s = np.asarray(state, dtype=np.float64)
        if s.shape != (self.layout.size,):
            raise ValueError(f"a {self.spec.name} state is a ({self.layout.size},) float vector, got shape {s.shape}")
        check_finite(f"a {self.spec.name} state", s)
        return s

    def check_actions(self, actions) -> np.ndarray:
        a = np.asarray(actions, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != self.action_dim:
            raise ValueError(f"actions must have shape (T, {self.action_dim}), got {a.shape}")
        check_finite("actions", a)
        return a

    def clip(self, actions: np.ndarray) -> np.ndarray:
        """``actions`` (..., A) clipped to the action bounds."""
        return np.clip(actions, self.action_low, self.action_high)

    # ----- dynamics ----------------------------------------------------------------------------
    @abstractmethod
    def propagate(self, state, actions, stop_at_goal: bool = True) -> Propagation:
        """Execute ``actions`` (T, A) from ``state`` (S,); stop at the first collision or flip and,
        with ``stop_at_goal``, in the goal region."""

    @abstractmethod
    def edges(self, n: int, threads: int = 1) -> EdgeBatch:
        """An :class:`EdgeBatch` of ``n`` slots (``threads``: step them side by side, same results)."""

    @abstractmethod
    def replay(self, actions) -> Replay:
        """``actions`` (T, A) from the start in a fresh environment: the check every success passes."""

    # ----- the proposer's conditioning ---------------------------------------------------------
    @abstractmethod
    def features(self, states: np.ndarray) -> np.ndarray:
        """(n, F): what a node keeps of each of its last states for the proposer's history."""

    @abstractmethod
    def query(self, history: np.ndarray, prev_action: np.ndarray, target_xy: np.ndarray) -> ProposalQuery:
        """The proposer's query for a batch: ``history`` (B, H, F) of :meth:`features`, oldest
        first; ``prev_action`` (B, A); ``target_xy`` (B, 2), maze units, world."""

    def proposal_query(self, history: np.ndarray, prev_action: np.ndarray, target_xy: np.ndarray) -> ProposalQuery:
        """What the planners send a proposer: :meth:`query` with this robot's action bounds
        (``action_low`` / ``action_high``) attached, so that a proposer spans the robot's own
        controls (the uniform proposer draws over them) rather than the Ant's [-1, 1]."""
        query = self.query(history, prev_action, target_xy)
        query.action_low, query.action_high = self.action_low, self.action_high
        return query

    # ----- tracking, identity ------------------------------------------------------------------
    @abstractmethod
    def tracker(self):
        """The default :class:`~ditree_gym.robots.tracking.Tracker` of this robot (bridges, shortcut)."""

    def record(self) -> dict:
        """What a run's ``params`` records of the robot (part of its identity): the spec's
        :meth:`~RobotSpec.identity` under ``robot``, and its simulator's version where it has one."""
        return {"robot": self.spec.identity()}


# ----- the registry -----------------------------------------------------------------------------

_SPECS: dict[str, Callable[..., RobotSpec]] = {}
DEFAULT_ROBOT = "ant"


def register_robot(name: str, spec: Callable[..., RobotSpec]) -> None:
    """Make robot ``name`` known: ``spec(**parameters)`` builds its :class:`RobotSpec` (usually the class)."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"a robot name must be a non-empty string, got {name!r}")
    _SPECS[name] = spec


def robot_names() -> list[str]:
    return sorted(_SPECS)


def robot_spec(robot: "RobotSpec | str | dict | None" = None) -> RobotSpec:
    """A :class:`RobotSpec` from a spec, a registered name, a saved run's ``params["robot"]`` (its
    :meth:`~RobotSpec.identity`) or None (the Ant, revision 1: what a run without the key planned)."""
    if isinstance(robot, RobotSpec):
        return robot
    if robot is None:
        return _SPECS[DEFAULT_ROBOT]()
    if isinstance(robot, str):
        robot = {"name": robot}
    if not isinstance(robot, dict) or not isinstance(robot.get("name"), str):
        raise TypeError(f"a robot is a RobotSpec, a name ({', '.join(robot_names())}) or its identity dict, got {robot!r}")
    params = dict(robot)
    name = params.pop("name")
    if name not in _SPECS:
        raise KeyError(f"unknown robot {name!r}; known: {', '.join(robot_names())} (register_robot adds one)")
    try:
        return _SPECS[name](**params)
    except TypeError as err:
        raise ValueError(f"robot {name!r}: bad parameters {sorted(params)} ({err})") from None


def as_robot(problem, robot: "Robot | RobotSpec | str | dict | None" = None) -> Robot:
    """The live :class:`Robot` of ``problem``: a Robot (returned as it is; ``robot`` must then be
    None or its own spec), or a scenario or scenario name, planned with ``robot``: a live Robot of
    that scenario (returned as it is), a spec, a name, a saved run's ``params["robot"]``, or None
    (the Ant)."""
    if isinstance(problem, Robot):
        if robot is not None and robot_spec(robot if not isinstance(robot, Robot) else robot.spec) != problem.spec:
            raise ValueError(f"a {problem.spec.name} robot was given with robot={robot!r}: give one or the other")
        return problem
    scenario = get_scenario(problem)
    if isinstance(robot, Robot):
        if robot.scenario.fingerprint != scenario.fingerprint:
            raise ValueError(f"a {robot.spec.name} robot of scenario {robot.scenario.name!r} was given for scenario "
                             f"{scenario.name!r}: build it for that scenario")
        return robot
    return robot_spec(robot).build(scenario)

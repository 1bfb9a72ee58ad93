"""State propagation: run Ant actions through MuJoCo's true dynamics, fast, from any snapshot.

A *snapshot* is MuJoCo's integration state (``mjSTATE_INTEGRATION``: time, qpos, qvel, act,
solver warm-start, ctrl, applied forces, ...) as one float64 vector. The warm-start is part of
it on purpose: MuJoCo's solver starts from the previous step's accelerations, and restoring
positions and velocities alone changes later states in the last bits (measured: 7e-6 after 200
steps), which would break bit-for-bit replay.

Propagation runs in a model of the Ant *without* maze walls. That is exact for every valid state:
the collision disk (``params.COLLISION_RADIUS``) exceeds the ant's reach plus MuJoCo's contact
margin, so a state whose disk is clear of the walls can have no wall contact, and the disk is
checked at every physics sub-step, i.e. at every state at which MuJoCo detects contacts. The
maze's walls then only cost time (about 2x on the largest maze); ``tests/test_planning.py``
shows identical states against the full maze model.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass

import mujoco
import numpy as np

from ditree_gym.envs.validity import COLLISION, FLIP, VALID, StateValidity
from ditree_gym.params import FRAME_SKIP

SNAPSHOT_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION
ACTION_DIM = 8

#: Env steps simulated between two vectorised validity checks. The check costs about as much for
#: 16 steps as for 1, and a collision found inside a chunk truncates the result exactly where it
#: happened (the steps after it are simulated and thrown away), so the chunk only trades waste
#: after a collision against per-check overhead.
CHECK_CHUNK = 16

#: :class:`Propagation` status of each validity code (a goal is the fourth status, ``"goal"``).
STATUS_NAMES = {VALID: "running", COLLISION: "collision", FLIP: "flip"}


def ant_xml_path() -> str:
    """Path of the standard Gymnasium MuJoCo Ant model, the robot of every AntMaze environment."""
    import gymnasium.envs.mujoco.ant_v5 as ant_v5

    return os.path.join(os.path.dirname(ant_v5.__file__), "assets", "ant.xml")


@dataclass(frozen=True)
class StateLayout:
    """Where qpos, qvel, the warm-start and time sit inside a snapshot vector of ``size`` floats."""

    size: int
    time: int
    qpos: slice
    qvel: slice
    warmstart: slice

    def xy(self, snapshots) -> np.ndarray:
        """Torso xy of snapshots (..., S) -> (..., 2), maze units, world (a view)."""
        return np.asarray(snapshots)[..., self.qpos.start : self.qpos.start + 2]

    @classmethod
    def of(cls, model: mujoco.MjModel) -> "StateLayout":
        def offset(bit) -> int:
            # Components are concatenated in the order of their bits.
            below = sum(int(b) for b in mujoco.mjtState.__members__.values()
                        if int(b) < int(bit) and int(b) & int(SNAPSHOT_SPEC) and bin(int(b)).count("1") == 1)
            return mujoco.mj_stateSize(model, below) if below else 0

        q0, v0, w0 = (offset(mujoco.mjtState.mjSTATE_QPOS), offset(mujoco.mjtState.mjSTATE_QVEL),
                      offset(mujoco.mjtState.mjSTATE_WARMSTART))
        return cls(
            size=mujoco.mj_stateSize(model, SNAPSHOT_SPEC),
            time=offset(mujoco.mjtState.mjSTATE_TIME),
            qpos=slice(q0, q0 + model.nq),
            qvel=slice(v0, v0 + model.nv),
            warmstart=slice(w0, w0 + model.nv),
        )


@dataclass
class Propagation:
    """What one action sequence did.

    ``snapshots``: (n, S) the state after each executed action (n <= number of actions given);
    ``actions``: (n, 8) the actions executed; ``status``: ``"running"`` (every action executed, no
    event), ``"goal"``, ``"collision"`` or ``"flip"``; ``event_step``: index in ``snapshots`` of the
    step where the goal was reached or the collision happened (-1 for ``"running"``). A goal
    trajectory ends at its goal step; a colliding one ends at the step whose physics sub-steps
    collided, so ``snapshots[:event_step]`` is its valid prefix. ``simulated``: env steps the
    physics ran, those after the event that a chunked validity check threw away included (None:
    as many as ``snapshots``); the cost of the call, where ``len`` is what it produced.
    """

    snapshots: np.ndarray
    actions: np.ndarray
    status: str
    event_step: int
    layout: StateLayout
    simulated: int | None = None

    @property
    def qpos(self) -> np.ndarray:
        """(n, 15): torso xyz (units), torso quaternion (w, x, y, z), 8 joint angles (rad)."""
        return self.snapshots[:, self.layout.qpos]

    @property
    def qvel(self) -> np.ndarray:
        """(n, 14): torso linear (units/s) and angular (rad/s) velocity, 8 joint rates (rad/s)."""
        return self.snapshots[:, self.layout.qvel]

    @property
    def xy(self) -> np.ndarray:
        """(n, 2) torso centre, maze units, world."""
        return self.layout.xy(self.snapshots)

    @property
    def valid(self) -> bool:
        return self.status in ("running", "goal")

    @property
    def valid_snapshots(self) -> np.ndarray:
        """The states before the first collision: all of them unless the status is a collision or flip."""
        return self.snapshots if self.valid else self.snapshots[: self.event_step]

    def __len__(self) -> int:
        return len(self.snapshots)


@functools.lru_cache(maxsize=1)
def _wall_free_model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(ant_xml_path())


@functools.lru_cache(maxsize=1)
def ant_layout() -> StateLayout:
    """The snapshot layout of the Ant (the same in every maze: walls add no state)."""
    return StateLayout.of(_wall_free_model())


def snapshot_xy(snapshots) -> np.ndarray:
    """Torso xy of snapshots (..., S) -> (..., 2), maze units, world."""
    return ant_layout().xy(snapshots)


class AntDynamics:
    """The Ant's true dynamics for propagation, in a model without maze walls (see module docstring).

    One instance owns one ``MjData``; it is not thread-safe, give each thread its own.
    """

    def __init__(self, frame_skip: int = FRAME_SKIP, model: mujoco.MjModel | None = None):
        if int(frame_skip) != frame_skip or frame_skip < 1:
            raise ValueError(f"frame_skip must be a positive integer, got {frame_skip!r}")
        self.frame_skip = int(frame_skip)
        self.model = model if model is not None else _wall_free_model()
        self.data = mujoco.MjData(self.model)
        self.layout = ant_layout() if model is None else StateLayout.of(self.model)

    # ----- snapshots ---------------------------------------------------------------------------
    def check_snapshot(self, snapshot) -> np.ndarray:
        s = np.asarray(snapshot, dtype=np.float64)
        if s.shape != (self.layout.size,):
            raise ValueError(f"a snapshot is a ({self.layout.size},) float vector (mjSTATE_INTEGRATION), got shape {s.shape}")
        check_finite("snapshot", s)
        return s

    def check_actions(self, actions) -> np.ndarray:
        a = np.asarray(actions, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != self.model.nu:
            raise ValueError(f"actions must have shape (T, {self.model.nu}), got {a.shape}")
        check_finite("actions", a)
        return a

    def initial_snapshot(self, xy, yaw: float = 0.0) -> np.ndarray:
        """The AntMaze reset state at ``xy`` (2,), world: standing at rest, joints at zero, heading ``yaw`` rad.

        With ``yaw=0`` this equals the gym environment's snapshot after ``reset`` at that start.
        """
        model, data = self.model, self.data
        mujoco.mj_resetData(model, data)
        data.qpos[:2] = np.asarray(xy, dtype=float).reshape(2)
        data.qpos[3:7] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
        mujoco.mj_forward(model, data)
        out = np.empty(self.layout.size)
        mujoco.mj_getState(model, data, out, SNAPSHOT_SPEC)
        return out

    # ----- propagation -------------------------------------------------------------------------
    def propagate(self, snapshot, actions, validity: StateValidity, stop_at_goal: bool = True) -> Propagation:
        """Execute ``actions`` (T, 8), torques in [-1, 1] (MuJoCo clamps beyond), from ``snapshot`` (S,).

        Stops at the first collision or flip (checked at every physics sub-step) and, if
        ``stop_at_goal``, at the first step whose state is within the goal radius.
        """
        s0 = self.check_snapshot(snapshot)
        acts = self.check_actions(actions)
        model, data, fs = self.model, self.data, self.frame_skip
        mujoco.mj_setState(model, data, s0, SNAPSHOT_SPEC)
        out = np.empty((len(acts), self.layout.size))
        torso = np.empty((CHECK_CHUNK * fs, 7))
        for start in range(0, len(acts), CHECK_CHUNK):
            stop = min(start + CHECK_CHUNK, len(acts))
            run_actions(model, data, acts[start:stop], fs, out[start:stop], torso)
            codes = step_codes(validity, torso[: (stop - start) * fs], fs)
            goal = validity.at_goal(self.layout.xy(out[start:stop])) if stop_at_goal else None
            t, status = first_event(codes, goal)
            if t >= 0:
                t += start
                return Propagation(out[: t + 1], acts[: t + 1], status, t, self.layout, simulated=stop)
        return Propagation(out, acts, "running", -1, self.layout, simulated=len(acts))

    def propagate_batch(self, snapshots, actions, validity: StateValidity, stop_at_goal: bool = True) -> list[Propagation]:
        """:meth:`propagate` for a batch: ``snapshots`` (B, S), ``actions`` (B, T, 8) -> B results."""
        s = np.asarray(snapshots, dtype=np.float64)
        a = np.asarray(actions, dtype=np.float64)
        if s.ndim != 2 or a.ndim != 3 or len(s) != len(a):
            raise ValueError(f"expected snapshots (B, S) and actions (B, T, 8) with the same B, got {s.shape} and {a.shape}")
        return [self.propagate(si, ai, validity, stop_at_goal) for si, ai in zip(s, a)]


def smooth_random_actions(rng: np.random.Generator, steps: int, amplitude: float = 0.6, knot_every: int = 10) -> np.ndarray:
    """(steps, 8) torques interpolated linearly between uniform random knots every ``knot_every`` steps.

    A slowly varying signal makes the ant wriggle and drift rather than flip, which gives long
    collision-free rollouts for demonstrations and tests.
    """
    knots = rng.uniform(-amplitude, amplitude, size=(steps // knot_every + 2, ACTION_DIM))
    t = np.arange(steps) / knot_every
    return np.stack([np.interp(t, np.arange(len(knots)), knots[:, j]) for j in range(ACTION_DIM)], axis=1)


def check_finite(label: str, values: np.ndarray, shown: int = 6) -> None:
    """A ValueError naming the NaN / inf entries of ``values`` (by index, at most ``shown``), if any.

    MuJoCo takes neither silently as a control: a NaN control is zeroed (with a warning in
    ``data.warning``), an infinite one clamped to full torque; a NaN state makes the next step
    reset the simulation. So they are refused where they enter, never turned into some motion."""
    finite = np.isfinite(values)
    if finite.all():
        return
    bad = np.argwhere(~finite)
    names = [f"{label}[{', '.join(map(str, idx))}] = {values[tuple(idx)]}" for idx in bad[:shown]]
    more = f" (and {len(bad) - shown} more)" if len(bad) > shown else ""
    raise ValueError(f"{label} must be finite numbers, no NaN or inf; not finite: {', '.join(names)}{more}")


# ----- the step loop: one implementation for the planner, the propagator, the env and the replay ------

def run_actions(model: mujoco.MjModel, data: mujoco.MjData, actions: np.ndarray, frame_skip: int,
                states: np.ndarray | None, torso: np.ndarray) -> None:
    """Execute ``actions`` (n, 8) in place from ``data``'s current state, ``frame_skip`` physics
    steps each: the one step loop of this project.

    ``torso`` (>= n * frame_skip, 7) receives qpos[:7] (torso xyz and quaternion) after every
    physics sub-step, what :func:`step_codes` judges; ``states`` (n, S), when given, the snapshot
    (``SNAPSHOT_SPEC``) after each action. Nothing is checked here (callers check shapes and
    finiteness once, where the actions enter): this is the inner loop of every search.
    :class:`AntDynamics.propagate <AntDynamics>`, the planner (``KinodynamicRRT``), the gym
    environment's ``step`` (through :func:`step_in_place`) and the replay of a result all run it, so
    they cannot differ in one bit.
    """
    ctrl, pose = data.ctrl, data.qpos[:7]  # views of data's own buffers, made once: the loop only copies
    step, get_state = mujoco.mj_step, mujoco.mj_getState
    row = 0
    for t in range(len(actions)):
        ctrl[:] = actions[t]
        for _ in range(frame_skip):
            step(model, data)
            torso[row] = pose
            row += 1
        if states is not None:
            get_state(model, data, states[t], SNAPSHOT_SPEC)


def step_codes(validity: StateValidity, torso: np.ndarray, frame_skip: int) -> np.ndarray:
    """VALID / COLLISION / FLIP of each env step from its sub-steps' torso poses (n * frame_skip, 7)
    -> (n,): the worst code over the step's physics sub-steps (a flip outranks a collision)."""
    return validity.classify(torso).reshape(-1, frame_skip).max(axis=1)


def first_event(codes: np.ndarray, at_goal: np.ndarray | None) -> tuple[int, str]:
    """The step at which a run of env steps ends, and why: ``(t, status)`` for the first invalid
    step (``"collision"`` / ``"flip"``) or the first step in the goal region (``"goal"``), a
    collision winning a tie (a step whose sub-steps collided is no arrival); ``(-1, "running")``
    when neither happens. ``codes`` (n,) from :func:`step_codes`; ``at_goal`` (n,) bool or None
    (goal not checked)."""
    bad = np.flatnonzero(codes != VALID)
    goal = np.flatnonzero(at_goal) if at_goal is not None else ()
    if bad.size and (not len(goal) or bad[0] <= goal[0]):
        return int(bad[0]), STATUS_NAMES[int(codes[bad[0]])]
    if len(goal):
        return int(goal[0]), "goal"
    return -1, "running"


def step_in_place(model: mujoco.MjModel, data: mujoco.MjData, action, frame_skip: int, validity: StateValidity) -> int:
    """One env step of the full model in place: VALID, COLLISION or FLIP over its physics sub-steps.

    The gym environment uses this so that it judges collisions exactly as :meth:`AntDynamics.propagate` does
    (both run :func:`run_actions` and :func:`step_codes`).
    """
    torso = np.empty((frame_skip, 7))
    run_actions(model, data, np.asarray(action, dtype=np.float64).reshape(1, -1), frame_skip, None, torso)
    return int(step_codes(validity, torso, frame_skip)[0])

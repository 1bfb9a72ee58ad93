"""DiTree's car as a robot: a 1:43 race car on a dynamic bicycle model, in plain numpy.

The system is DiTree's ``car_env.py`` re-implemented (not copied), with the choices below stated
where they are made. Units: metres, seconds, radians; world frame of the maze (x right, y up).

* **state** (6,) float64: ``x, y`` (m), ``psi`` (heading, rad, not wrapped), ``v`` (speed, m/s),
  ``D`` (throttle / brake command, dimensionless), ``delta`` (steering angle, rad);
* **action** (2,): ``u1 = dD/dt`` in [-10, 10] 1/s, ``u2 = d delta/dt`` in [-2, 2] rad/s;
* **dynamics**: one explicit Euler step of ``dt`` = 0.02 s per action (:func:`car_step`), every
  operation an IEEE elementwise one (:mod:`ditree_gym.numerics` for tanh, sin and cos), so a seed
  gives the same trajectory on every machine;
* **validity**: two discs of 0.1 m centred 0.075 m ahead of and behind the centre along the
  heading, against the maze's walls, after *every* step (DiTree checks every 4 steps: at top speed
  0.3 m between checks, more than a disc's radius, so a car could pass through a wall corner);
* **maze**: the Ant's map files with 1 m cells (the Ant's cells are 4 units): the car plans a
  scenario's maze rescaled to scale 1.0 (:func:`car_scenario`), the same start and goal cells, so
  its fingerprint differs from the Ant's scenario (a different planning problem);
* **goal**: the centre within 0.5 m of the goal cell's centre.

The car's flow sampler ships in ``ditree_gym/assets/car_sampler`` (``proposer="flow"`` on the car
loads it; trained here on the tracker's demonstrations, :mod:`ditree_gym.datasets.car` and
:mod:`ditree_gym.sampler.car`). Its route tracker (:class:`CarTracker`) is a pure-pursuit steering
law with a speed loop (:func:`pursuit_controls`): it records the demonstrations, makes H-Graph's
bridges and the shortcut, and is the sampler's warm start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ditree_gym import numerics as nx
from ditree_gym.envs.dynamics import Propagation, StateLayout, first_event
from ditree_gym.envs.maze import MazeMap
from ditree_gym.envs.planning import Replay
from ditree_gym.envs.scenarios import Scenario, load_scenarios
from ditree_gym.envs.validity import COLLISION, VALID, StateValidity
from ditree_gym.metrics import path_length
from ditree_gym.params import LEAD_LOOKAHEAD, LEAD_RESOLUTION, MAZE_SCALE
from ditree_gym.robots.base import EdgeBatch, Robot, RobotSpec, register_robot
from ditree_gym.robots.tracking import PurePursuitTracker
from ditree_gym.sampler.query import ProposalQuery

#: Metres per maze cell for the car (DiTree's car mazes: the Ant's map files with 1 m cells).
CAR_SCALE: float = 1.0

#: Ant units per car metre: the Ant's lengths (``ditree_gym/params.py``, 4 units per cell) are
#: converted to the car's maze by dividing by this.
ANT_UNITS_PER_CAR_METRE: float = MAZE_SCALE / CAR_SCALE

#: The car's local map (what its sampler sees around a state): DiTree's 20 x 20 cells of 0.2 m.
CAR_MAP_SIZE: int = 20
CAR_MAP_RESOLUTION: float = 0.2

#: Start heading of each benchmark scenario, degrees (DiTree's car scenarios). A scenario not in
#: this table (a custom maze), or one that carries a benchmark name but not its map and cells, starts
#: heading +x (0 degrees).
START_HEADING_DEG: dict[str, float] = {
    "RaceTrack": 270.0,
    "Boxes": 45.0,
    "Shapes": 315.0,
    "RandLarge3": 180.0,
    "RandXLarge3": 180.0,
    "RandHugeEasy": 180.0,
    "RandHugeMedium": 90.0,
}

#: The car's state layout: ``qpos`` = x, y, psi; ``qvel`` = v; D and delta (the actuator states, at
#: 4:6) are in neither (StateLayout has no field for them). No ``time`` entry and an empty
#: ``warmstart``: the six numbers are the whole integration state, so restoring them reproduces the
#: continuation bit for bit (there is no solver warm start, unlike MuJoCo's).
CAR_LAYOUT = StateLayout(size=6, time=None, qpos=slice(0, 3), qvel=slice(3, 4), warmstart=slice(0, 0))


@dataclass(frozen=True)
class CarSpec(RobotSpec):
    """DiTree's car (see the module docstring). Every field is DiTree's value, kept for comparability.

    Model constants: ``m`` (kg), ``C1`` (dimensionless: the share of the steering angle in the
    velocity's direction), ``C2`` (1/m: yaw rate per speed and steering angle), ``Cm1`` (N, drive
    force at full throttle and rest), ``Cm2`` (N s/m, its decrease with speed), ``Cr0`` (N, rolling
    resistance), ``Cr2`` (N s^2/m^2, drag). Full lock turns on a radius of 1 / (C2 delta_max) =
    0.16 m; D = 1 holds about 3.7 m/s.

    ``dt`` (s per action, one Euler step). Bounds, all enforced by :func:`car_step`: the actions
    ``u1`` in [``u1_min``, ``u1_max``] 1/s and ``u2`` in [``u2_min``, ``u2_max``] rad/s (clipped
    before the step); after the step ``v`` in [``v_min``, ``v_max``] m/s (no reverse, as DiTree),
    ``D`` in [``d_min``, ``d_max``] and ``delta`` in [``delta_min``, ``delta_max``] rad (DiTree
    declares these two ranges but enforces neither; we do, so that a state stays in the box the
    sampler's data will cover and the steering cannot wind past full lock). DiTree's acceleration
    limits (4 m/s^2) are not enforced: DiTree does not enforce them either, and clipping the
    acceleration would change the dynamics the sampler learns from DiTree's.

    ``disc_radius`` (m) and ``disc_offset`` (m, ahead of and behind the centre): the collision
    discs; ``success_radius`` (m). ``edge_steps`` 64: DiTree's car prediction horizon.
    ``lead_resolution`` / ``lead_lookahead`` (m): the Ant's (``params.LEAD_RESOLUTION`` /
    ``LEAD_LOOKAHEAD``, in units of 4 per cell) divided by 4, the same fraction of a cell.
    """

    name = "car"
    edge_steps = 64
    sampler = "flow"
    sampler_folder = "car_sampler"
    action_dim = 2
    lead_resolution = LEAD_RESOLUTION / ANT_UNITS_PER_CAR_METRE  # 0.125 m
    lead_lookahead = LEAD_LOOKAHEAD / ANT_UNITS_PER_CAR_METRE  # 2.0 m

    m: float = 0.043
    C1: float = 0.5
    C2: float = 15.5
    Cm1: float = 0.28
    Cm2: float = 0.05
    Cr0: float = 0.011
    Cr2: float = 0.006
    dt: float = 0.02
    u1_min: float = -10.0
    u1_max: float = 10.0
    u2_min: float = -2.0
    u2_max: float = 2.0
    v_min: float = 0.0
    v_max: float = 10.0
    d_min: float = -1.0
    d_max: float = 1.0
    delta_min: float = -0.4
    delta_max: float = 0.4
    disc_radius: float = 0.1
    disc_offset: float = 0.075
    success_radius: float = 0.5

    def __post_init__(self):
        if self.revision != 1:
            raise ValueError(f"the car has revision 1 only, got revision={self.revision!r}")
        for label in ("m", "C2", "dt", "disc_radius", "success_radius"):
            value = getattr(self, label)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"car {label} must be a positive finite number, got {value!r}")
        for lo, hi in (("u1_min", "u1_max"), ("u2_min", "u2_max"), ("v_min", "v_max"), ("d_min", "d_max"),
                       ("delta_min", "delta_max")):
            if not getattr(self, lo) <= getattr(self, hi):
                raise ValueError(f"car bounds: {lo} {getattr(self, lo)!r} exceeds {hi} {getattr(self, hi)!r}")

    def build(self, scenario: Scenario) -> "CarRobot":
        """The car in ``scenario``'s maze at car scale (:func:`car_scenario`)."""
        return CarRobot(self, car_scenario(scenario))

    @property
    def layout(self) -> StateLayout:
        return CAR_LAYOUT

    @property
    def action_low(self) -> np.ndarray:
        return np.array([self.u1_min, self.u2_min])

    @property
    def action_high(self) -> np.ndarray:
        return np.array([self.u1_max, self.u2_max])


def car_scenario(scenario: Scenario) -> Scenario:
    """``scenario``'s problem for the car: the same wall grid, start and goal cells and name, with
    1 m cells (returned as it is when its scale is already 1.0). Its fingerprint includes the scale,
    so it differs from the Ant's scenario of the same map, as it should: another planning problem."""
    if float(scenario.maze.scale) == CAR_SCALE:
        return scenario
    maze = MazeMap(scenario.maze.walls, scale=CAR_SCALE, name=scenario.maze.name)
    return Scenario(scenario.name, maze, scenario.start_cell, scenario.goal_cell, paper_name=scenario.paper_name)


def start_heading(scenario: Scenario) -> float:
    """Start heading of the car in ``scenario``, radians: :data:`START_HEADING_DEG` for a benchmark
    scenario (its name, with the benchmark's wall grid and cells), 0 otherwise."""
    deg = START_HEADING_DEG.get(scenario.name)
    if deg is None:
        return 0.0
    bench = load_scenarios().get(scenario.name)
    if bench is None or bench.start_cell != scenario.start_cell or bench.goal_cell != scenario.goal_cell \
            or not np.array_equal(bench.maze.walls, scenario.maze.walls):
        return 0.0
    return math.radians(deg)


# ----- dynamics -------------------------------------------------------------------------------------

def car_step(states: np.ndarray, actions: np.ndarray, spec: CarSpec) -> np.ndarray:
    """One explicit Euler step of the bicycle model.

    ``states`` (..., 6): x, y (m), psi (rad), v (m/s), D (1), delta (rad); ``actions`` (..., 2):
    u1 = dD/dt (1/s), u2 = d delta/dt (rad/s), clipped to the spec's action bounds first; leading
    shapes broadcast. Returns (..., 6) the state ``spec.dt`` s later, v, D and delta clipped to their
    bounds. Elementwise IEEE operations only, in a fixed order, so the result is the same bits for
    any batch shape and on any machine.
    """
    s = np.asarray(states, dtype=np.float64)
    a = np.asarray(actions, dtype=np.float64)
    x, y, psi, v, d, delta = (s[..., i] for i in range(6))
    u1 = np.minimum(np.maximum(a[..., 0], spec.u1_min), spec.u1_max)
    u2 = np.minimum(np.maximum(a[..., 1], spec.u2_min), spec.u2_max)
    beta = spec.C1 * delta  # the velocity's angle off the heading
    sin, cos = nx.sin_cos(np.stack([psi + beta, beta]))
    fx = (spec.Cm1 - spec.Cm2 * v) * d - spec.Cr2 * (v * v) - spec.Cr0 * nx.tanh(5.0 * v)
    dt = spec.dt
    out = np.empty(np.broadcast_shapes(s.shape, a.shape[:-1] + (6,)))
    out[..., 0] = x + dt * (v * cos[0])
    out[..., 1] = y + dt * (v * sin[0])
    out[..., 2] = psi + dt * (v * spec.C2 * delta)
    out[..., 3] = np.minimum(np.maximum(v + dt * ((fx / spec.m) * cos[1]), spec.v_min), spec.v_max)
    out[..., 4] = np.minimum(np.maximum(d + dt * u1, spec.d_min), spec.d_max)
    out[..., 5] = np.minimum(np.maximum(delta + dt * u2, spec.delta_min), spec.delta_max)
    return out


def car_discs(states: np.ndarray, spec: CarSpec) -> np.ndarray:
    """Centres of the two collision discs of states (..., 6) -> (..., 2, 2): [front, rear] xy, m, world."""
    s = np.asarray(states, dtype=np.float64)
    sin, cos = nx.sin_cos(s[..., 2])
    off = np.stack([cos, sin], axis=-1) * spec.disc_offset
    xy = s[..., :2]
    return np.stack([xy + off, xy - off], axis=-2)


def car_rollout(state: np.ndarray, actions: np.ndarray, spec: CarSpec) -> np.ndarray:
    """(T, 6) the state after each of ``actions`` (T, 2) from ``state`` (6,)."""
    out = np.empty((len(actions), 6))
    s = np.asarray(state, dtype=np.float64)
    for t in range(len(actions)):
        s = out[t] = car_step(s, actions[t], spec)
    return out


def car_local_maps(maze: MazeMap, states: np.ndarray) -> np.ndarray:
    """Occupancy around states (N, 6) in ``maze`` (1 m cells) -> (N, 20, 20) float32: DiTree's car
    local map, :data:`CAR_MAP_SIZE` cells of :data:`CAR_MAP_RESOLUTION` m (4 m across), in the
    heading frame (axis 0 along psi), headings from :func:`ditree_gym.numerics.sin_cos` (portable)."""
    s = np.asarray(states, dtype=np.float64).reshape(-1, 6)
    sin, cos = nx.sin_cos(s[:, 2])
    return maze.local_map(s[:, :2], size=CAR_MAP_SIZE, resolution=CAR_MAP_RESOLUTION, heading=(cos, sin))


class CarRobot(Robot):
    """The car in one scenario at car scale (see the module docstring and :class:`~ditree_gym.robots.base.Robot`).

    ``collision_radius`` (m): the largest disc about the centre that the two collision discs always
    cover, sqrt(r^2 - offset^2) = 0.066 m: every valid state keeps its centre that far from the walls,
    so the geodesic bound and the lead at this radius are true lower bounds. It understates the
    car's size (0.175 m along the heading): a tracker's carrot is held off the walls by a margin on
    top of it. ``validity``: the :class:`~ditree_gym.envs.validity.StateValidity` of one disc
    (``disc_radius``) and the goal, whose fast disc test both discs use.
    """

    layout = CAR_LAYOUT
    action_dim = 2

    def __init__(self, spec: CarSpec, scenario: Scenario):
        if float(scenario.maze.scale) != CAR_SCALE:
            raise ValueError(f"the car plans mazes of {CAR_SCALE} m cells, got scale {scenario.maze.scale} "
                             f"(CarSpec.build rescales a scenario)")
        self.spec, self.scenario = spec, scenario
        self.action_low, self.action_high = spec.action_low, spec.action_high
        self.control_dt = float(spec.dt)
        self.collision_radius = math.sqrt(spec.disc_radius ** 2 - min(spec.disc_offset, spec.disc_radius) ** 2)
        self.success_radius = float(spec.success_radius)
        self.validity = StateValidity(scenario.maze, scenario.goal_xy, collision_radius=spec.disc_radius,
                                      success_radius=spec.success_radius)

    # ----- state -------------------------------------------------------------------------------
    def start_state(self) -> np.ndarray:
        """(6,) the start cell's centre, the scenario's start heading (:func:`start_heading`), at rest."""
        x, y = self.scenario.start_xy
        return np.array([x, y, start_heading(self.scenario), 0.0, 0.0, 0.0], dtype=np.float64)

    def codes(self, states: np.ndarray) -> np.ndarray:
        """VALID / COLLISION of states (..., 6): COLLISION when either disc overlaps a wall."""
        s = np.asarray(states, dtype=np.float64)
        hit = self.validity.disk_collides(car_discs(s, self.spec)).any(axis=-1)
        return np.where(hit, COLLISION, VALID)

    def at_goal(self, xy) -> np.ndarray:
        return self.validity.at_goal(xy)

    # ----- dynamics ----------------------------------------------------------------------------
    def propagate(self, state, actions, stop_at_goal: bool = True) -> Propagation:
        """Execute ``actions`` (T, 2) from ``state`` (6,); stop at the first collision and, with
        ``stop_at_goal``, in the goal region. The actions recorded are the executed (clipped) ones."""
        s0, acts = self.check_state(state), self.clip(self.check_actions(actions))
        states = car_rollout(s0, acts, self.spec)
        goal = self.at_goal(states[:, :2]) if stop_at_goal else None
        t, status = first_event(self.codes(states), goal)
        if t >= 0:
            return Propagation(states[: t + 1], acts[: t + 1], status, t, CAR_LAYOUT, simulated=len(acts))
        return Propagation(states, acts, "running", -1, CAR_LAYOUT, simulated=len(acts))

    def edges(self, n: int, threads: int = 1) -> "CarEdges":
        """``threads`` is ignored: the slots are stepped together in one vectorised numpy call per step."""
        return CarEdges(self, n)

    def replay(self, actions) -> Replay:
        """``actions`` (T, 2) from the start state (the car has no gym environment: its dynamics are the
        truth). Actions outside the bounds are refused (ValueError naming the first): a result's actions
        must be the ones executed."""
        acts = self.check_actions(actions)
        out = (acts < self.action_low) | (acts > self.action_high)
        if out.any():
            t, j = (int(i) for i in np.argwhere(out)[0])
            raise ValueError(f"car actions must lie in [{self.action_low[j]}, {self.action_high[j]}] for control {j} "
                             f"({'dD/dt' if j == 0 else 'ddelta/dt'}); actions[{t}, {j}] = {acts[t, j]} "
                             f"({int(out.sum())} entries out of bounds)")
        start = self.start_state()
        states = car_rollout(start, acts, self.spec)
        t, status = first_event(self.codes(states), self.at_goal(states[:, :2]))
        n = len(acts) if t < 0 else t + 1
        snaps = np.vstack([start[None], states[:n]])
        return Replay(snaps, acts[:n], status, path_length(snaps[:, :2]), CAR_LAYOUT)

    # ----- the proposer's conditioning ---------------------------------------------------------
    def features(self, states: np.ndarray) -> np.ndarray:
        """(n, 6): the full state (x, y, psi, v, D, delta): what a node keeps for the proposer's history."""
        return np.asarray(states, dtype=np.float64).reshape(-1, 6)

    def query(self, history: np.ndarray, prev_action: np.ndarray, target_xy: np.ndarray) -> ProposalQuery:
        """``qpos`` (B, H, 3): x, y (m), psi (rad); ``qvel`` (B, H, 3): v (m/s) and the actuator states D,
        delta (rad: the rest of the state); the local map (:func:`car_local_maps`: DiTree's 20 x 20
        cells of 0.2 m, heading frame) around the newest state; what the car's flow sampler reads
        (:mod:`ditree_gym.sampler.car`)."""
        h = np.asarray(history, dtype=np.float64)
        return ProposalQuery(qpos=np.ascontiguousarray(h[..., 0:3]), qvel=np.ascontiguousarray(h[..., 3:6]),
                             prev_action=prev_action, target_xy=target_xy,
                             local_map=car_local_maps(self.maze, h[:, -1]), action_dim=2)

    # ----- tracking ----------------------------------------------------------------------------
    def tracker(self, wall_margins: tuple | None = None) -> "CarTracker":
        return CarTracker() if wall_margins is None else CarTracker(wall_margins=wall_margins)


class CarEdges(EdgeBatch):
    """Car edges in flight: the states of ``n`` slots, every loaded slot of a call stepped at once
    (one :func:`car_step` on a (k, 6) batch per action; the same bits as stepping each alone)."""

    def __init__(self, robot: CarRobot, n: int):
        self.robot, self.spec = robot, robot.spec
        self.state = np.zeros((n, 6))

    def load(self, slot: int, state: np.ndarray) -> None:
        self.state[slot] = state

    def step(self, slots: np.ndarray, actions: np.ndarray, out: list[np.ndarray]) -> np.ndarray:
        slots = np.asarray(slots, dtype=np.int64)
        k, h = actions.shape[:2]
        buf = np.empty((k, h, 6))
        s = self.state[slots]
        for t in range(h):  # steps past a slot's count run too (finite actions) and are masked below
            s = buf[:, t] = car_step(s, actions[:, t], self.spec)
        counts = np.array([len(o) for o in out], dtype=np.int64)
        codes = self.robot.codes(buf)
        codes[np.arange(h)[None, :] >= counts[:, None]] = VALID
        for j in range(k):
            n = int(counts[j])
            if n:
                out[j][:] = buf[j, :n]
                self.state[slots[j]] = buf[j, n - 1]
        return codes


# ----- the route tracker ----------------------------------------------------------------------------

#: Pure-pursuit look-ahead, m: about a car length (the discs span 0.375 m), above the 0.16 m
#: full-lock radius, so a carrot round a right-angle corner can be reached. Measured: tracking the
#: geodesic at ``collision_radius`` on all 15 scenarios from their starts with these defaults reached
#: 15 goals (each on the second attempt, 0.15 m; the route itself grazes the walls), executed length
#: / (geodesic bound - success radius) mean 1.028, max 1.055; look-ahead 0.2: 15 goals, 1.041 / 1.082;
#: 0.5: 15 goals, more attempts (44 against 30), 1.042 / 1.090; cruise 1.5 m/s: 15 goals, 1.031 / 1.061.
CAR_TRACK_LOOKAHEAD: float = 0.3
#: The tracker's attempts, m beyond ``collision_radius`` (0.066 m) by which a carrot is held off the
#: walls: first on the route, then 0.15 m (so the carrot stands about a disc's reach, 0.175 m, plus
#: a little off the walls), then 0.25 m (a 1 m corridor leaves at most 0.43 m).
CAR_TRACK_WALL_MARGINS: tuple = (None, 0.15, 0.25)
#: Steering servo gain, 1/s: u2 = gain (delta_desired - delta), clipped to the rate bound. With
#: dt = 0.02 s, gain dt = 0.4: the steering closes 40 % of its error per step, no overshoot.
CAR_STEER_GAIN: float = 20.0
#: Cruise speed, m/s (about a quarter of top speed: 0.02 m per step, a disc's radius in 5 steps).
CAR_CRUISE_SPEED: float = 1.0
#: Lowest target speed, m/s, so that a car at full lock still moves toward its carrot.
CAR_MIN_SPEED: float = 0.3
#: Lateral acceleration allowed in turns, m/s^2: the target speed is min(cruise, sqrt(a / |kappa|))
#: for the pure-pursuit curvature kappa (full lock, kappa = 6.2 1/m: 0.57 m/s).
CAR_LATERAL_ACCEL: float = 2.0
#: Speed loop: D_desired = D_ff(v_target) + gain (v_target - v) (1 per m/s), where D_ff holds
#: v_target against drag and rolling resistance; u1 = CAR_THROTTLE_SERVO (D_desired - D), clipped.
CAR_SPEED_GAIN: float = 0.5
CAR_THROTTLE_SERVO: float = 20.0


class CarTracker(PurePursuitTracker):
    """The car's route tracker: pure pursuit on the bicycle model, with a speed loop (constants above).

    The carrot is ``lookahead`` m ahead on the route (held off the walls per ``wall_margins``,
    :class:`~ditree_gym.robots.tracking.PurePursuitTracker`). The pure-pursuit curvature is
    kappa = 2 sin(alpha) / L for the carrot at distance L and angle alpha off the direction of travel
    (psi + C1 delta); this model turns on curvature C2 delta exactly, so the desired steering is
    kappa / C2 (no arctangent), clipped to the steering bounds; a carrot behind the car asks for
    full lock toward its side. Deterministic: it never draws from ``rng``.
    """

    def __init__(self, lookahead: float = CAR_TRACK_LOOKAHEAD, wall_margins: tuple = CAR_TRACK_WALL_MARGINS,
                 cruise_speed: float = CAR_CRUISE_SPEED, min_speed: float = CAR_MIN_SPEED,
                 lateral_accel: float = CAR_LATERAL_ACCEL, steer_gain: float = CAR_STEER_GAIN,
                 speed_gain: float = CAR_SPEED_GAIN, throttle_servo: float = CAR_THROTTLE_SERVO):
        super().__init__(lookahead, wall_margins)
        self.cruise_speed, self.min_speed, self.lateral_accel = float(cruise_speed), float(min_speed), float(lateral_accel)
        self.steer_gain, self.speed_gain, self.throttle_servo = float(steer_gain), float(speed_gain), float(throttle_servo)

    def control(self, state: np.ndarray, carrot: np.ndarray, robot: CarRobot, rng: np.random.Generator) -> np.ndarray:
        return pursuit_controls(np.asarray(state, dtype=np.float64)[None], np.asarray(carrot, dtype=np.float64)[None],
                                robot.spec, cruise_speed=self.cruise_speed, min_speed=self.min_speed,
                                lateral_accel=self.lateral_accel, steer_gain=self.steer_gain,
                                speed_gain=self.speed_gain, throttle_servo=self.throttle_servo)[0]


def pursuit_controls(states: np.ndarray, carrots: np.ndarray, spec: CarSpec, *, cruise_speed=CAR_CRUISE_SPEED,
                     min_speed: float = CAR_MIN_SPEED, lateral_accel: float = CAR_LATERAL_ACCEL,
                     steer_gain: float = CAR_STEER_GAIN, speed_gain: float = CAR_SPEED_GAIN,
                     throttle_servo: float = CAR_THROTTLE_SERVO) -> np.ndarray:
    """The pure-pursuit law of :class:`CarTracker` for a batch: controls (B, 2) that drive states
    (B, 6) toward carrots (B, 2), m, world. ``cruise_speed`` (m/s): a scalar or (B,). Elementwise
    IEEE operations (:mod:`ditree_gym.numerics` for sin, cos and tanh), so a row's controls are the
    same bits in any batch and on any machine: the tracker (B = 1) and the car sampler's warm start
    (:mod:`ditree_gym.sampler.car`) share it."""
    s = np.asarray(states, dtype=np.float64)
    c = np.asarray(carrots, dtype=np.float64)
    psi, v, d, delta = s[:, 2], s[:, 3], s[:, 4], s[:, 5]
    sin, cos = nx.sin_cos(psi + spec.C1 * delta)  # the direction of travel
    dx, dy = c[:, 0] - s[:, 0], c[:, 1] - s[:, 1]
    ahead = cos * dx + sin * dy  # the carrot in the frame of the direction of travel
    left = cos * dy - sin * dx
    dist2 = ahead * ahead + left * left
    full = np.where(left >= 0.0, 1.0, -1.0) * (spec.C2 * spec.delta_max)  # behind: full lock toward its side
    kappa = np.where(dist2 < 1e-12, 0.0,
                     np.where(ahead <= 0.0, full, 2.0 * left / np.where(dist2 < 1e-12, 1.0, dist2)))  # 2 sin(alpha) / L
    want_delta = np.minimum(np.maximum(kappa / spec.C2, spec.delta_min), spec.delta_max)
    u2 = np.minimum(np.maximum(steer_gain * (want_delta - delta), spec.u2_min), spec.u2_max)
    k = np.abs(spec.C2 * want_delta)
    cruise = np.broadcast_to(np.asarray(cruise_speed, dtype=np.float64), k.shape)
    v_target = np.where(k < 1e-9, cruise, np.minimum(cruise, np.sqrt(lateral_accel / np.where(k < 1e-9, 1.0, k))))
    v_target = np.maximum(v_target, min_speed)
    hold = (spec.Cr2 * v_target * v_target + spec.Cr0 * nx.tanh(5.0 * v_target)) / (spec.Cm1 - spec.Cm2 * v_target)
    want_d = np.minimum(np.maximum(hold + speed_gain * (v_target - v), spec.d_min), spec.d_max)
    u1 = np.minimum(np.maximum(throttle_servo * (want_d - d), spec.u1_min), spec.u1_max)
    return np.stack([u1, u2], axis=1)


register_robot(CarSpec.name, CarSpec)

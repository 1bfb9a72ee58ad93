"""The Gymnasium environment of DiTree's car (:mod:`ditree_gym.robots.car`) on a DiTree scenario,
its planning wrapper and its top-view renderer (numpy only, no MuJoCo)."""

from __future__ import annotations

import contextlib
import io

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ditree_gym.envs.ant_maze import DiTreeAntMazeEnv, _flag, _pixels
from ditree_gym.envs.dynamics import Propagation, StateLayout, check_finite
from ditree_gym.envs.maze import MapLike
from ditree_gym.envs.planning import PlanningWrapper
from ditree_gym.envs.registration import CAR_MAX_EPISODE_STEPS
from ditree_gym.envs.scenarios import Scenario
from ditree_gym.envs.validity import COLLISION, FLIP, VALID
from ditree_gym.params import ENV_REVISION, LOCAL_MAP_RESOLUTION, LOCAL_MAP_SIZE
from ditree_gym.robots.car import ANT_UNITS_PER_CAR_METRE, CAR_LAYOUT, CarRobot, CarSpec, car_step

with contextlib.redirect_stderr(io.StringIO()):  # gymnasium-robotics' import notice, as in ant_maze
    from gymnasium_robotics.core import GoalEnv

__all__ = ["CAR_BOX_LENGTH", "CAR_BOX_WIDTH", "CAR_MAX_EPISODE_STEPS", "CarPlanningWrapper", "DiTreeCarMazeEnv",
           "TopViewRenderer"]

#: The car's drawn outline, m: length along the heading and width (a 1:43 car; the collision discs
#: span 0.375 m x 0.2 m).
CAR_BOX_LENGTH: float = 0.35
CAR_BOX_WIDTH: float = 0.2


class DiTreeCarMazeEnv(GoalEnv):
    """DiTree's car (dynamic bicycle model, :mod:`ditree_gym.robots.car`) in a DiTree scenario's maze
    at 1 m per cell (the Ant's map files; :func:`~ditree_gym.robots.car.car_scenario`).

    Made by ``gym.make("DiTreeCarMaze-<Scenario>")`` for the 15 benchmark scenarios or
    ``gym.make("DiTreeCarMaze-Custom", maze_map=..., start_cell=..., goal_cell=...)``.

    **Action space** ``Box([-10, -2], [10, 2], (2,), float64)``: ``u1 = dD/dt`` (1/s, the rate of the
    throttle / brake command) and ``u2 = d delta/dt`` (rad/s, the steering rate). Actions outside the
    bounds act as the bounds (clipped, as :func:`~ditree_gym.robots.car.car_step` does). float64, so
    a planner's actions are executed exactly. One step is one explicit Euler step of ``dt`` = 0.02 s
    (:func:`~ditree_gym.robots.car.car_step`): 50 Hz control, ``metadata["render_fps"]`` 50.

    **Observation space** ``Dict`` as the Ant's (``DiTreeAntMaze``): ``observation`` (6,) float64 =
    the whole car state: ``x, y`` (m), ``psi`` (heading, rad, not wrapped), ``v`` (speed, m/s, in
    [0, 10]), ``D`` (throttle / brake, in [-1, 1]), ``delta`` (steering angle, rad, in [-0.4, 0.4]);
    ``achieved_goal`` (2,) the car's centre xy and ``desired_goal`` (2,) the goal xy, m, world frame
    (origin at the map centre, x to the right, y up; row 0 of the map is the top). Unlike the Ant's,
    the observation includes x, y: it is the state, so ``set_snapshot(obs["observation"])`` restores it.

    **Start and goal**: the scenario's cell centres, exactly; the start heading is DiTree's for the
    scenario (:func:`~ditree_gym.robots.car.start_heading`), at rest (v = D = delta = 0). No reset
    noise: reset is deterministic (``seed`` seeds ``np_random`` only).

    **Reward** ``reward_type="sparse"``: 1 when the centre is within ``success_radius`` of the goal,
    else 0; ``"dense"``: ``exp(-distance to goal in m)``, as the Ant's (whose distance is in units).

    **Episode end** ``terminated`` when the centre is within the car's ``success_radius`` (0.5 m) of
    the goal and the step did not collide (``info["success"]``) or, with ``terminate_on_collision``
    (default), when the car collides: either of its two collision discs (0.1 m, 0.075 m ahead of
    and behind the centre) overlaps a wall, checked after every step (``info["collision"]``;
    ``info["flip"]`` is always False, kept for the Ant's keys). The walls are not physical: with
    ``terminate_on_collision=False`` the car drives on through them and every step in a wall is
    reported. ``truncated`` after ``max_episode_steps`` (25,000 for the registered ids: 500 s
    simulated, the Ant's 10,000 steps of 0.05 s).

    **Arguments**
    - ``scenario``: a benchmark name (``"Shapes2"``) or a :class:`~ditree_gym.envs.scenarios.Scenario`
      (at any scale: it is rescaled to 1 m cells); or, instead, ``maze_map`` (list of lists / array of
      0-1 / CSV path) with ``start_cell`` and ``goal_cell`` (row, col) for a custom scenario;
    - ``render_mode``: ``"rgb_array"`` (a top view drawn with numpy: walls, goal region, start, the
      car's 0.35 m x 0.2 m outline with its heading and its trail; no MuJoCo) or None; ``width``,
      ``height`` pixels (positive ints);
    - ``terminate_on_collision`` (True, a bool); ``reward_type`` ("sparse" or "dense");
    - ``car``: the :class:`~ditree_gym.robots.car.CarSpec` (default ``CarSpec()``, DiTree's car):
      model constants, bounds, collision discs, success radius.

    Every argument is checked at construction (ValueError or TypeError naming it).

    The dynamics are exactly :func:`~ditree_gym.robots.car.car_step` and the validity exactly
    :meth:`CarRobot.codes <ditree_gym.robots.car.CarRobot.codes>` of ``self.robot``: a plan of the
    robot executed here gives the same states bit for bit. ``info`` also carries
    ``distance_to_goal`` (m). For planning, wrap it in :class:`CarPlanningWrapper` (snapshots,
    batched propagation, local maps; the interface of :class:`~ditree_gym.envs.planning.PlanningWrapper`).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": round(1 / CarSpec.dt), "revision": ENV_REVISION}

    def __init__(
        self,
        scenario: "str | Scenario | None" = None,
        *,
        maze_map: MapLike | None = None,
        start_cell=None,
        goal_cell=None,
        render_mode: str | None = None,
        width: int = 480,
        height: int = 480,
        terminate_on_collision: bool = True,
        reward_type: str = "sparse",
        car: CarSpec | None = None,
    ):
        car = CarSpec() if car is None else car
        if not isinstance(car, CarSpec):
            raise TypeError(f"car must be a CarSpec, got {type(car).__name__} {car!r}")
        if reward_type not in ("sparse", "dense"):
            raise ValueError(f"reward_type must be 'sparse' or 'dense', got {reward_type!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        width, height = _pixels("width", width), _pixels("height", height)
        self.terminate_on_collision = _flag("terminate_on_collision", terminate_on_collision)
        self.robot: CarRobot = car.build(DiTreeAntMazeEnv._resolve_scenario(scenario, maze_map, start_cell, goal_cell))
        self.car = car
        self.scenario: Scenario = self.robot.scenario
        self.validity = self.robot.validity
        self.layout: StateLayout = CAR_LAYOUT
        self.reward_type, self.render_mode, self.width, self.height = reward_type, render_mode, width, height
        self.goal = self.scenario.goal_xy.copy()
        self.action_space = spaces.Box(car.action_low, car.action_high, (2,), dtype=np.float64)
        inf = np.inf
        low = np.array([-inf, -inf, -inf, car.v_min, car.d_min, car.delta_min])
        high = np.array([inf, inf, inf, car.v_max, car.d_max, car.delta_max])
        xy = spaces.Box(-inf, inf, (2,), dtype=np.float64)
        self.observation_space = spaces.Dict({"observation": spaces.Box(low, high, (6,), dtype=np.float64),
                                              "achieved_goal": xy, "desired_goal": xy})
        self.state = self.robot.start_state()
        self._renderer = TopViewRenderer(self.scenario, width, height, self.robot.success_radius) \
            if render_mode is not None else None
        self._trail: list[np.ndarray] = []

    # ----- gym API -----------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if options:
            raise ValueError(f"reset takes no options (start and goal come from the scenario), got {sorted(options)}")
        super().reset(seed=seed)
        self.state = self.robot.start_state()
        self._trail = [self.state[:2].copy()] if self._renderer is not None else []
        obs = self._get_obs()
        return obs, self._info(VALID)

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,):
            raise ValueError(f"action must have shape (2,), got {a.shape}")
        check_finite("action", a)
        self.state = car_step(self.state, a, self.car)
        code = int(self.robot.codes(self.state))
        if self._renderer is not None:
            self._trail.append(self.state[:2].copy())
        obs = self._get_obs()
        info = self._info(code)
        reward = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"], info))
        terminated = info["success"] or (info["collision"] and self.terminate_on_collision)
        return obs, reward, bool(terminated), False, info

    def _get_obs(self) -> dict:
        return {"observation": self.state.copy(), "achieved_goal": self.state[:2].copy(), "desired_goal": self.goal.copy()}

    def _info(self, code: int) -> dict:
        collided = code in (COLLISION, FLIP)
        xy = self.state[:2]
        return {"success": bool(self.robot.at_goal(xy)) and not collided, "collision": collided, "flip": False,
                "distance_to_goal": float(np.linalg.norm(xy - self.goal))}

    def compute_reward(self, achieved_goal, desired_goal, info) -> np.ndarray:
        distance = np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal), axis=-1)
        if self.reward_type == "dense":
            return np.exp(-distance)
        return (distance <= self.robot.success_radius).astype(np.float64)

    def compute_terminated(self, achieved_goal, desired_goal, info) -> bool:
        return bool(np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal)) <= self.robot.success_radius)

    def compute_truncated(self, achieved_goal, desired_goal, info) -> bool:
        return False  # the time limit is the registered TimeLimit's

    # ----- snapshots ---------------------------------------------------------------------------
    def get_snapshot(self) -> np.ndarray:
        """The car's state, (6,) float64: the whole integration state (no solver warm start)."""
        return self.state.copy()

    def set_snapshot(self, snapshot) -> None:
        """Restore a state from :meth:`get_snapshot` (or a propagation); stepping on reproduces the
        original continuation bit for bit. With a render mode, the state joins the drawn trail."""
        self.state = self.robot.check_state(snapshot).copy()
        if self._renderer is not None:
            self._trail.append(self.state[:2].copy())

    # ----- rendering ---------------------------------------------------------------------------
    def render(self):
        """``render_mode="rgb_array"``: (height, width, 3) uint8, the whole maze from above with the
        car, its heading and its trail (every state since ``reset``: the steps and the restored
        snapshots, so :func:`~ditree_gym.render.render_snapshots` draws a growing trail). None otherwise."""
        if self._renderer is None:
            return None
        return self._renderer.frame(self.state, np.array(self._trail) if self._trail else None)


class TopViewRenderer:
    """The whole maze of a car scenario from straight above, drawn with numpy (no MuJoCo, no GL).

    The map fills ``width`` x ``height`` pixels at one scale (letterboxed, centred). The background
    (walls dark, free floor light, the goal region of ``success_radius`` m pink with the goal marked,
    the start marked green) is drawn once; :meth:`frame` adds the trail (blue), the car's outline
    (``CAR_BOX_LENGTH`` x ``CAR_BOX_WIDTH`` m, orange, dark edge) and its heading (a line to 0.3 m
    ahead of the centre), over any overlays it is given (the videos' candidates, fused route and
    bridges: :class:`~ditree_gym.render.TopViewTrajectoryRenderer`).
    """

    WALL, FLOOR, GOAL, START = (60, 60, 66), (236, 236, 232), (246, 196, 196), (40, 160, 70)
    TRAIL, BODY, EDGE, HEADING = (40, 90, 200), (245, 140, 30), (90, 40, 0), (200, 20, 20)

    def __init__(self, scenario: Scenario, width: int, height: int, success_radius: float):
        self.width, self.height = int(width), int(height)
        xmin, xmax, ymin, ymax = scenario.maze.extent
        self.px = min(self.width / (xmax - xmin), self.height / (ymax - ymin))  # pixels per m
        self.x0 = (xmin + xmax) / 2 - self.width / 2 / self.px
        self.y1 = (ymin + ymax) / 2 + self.height / 2 / self.px
        cx, cy = self.world(np.arange(self.width) + 0.5, np.arange(self.height) + 0.5)
        gx, gy = np.meshgrid(cx, cy)
        self._gx, self._gy = gx, gy
        xy = np.stack([gx, gy], axis=-1)
        cells = scenario.maze.xy_to_cell(xy)
        h, w = scenario.maze.shape
        inside = (cells[..., 0] >= 0) & (cells[..., 0] < h) & (cells[..., 1] >= 0) & (cells[..., 1] < w)
        wall = np.ones(gx.shape, dtype=bool)
        wall[inside] = scenario.maze.walls[cells[inside][:, 0], cells[inside][:, 1]]
        bg = np.empty((self.height, self.width, 3), dtype=np.uint8)
        bg[:] = self.FLOOR
        bg[np.linalg.norm(xy - scenario.goal_xy, axis=-1) <= success_radius] = self.GOAL
        bg[wall] = self.WALL
        marker = max(0.06, 2.5 / self.px)
        bg[np.linalg.norm(xy - scenario.goal_xy, axis=-1) <= marker] = self.HEADING
        bg[np.linalg.norm(xy - scenario.start_xy, axis=-1) <= marker] = self.START
        self.background = bg

    def world(self, col, row):
        """Pixel coordinates (column, row; centres at +0.5) -> world x, y (m)."""
        return self.x0 + np.asarray(col) / self.px, self.y1 - np.asarray(row) / self.px

    def pixel(self, xy) -> np.ndarray:
        """World xy (..., 2), m -> (..., 2) float (column, row)."""
        p = np.asarray(xy, dtype=np.float64)
        return np.stack([(p[..., 0] - self.x0) * self.px, (self.y1 - p[..., 1]) * self.px], axis=-1)

    def _polyline(self, img: np.ndarray, xy: np.ndarray, colour, thickness: float = 2.0) -> None:
        p = self.pixel(xy)
        if len(p) == 0:
            return
        if len(p) == 1:
            pts = p
        else:
            seg = np.diff(p, axis=0)
            n = np.maximum(1, np.ceil(np.linalg.norm(seg, axis=1) * 2).astype(int))
            idx = np.repeat(np.arange(len(seg)), n)
            frac = np.concatenate([np.arange(k) / k for k in n])
            pts = np.vstack([p[idx] + seg[idx] * frac[:, None], p[-1:]])
        r = thickness / 2
        offs = np.array([(dx, dy) for dx in np.arange(-np.ceil(r), np.ceil(r) + 1)
                         for dy in np.arange(-np.ceil(r), np.ceil(r) + 1) if dx * dx + dy * dy <= r * r + 0.25])
        cols = np.floor(pts[:, None, 0] + offs[None, :, 0]).astype(np.int64).ravel()
        rows = np.floor(pts[:, None, 1] + offs[None, :, 1]).astype(np.int64).ravel()
        keep = (cols >= 0) & (cols < self.width) & (rows >= 0) & (rows < self.height)
        img[rows[keep], cols[keep]] = colour

    def _disc(self, img: np.ndarray, xy, radius: float, colour) -> None:
        """A filled disc of ``radius`` pixels at world ``xy`` (2,), m."""
        col, row = self.pixel(xy)
        c0, c1 = max(int(np.floor(col - radius)), 0), min(int(np.ceil(col + radius)) + 1, self.width)
        r0, r1 = max(int(np.floor(row - radius)), 0), min(int(np.ceil(row + radius)) + 1, self.height)
        if c0 < c1 and r0 < r1:
            cc, rr = np.meshgrid(np.arange(c0, c1) + 0.5, np.arange(r0, r1) + 0.5)
            img[r0:r1, c0:c1][(cc - col) ** 2 + (rr - row) ** 2 <= radius * radius] = colour

    def frame(self, state: np.ndarray, trail: np.ndarray | None = None, *, trail_colour=None,
              layers=()) -> np.ndarray:
        """(height, width, 3) uint8: the background, ``layers``, ``trail`` (n, 2) xy m (in
        ``trail_colour``, an (r, g, b) of 0-255; default ``TRAIL``), and the car of ``state`` (6,).

        ``layers``: overlays under the trail, each ``("path", xy (n, 2) m, (r, g, b), width px)`` or
        ``("dot", xy (2,) m, (r, g, b), radius px)``."""
        img = self.background.copy()
        for kind, xy, colour, size in layers:
            if kind == "path":
                self._polyline(img, np.asarray(xy, dtype=np.float64), colour, thickness=float(size))
            elif kind == "dot":
                self._disc(img, xy, float(size), colour)
            else:
                raise ValueError(f"a layer is ('path', ...) or ('dot', ...), got {kind!r}")
        if trail is not None and len(trail):
            self._polyline(img, trail, self.TRAIL if trail_colour is None else trail_colour)
        x, y, psi = (float(v) for v in state[:3])
        c, s = np.cos(psi), np.sin(psi)
        half_l, half_w = CAR_BOX_LENGTH / 2, CAR_BOX_WIDTH / 2
        reach = np.hypot(half_l, half_w) + 2 / self.px
        (c0, r0), (c1, r1) = self.pixel(np.array([[x - reach, y + reach], [x + reach, y - reach]]))
        c0, r0 = max(int(np.floor(c0)), 0), max(int(np.floor(r0)), 0)
        c1, r1 = min(int(np.ceil(c1)) + 1, self.width), min(int(np.ceil(r1)) + 1, self.height)
        if c0 < c1 and r0 < r1:
            dx, dy = self._gx[r0:r1, c0:c1] - x, self._gy[r0:r1, c0:c1] - y
            along, across = c * dx + s * dy, -s * dx + c * dy
            body = (np.abs(along) <= half_l) & (np.abs(across) <= half_w)
            edge = min(1.5 / self.px, half_w / 3)  # the dark edge never hides the body on a small frame
            inner = (np.abs(along) <= half_l - edge) & (np.abs(across) <= half_w - edge)
            view = img[r0:r1, c0:c1]
            view[body] = self.EDGE
            view[inner] = self.BODY
        self._polyline(img, np.array([[x, y], [x + 0.3 * c, y + 0.3 * s]]), self.HEADING)
        return img


class _CarDynamics:
    """What :class:`~ditree_gym.envs.planning.PlanningWrapper` asks of its ``dynamics`` (``layout``,
    ``propagate``, ``propagate_batch``), answered by the car robot (whose validity and goal are
    its own: the ``validity`` argument is not used)."""

    def __init__(self, robot: CarRobot):
        self.robot, self.layout = robot, robot.layout

    def propagate(self, snapshot, actions, validity=None, stop_at_goal: bool = True) -> Propagation:
        return self.robot.propagate(snapshot, actions, stop_at_goal)

    def propagate_batch(self, snapshots, actions, validity=None, stop_at_goal: bool = True) -> list[Propagation]:
        s, a = np.asarray(snapshots, dtype=np.float64), np.asarray(actions, dtype=np.float64)
        if s.ndim != 2 or a.ndim != 3 or len(s) != len(a):
            raise ValueError(f"expected snapshots (B, 6) and actions (B, T, 2) with the same B, got {s.shape} and {a.shape}")
        return [self.robot.propagate(si, ai, stop_at_goal) for si, ai in zip(s, a)]


class CarPlanningWrapper(PlanningWrapper):
    """:class:`~ditree_gym.envs.planning.PlanningWrapper` for a :class:`DiTreeCarMazeEnv`: the same
    interface (``get_state`` / ``set_state``, ``qpos`` / ``qvel``, ``propagate`` /
    ``propagate_batch``, ``local_map`` / ``local_map_of``, ``bounds``, ``goal_xy``,
    ``geodesic_lower_bound``, ``path_length``), in metres, with the car robot's dynamics and
    validity (``self.robot``). ``qpos`` is x, y, psi and ``qvel`` is v (the car's state layout)."""

    def __init__(self, env: gym.Env):
        gym.Wrapper.__init__(self, env)
        base = env.unwrapped
        if not isinstance(base, DiTreeCarMazeEnv):
            raise TypeError(f"CarPlanningWrapper needs a DiTreeCarMazeEnv inside, got {type(base).__name__}")
        self.base = base
        self.robot: CarRobot = base.robot
        self.dynamics = _CarDynamics(base.robot)

    @property
    def geodesic_lower_bound(self) -> float:
        """Shortest possible centre path among walls inflated by the car's ``collision_radius``, m."""
        return self.scenario.geodesic_lower_bound(self.robot.collision_radius)

    def local_map(self, xy, yaw=None, size: int = LOCAL_MAP_SIZE,
                  resolution: float = LOCAL_MAP_RESOLUTION / ANT_UNITS_PER_CAR_METRE) -> np.ndarray:
        """Occupancy around ``xy`` (2,) or (N, 2), m; the Ant's 20 x 20 cells at 0.125 m (the car's query's)."""
        return self.scenario.maze.local_map(xy, yaw, size, resolution)

    def local_map_of(self, snapshot, heading_frame: bool = True) -> np.ndarray:
        """Local map at a state's centre, in its heading frame (psi) or the world's."""
        s = np.asarray(snapshot, dtype=np.float64)
        return self.local_map(s[..., :2], s[..., 2] if heading_frame else None)

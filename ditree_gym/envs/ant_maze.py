"""The Gymnasium environment: gymnasium-robotics' AntMaze with a DiTree benchmark scenario."""

from __future__ import annotations

import contextlib
import io
import math
import numbers
import os
import sys

import numpy as np

from ditree_gym.envs.dynamics import SNAPSHOT_SPEC, StateLayout, check_finite, step_in_place
from ditree_gym.envs.maze import MapLike
from ditree_gym.envs.scenarios import Scenario, get_scenario, make_scenario
from ditree_gym.envs.validity import COLLISION, FLIP, VALID, StateValidity
from ditree_gym.params import COLLISION_RADIUS, CONTROL_DT, ENV_REVISION, FLIP_UP_Z, FRAME_SKIP, MAZE_HEIGHT, SUCCESS_RADIUS

# gymnasium-robotics prints a notice about its Adroit environments to stderr on import; it does not
# concern AntMaze, and `import ditree_gym` must stay silent.
with contextlib.redirect_stderr(io.StringIO()):
    from gymnasium_robotics.core import GoalEnv
    from gymnasium_robotics.envs.maze.ant_maze_v5 import AntMazeEnv

import mujoco

CAMERAS = ("top", "follow")


def display_available() -> bool:
    """Whether ``render_mode="human"`` can open a window: on Linux and the BSDs, an X11 or Wayland
    display must be named (``DISPLAY`` or ``WAYLAND_DISPLAY``); macOS and Windows always have one.

    Without one, GLFW does not fail cleanly: ``glfwGetVideoMode`` asserts and the interpreter aborts
    (SIGABRT), so the environment refuses the mode at construction instead."""
    if sys.platform == "darwin" or sys.platform.startswith("win"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _number(label: str, value) -> float:
    """``value`` as a finite float, else an error naming ``label`` (a string or a bool is not a length)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise TypeError(f"{label} must be a number, got {type(value).__name__} {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{label} must be a finite number, got {value!r}")
    return value


def _flag(label: str, value) -> bool:
    """``value`` if it is a real bool: ``bool("no")`` is True, so strings and numbers are refused."""
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{label} must be True or False, got {type(value).__name__} {value!r}")
    return bool(value)


def _pixels(label: str, value) -> int:
    """``value`` as a positive int: the renderer only fails on a bad size at the first ``render()``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{label} must be a positive integer number of pixels, got {type(value).__name__} {value!r}")
    if value < 1:
        raise ValueError(f"{label} must be a positive integer number of pixels, got {value!r}")
    return int(value)


class DiTreeAntMazeEnv(AntMazeEnv):
    """The standard MuJoCo Ant in a gymnasium-robotics AntMaze (scale 4), on one DiTree scenario.

    Made by ``gym.make("DiTreeAntMaze-<Scenario>")`` for the 15 benchmark scenarios (see
    ``ditree-gym scenarios``) or ``gym.make("DiTreeAntMaze-Custom", maze_map=..., start_cell=...,
    goal_cell=...)``.

    **Action space** ``Box(-1, 1, (8,), float32)``: hinge torques (gear 150) in gymnasium's Ant order
    (hip_4, ankle_4, hip_1, ankle_1, hip_2, ankle_2, hip_3, ankle_3). Each step holds the action
    for ``FRAME_SKIP`` = 5 MuJoCo steps of 0.01 s: 20 Hz control, ``dt`` = 0.05 s.

    **Observation space** ``Dict`` as in AntMaze (contact forces excluded):
    ``observation`` (27,) = torso z (units), torso quaternion (w, x, y, z), 8 joint angles (rad),
    torso linear velocity (units/s), torso angular velocity (rad/s), 8 joint rates (rad/s);
    ``achieved_goal`` (2,) torso xy and ``desired_goal`` (2,) goal xy, maze units, world frame
    (origin at the map centre, x to the right, y up; row 0 of the map is the top).

    **Start and goal** are the scenario's cell centres, exactly, unless ``position_noise`` > 0
    adds uniform noise in ``[-position_noise, position_noise]`` units to each coordinate of both.

    **Reward** ``reward_type="sparse"``: 1 when the goal is reached, else 0; ``"dense"``:
    ``exp(-distance to goal)``, as gymnasium-robotics.

    **Episode end** ``terminated`` when the torso centre is within ``success_radius`` of the goal
    (``info["success"]``) or, with ``terminate_on_collision`` (default), when the ant collides:
    its disk of ``collision_radius`` overlaps a wall or it flips (torso z-axis below the horizon),
    checked at every physics sub-step (``info["collision"]``, ``info["flip"]``). ``truncated``
    after ``max_episode_steps`` (10,000 for the registered ids).

    **Arguments**
    - ``scenario``: a benchmark name (``"Shapes2"``) or a :class:`~ditree_gym.envs.scenarios.Scenario`;
      or, instead, ``maze_map`` (list of lists / array of 0-1 / CSV path) with ``start_cell`` and
      ``goal_cell`` (row, col) for a custom scenario;
    - ``render_mode``: ``"rgb_array"``, ``"depth_array"`` or ``"human"``; ``camera``: ``"top"``
      (the whole maze from above) or ``"follow"`` (tracks the torso); ``width``, ``height`` pixels (positive ints);
    - ``success_radius`` (default 1.8 = 0.45 cells), ``collision_radius`` (1.2), both numbers in
      (0, half a cell = 2 units); ``flip_up_z`` (0) in [-1, 1); ``position_noise`` (0) in
      [0, 2 - collision_radius]; ``terminate_on_collision`` (True, a bool); ``reward_type`` ("sparse").
      The reasons for the bounds are in :mod:`ditree_gym.params`. Planners accept only the defaults
      of the radii and the flip test, with no position noise.

    Every argument is checked here, at construction: a bad one raises a ValueError or TypeError
    naming it (never a failure at the first ``step`` or ``render``).

    ``info`` also carries ``distance_to_goal`` (units). For planning, wrap the environment in
    :class:`~ditree_gym.envs.planning.PlanningWrapper` (snapshots, fast propagation, local maps).
    """

    metadata = {"render_modes": ["human", "rgb_array", "depth_array"], "render_fps": round(1 / CONTROL_DT),
                "revision": ENV_REVISION}

    def __init__(
        self,
        scenario: "str | Scenario | None" = None,
        *,
        maze_map: MapLike | None = None,
        start_cell=None,
        goal_cell=None,
        render_mode: str | None = None,
        camera: str = "top",
        width: int = 480,
        height: int = 480,
        success_radius: float = SUCCESS_RADIUS,
        collision_radius: float = COLLISION_RADIUS,
        flip_up_z: float = FLIP_UP_Z,
        position_noise: float = 0.0,
        terminate_on_collision: bool = True,
        reward_type: str = "sparse",
    ):
        self.scenario = self._resolve_scenario(scenario, maze_map, start_cell, goal_cell)
        if camera not in CAMERAS:
            raise ValueError(f"camera must be one of {CAMERAS}, got {camera!r}")
        if reward_type not in ("sparse", "dense"):
            raise ValueError(f"reward_type must be 'sparse' or 'dense', got {reward_type!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        if render_mode == "human" and not display_available():
            raise RuntimeError("render_mode='human' opens a window, but no display is available (DISPLAY and "
                               "WAYLAND_DISPLAY are unset); on a headless machine use render_mode='rgb_array' "
                               "(offscreen through MUJOCO_GL=egl) and write the frames with "
                               "gymnasium.wrappers.RecordVideo or ditree_gym.render.write_plan_video")
        width, height = _pixels("width", width), _pixels("height", height)
        terminate_on_collision = _flag("terminate_on_collision", terminate_on_collision)
        success_radius, collision_radius = _number("success_radius", success_radius), _number("collision_radius", collision_radius)
        flip_up_z, position_noise = _number("flip_up_z", flip_up_z), _number("position_noise", position_noise)
        # The bounds and their reasons are documented beside the constants in ditree_gym/params.py.
        half_cell = self.scenario.maze.scale / 2
        if not 0.0 < collision_radius < half_cell:
            raise ValueError(f"collision_radius must lie in (0, {half_cell:g}) units (below half a cell, so the start "
                             f"disk is clear of the walls of its cell), got {collision_radius!r}")
        if not 0.0 < success_radius < half_cell:
            raise ValueError(f"success_radius must lie in (0, {half_cell:g}) units (below half a cell, so the goal "
                             f"region stays inside the goal cell and never holds the start), got {success_radius!r}")
        if not -1.0 <= flip_up_z < 1.0:
            raise ValueError(f"flip_up_z is a cosine and must lie in [-1, 1) (1 would count every tilted state as a "
                             f"flip), got {flip_up_z!r}")
        # Noise beyond this could put the start disk into a wall of its cell.
        max_noise = half_cell - collision_radius
        if not (0.0 <= position_noise <= max_noise):
            raise ValueError(f"position_noise must lie in [0, {max_noise:g}] units so the start stays clear of walls, got {position_noise!r}")
        self.camera = camera
        self.position_noise = position_noise
        self.terminate_on_collision = terminate_on_collision
        self.validity = StateValidity(self.scenario.maze, self.scenario.goal_xy, collision_radius, success_radius, flip_up_z)
        super().__init__(
            render_mode=render_mode,
            maze_map=self.scenario.maze.walls.astype(int).tolist(),
            reward_type=reward_type,
            continuing_task=True,  # episode end is decided here, not by the parent
            reset_target=False,
            include_cfrc_ext_in_observation=False,
            frame_skip=FRAME_SKIP,
            width=width,
            height=height,
            default_camera_config={},
        )
        if not math.isclose(self.maze.maze_size_scaling, self.scenario.maze.scale):
            raise ValueError(f"AntMaze builds mazes at scale {self.maze.maze_size_scaling}, the scenario uses {self.scenario.maze.scale}")
        self.position_noise_range = 0.0  # noise is ours (in units), not the parent's (in cells)
        # The render modes this machine can serve: Gymnasium's check_env makes the env once in each
        # listed mode, so a headless machine lists no "human" (which would abort, see display_available).
        if not display_available():
            self.metadata = dict(self.metadata, render_modes=[m for m in self.metadata["render_modes"] if m != "human"])
        self.layout = StateLayout.of(self.model)
        self.goal = self.scenario.goal_xy.copy()
        self.reset_pos = self.scenario.start_xy.copy()
        # EzPickle: gym's copy/pickle machinery re-creates the env from these arguments.
        self._ezpickle_args = (scenario,)
        self._ezpickle_kwargs = dict(
            maze_map=maze_map, start_cell=start_cell, goal_cell=goal_cell, render_mode=render_mode, camera=camera,
            width=width, height=height, success_radius=success_radius, collision_radius=collision_radius,
            flip_up_z=flip_up_z, position_noise=position_noise, terminate_on_collision=terminate_on_collision,
            reward_type=reward_type,
        )

    @staticmethod
    def _resolve_scenario(scenario, maze_map, start_cell, goal_cell) -> Scenario:
        if maze_map is not None or start_cell is not None or goal_cell is not None:
            if scenario is not None:
                raise ValueError("give either a scenario or maze_map/start_cell/goal_cell, not both")
            if maze_map is None or start_cell is None or goal_cell is None:
                raise ValueError("a custom scenario needs all of maze_map, start_cell and goal_cell")
            # make_scenario's default name is derived from the problem's content, so two different
            # custom environments never share a name (and the output folders named after it).
            return make_scenario(maze_map, start_cell, goal_cell)
        if scenario is None:
            raise ValueError("no scenario: pass a benchmark name such as 'Shapes2', or maze_map with start_cell and goal_cell")
        return get_scenario(scenario)

    # ----- gym API -----------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if options:
            raise ValueError(f"reset takes no options (start and goal come from the scenario), got {sorted(options)}")
        # Skip MazeEnv.reset: it draws random goals; start and goal come from the scenario.
        GoalEnv.reset(self, seed=seed)
        noise = self.position_noise
        start, goal = self.scenario.start_xy.copy(), self.scenario.goal_xy.copy()
        if noise > 0:
            start += self.np_random.uniform(-noise, noise, size=2)
            goal += self.np_random.uniform(-noise, noise, size=2)
        self.goal, self.reset_pos = goal, start
        if noise > 0:
            self.validity = StateValidity(self.scenario.maze, goal, self.validity.collision_radius,
                                          self.validity.success_radius, self.validity.flip_up_z)
        self.update_target_site_pos()
        self.ant_env.init_qpos[:2] = start
        ant_obs, _ = self.ant_env.reset(seed=seed)
        obs = self._get_obs(ant_obs)
        return obs, self._info(obs["achieved_goal"], VALID)

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (self.model.nu,):
            raise ValueError(f"action must have shape ({self.model.nu},), got {a.shape}")
        check_finite("action", a)  # MuJoCo would zero a NaN torque and clamp an infinite one, silently
        code = step_in_place(self.model, self.data, a, self.ant_env.frame_skip, self.validity)
        obs = self._get_obs(self.ant_env._get_obs())
        info = self._info(obs["achieved_goal"], code)
        reward = float(self.compute_reward(obs["achieved_goal"], self.goal, info))
        terminated = info["success"] or (info["collision"] and self.terminate_on_collision)
        if self.render_mode == "human":
            self.render()
        return obs, reward, bool(terminated), False, info

    def _info(self, xy: np.ndarray, code: int) -> dict:
        collided = code in (COLLISION, FLIP)
        return {
            "success": bool(self.validity.at_goal(xy)) and not collided,
            "collision": collided,
            "flip": code == FLIP,
            "distance_to_goal": float(np.linalg.norm(xy - self.goal)),
        }

    def compute_reward(self, achieved_goal, desired_goal, info) -> np.ndarray:
        distance = np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal), axis=-1)
        if self.reward_type == "dense":
            return np.exp(-distance)
        return (distance <= self.validity.success_radius).astype(np.float64)

    def compute_terminated(self, achieved_goal, desired_goal, info) -> bool:
        return bool(np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal)) <= self.validity.success_radius)

    def update_target_site_pos(self):
        self.ant_env.model.site_pos[self.target_site_id] = np.append(self.goal, MAZE_HEIGHT / 2 * self.maze.maze_size_scaling)

    # ----- snapshots ---------------------------------------------------------------------------
    def get_snapshot(self) -> np.ndarray:
        """The full MuJoCo integration state, (S,) float64 (see :mod:`ditree_gym.envs.dynamics`)."""
        out = np.empty(self.layout.size)
        mujoco.mj_getState(self.model, self.data, out, SNAPSHOT_SPEC)
        return out

    def set_snapshot(self, snapshot) -> None:
        """Restore a state from :meth:`get_snapshot` (or a propagation), recomputing derived quantities."""
        s = np.asarray(snapshot, dtype=np.float64)
        if s.shape != (self.layout.size,):
            raise ValueError(f"a snapshot is a ({self.layout.size},) float vector, got shape {s.shape}")
        check_finite("snapshot", s)  # else the next step would reset the simulation and report a collision
        mujoco.mj_setState(self.model, self.data, s, SNAPSHOT_SPEC)
        mujoco.mj_forward(self.model, self.data)

    # ----- rendering ---------------------------------------------------------------------------
    def render(self):
        renderer = self.ant_env.mujoco_renderer
        if self.render_mode is None:
            return None
        viewer = renderer._get_viewer(render_mode=self.render_mode)
        self._aim_camera(viewer.cam)
        return super().render()

    def _aim_camera(self, cam) -> None:
        xmin, xmax, ymin, ymax = self.scenario.maze.extent
        if self.camera == "top":
            fovy = math.radians(float(self.model.vis.global_.fovy))
            aspect = self.ant_env.width / self.ant_env.height
            half_h, half_w = (ymax - ymin) / 2, (xmax - xmin) / 2
            cam.lookat[:] = ((xmin + xmax) / 2, (ymin + ymax) / 2, 0.0)
            cam.distance = 1.04 * max(half_h, half_w / aspect) / math.tan(fovy / 2)
            cam.elevation, cam.azimuth = -90.0, 90.0
        else:
            cam.lookat[:] = self.data.qpos[:3]
            cam.distance, cam.elevation, cam.azimuth = 12.0, -70.0, 90.0

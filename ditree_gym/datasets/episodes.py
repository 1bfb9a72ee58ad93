"""Navigation episodes in a maze: the expert driven by the navigator through the true dynamics.

Episodes run in the full AntMaze model, walls included, as D4RL's were: when the ant brushes a
wall it is pushed back by the physics and walks on. Every step is labelled with the planners'
validity test (collision disk of radius 1.2 at every physics sub-step, flips), so that training
can tell the demonstrations a planner would accept from the ones it would cut. A flip ends the
episode (the ant cannot get up); ``stop_on_collision`` ends it at the first disk collision too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ditree_gym.datasets.navigator import MazeNavigator, NavigatorConfig
from ditree_gym.envs.dynamics import STATUS_NAMES, AntDynamics, step_in_place
from ditree_gym.envs.maze import Cell, MazeMap
from ditree_gym.envs.validity import FLIP, VALID, StateValidity
from ditree_gym.params import FRAME_SKIP


@dataclass
class Episode:
    """One recorded navigation. ``qpos`` (T+1, 15), ``qvel`` (T+1, 14): states from the start;
    ``actions`` (T, 8); ``targets`` (T, 2), ``goals`` (T, 2): point steered to and goal at each
    step, world, maze units; ``invalid`` (T,) bool: the step's sub-steps touched a wall with the
    collision disk or flipped; ``status``: ``"goal"`` (last goal reached), ``"collision"`` (with
    ``stop_on_collision``), ``"flip"`` or ``"timeout"``; ``goals_reached``: goals reached on the way."""

    qpos: np.ndarray
    qvel: np.ndarray
    actions: np.ndarray
    targets: np.ndarray
    goals: np.ndarray
    invalid: np.ndarray
    status: str
    goals_reached: int

    @property
    def xy(self) -> np.ndarray:
        """(T+1, 2) torso centre, maze units, world."""
        return self.qpos[:, :2]

    def __len__(self) -> int:
        return len(self.actions)


def random_free_cell(maze: MazeMap, rng: np.random.Generator, other_than: Cell | None = None) -> Cell:
    """A uniformly random free cell of ``maze`` (different from ``other_than``)."""
    cells = [tuple(int(v) for v in c) for c in maze.free_cells()]
    if other_than is not None:
        cells = [c for c in cells if c != tuple(other_than)]
    return cells[int(rng.integers(len(cells)))]


def maze_env(maze: MazeMap, start_cell: Cell, goal_cell: Cell):
    """The full AntMaze environment (walls physical) of a custom maze, reset; used for recording."""
    from ditree_gym.envs.ant_maze import DiTreeAntMazeEnv

    env = DiTreeAntMazeEnv(maze_map=maze.walls.astype(int), start_cell=start_cell, goal_cell=goal_cell,
                           terminate_on_collision=False)
    env.reset(seed=0)
    return env


def navigate(
    maze: MazeMap,
    start_cell: Cell,
    goal_cells,
    policy,
    rng: np.random.Generator,
    max_steps: int = 1000,
    config: NavigatorConfig = NavigatorConfig(),
    noise: bool = True,
    random_yaw: bool = True,
    stop_on_collision: bool = False,
    env=None,
    on_step=None,
) -> Episode:
    """Walk from ``start_cell`` through ``goal_cells`` (a cell, a list of cells, or a callable
    ``rng -> cell`` drawn each time a goal is reached) for at most ``max_steps`` env steps.

    ``env``: a :func:`maze_env` of this maze to reuse (its state is overwritten). The episode ends
    at a flip (or collision, with ``stop_on_collision``), when the last listed goal is reached, or
    at the limit. ``on_step``: called with no argument after each env step (a progress bar's update).
    """
    if callable(goal_cells):
        def next_goal(r, here: Cell):
            # A drawn goal in the cell the ant stands in would count as reached at once: draw again.
            for _ in range(100):
                cell = tuple(goal_cells(r))
                if cell != tuple(here):
                    return cell
            raise RuntimeError(f"the goal sampler keeps drawing the current cell {here}")
    else:
        queue = [tuple(goal_cells)] if np.ndim(goal_cells) == 1 else [tuple(g) for g in goal_cells]
        next_goal = lambda _r, _here: queue.pop(0) if queue else None  # noqa: E731
    goal = next_goal(rng, tuple(start_cell))
    own_env = env is None
    env = env if env is not None else maze_env(maze, start_cell, goal)
    try:
        model, data = env.model, env.data
        yaw = float(rng.uniform(-np.pi, np.pi)) if random_yaw else 0.0
        env.set_snapshot(AntDynamics().initial_snapshot(maze.cell_to_xy(start_cell), yaw))
        nav = MazeNavigator(maze, policy, rng, config)
        goal_xy = maze.cell_to_xy(goal)
        validity = StateValidity(maze, goal_xy)
        nav.plan(data.qpos[:2], goal)
        qpos, qvel = [data.qpos.copy()], [data.qvel.copy()]
        actions, targets, goals, invalid = [], [], [], []
        status, reached = "timeout", 0
        for _ in range(max_steps):
            action = nav.act(data.qpos, data.qvel, noise=noise)
            targets.append(nav.target.copy())
            goals.append(goal_xy.copy())
            code = step_in_place(model, data, action, FRAME_SKIP, validity)
            actions.append(action)
            if on_step is not None:
                on_step()
            qpos.append(data.qpos.copy())
            qvel.append(data.qvel.copy())
            invalid.append(code != VALID)
            if code == FLIP or (code != VALID and stop_on_collision):
                status = STATUS_NAMES[code]
                break
            if validity.at_goal(data.qpos[:2]):
                reached += 1
                goal = next_goal(rng, tuple(int(v) for v in maze.xy_to_cell(data.qpos[:2])))
                if goal is None:
                    status = "goal"
                    break
                goal_xy = maze.cell_to_xy(goal)
                validity = StateValidity(maze, goal_xy)
                nav.plan(data.qpos[:2], goal)
    finally:
        if own_env:
            env.close()
    return Episode(np.array(qpos), np.array(qvel), np.array(actions).reshape(-1, 8), np.array(targets).reshape(-1, 2),
                   np.array(goals).reshape(-1, 2), np.array(invalid, dtype=bool), status, reached)

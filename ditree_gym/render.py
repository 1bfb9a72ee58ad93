"""Offscreen videos (MuJoCo + imageio) and 2-D maze figures (matplotlib) of trajectories.

Videos are rendered by the gym environment itself (``render_mode="rgb_array"``); on a headless
machine MuJoCo needs ``MUJOCO_GL=egl``, which ``import ditree_gym`` sets when no display is
configured and the variable is unset. Figures draw the maze
from its map, in the style of the paper's: walls dark, start green, goal red with its success
radius, candidate trajectories thin in colour and a highlighted one bold.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

from ditree_gym._io import atomic_path
from ditree_gym.envs.scenarios import Scenario
from ditree_gym.params import CONTROL_DT

VIDEO_FPS = round(1 / CONTROL_DT)  # real time: one frame per env step


def render_snapshots(env, snapshots, every: int = 1) -> list[np.ndarray]:
    """RGB frames of a state sequence. ``env``: a DiTreeAntMazeEnv made with ``render_mode="rgb_array"``
    (wrappers allowed); ``snapshots``: (T, S) as from ``get_state`` or a propagation.

    The environment's state is restored afterwards.
    """
    base = env.unwrapped
    if base.render_mode != "rgb_array":
        raise ValueError(f"rendering frames needs render_mode='rgb_array', the environment has {base.render_mode!r}")
    snaps = np.asarray(snapshots, dtype=np.float64)
    if snaps.ndim != 2 or snaps.shape[1] != base.layout.size:
        raise ValueError(f"snapshots must have shape (T, {base.layout.size}), got {snaps.shape}")
    saved = base.get_snapshot()
    try:
        frames = []
        for s in snaps[:: max(1, int(every))]:
            base.set_snapshot(s)
            frames.append(base.render())
        return frames
    finally:
        base.set_snapshot(saved)


def write_video(path, frames: Iterable[np.ndarray], fps: float = VIDEO_FPS) -> Path:
    """Write RGB frames, each (H, W, 3) uint8, to an mp4 (H.264 via imageio-ffmpeg). Atomic: no partial file on failure."""
    import imageio.v2 as imageio

    path = Path(path)
    frames = list(frames)
    if not frames:
        raise ValueError("no frames to write")
    with atomic_path(path) as tmp:
        with imageio.get_writer(tmp, fps=fps, codec="libx264", quality=7, macro_block_size=8, format="FFMPEG") as writer:
            for frame in frames:
                writer.append_data(np.asarray(frame, dtype=np.uint8))
    return path


def write_rollout_video(path, scenario: "Scenario | str", snapshots, camera: str = "top", every: int = 1,
                        width: int = 480, height: int = 480) -> Path:
    """Render ``snapshots`` (T, S) of ``scenario`` with ``camera`` ("top" or "follow") into an mp4 at ``path``."""
    from ditree_gym.envs.ant_maze import DiTreeAntMazeEnv

    env = DiTreeAntMazeEnv(scenario, render_mode="rgb_array", camera=camera, width=width, height=height)
    try:
        env.reset(seed=0)
        return write_video(path, render_snapshots(env, snapshots, every), fps=VIDEO_FPS / max(1, int(every)))
    finally:
        env.close()


def write_actions_video(path, scenario: "Scenario | str", actions, camera: str = "top", every: int = 1,
                        width: int = 480, height: int = 480) -> Path:
    """Replay ``actions`` (T, 8) from the scenario's start in a fresh environment and write the mp4."""
    from ditree_gym.envs.planning import replay

    return write_rollout_video(path, scenario, replay(scenario, actions).snapshots, camera, every, width, height)


def plot_maze(ax, scenario: Scenario, show_cells: bool = False) -> None:
    """Draw ``scenario``'s walls, start (green) and goal (red, with the success radius) on a matplotlib ``ax``."""
    from matplotlib.patches import Circle, Rectangle

    from ditree_gym.params import SUCCESS_RADIUS

    maze = scenario.maze
    xmin, xmax, ymin, ymax = maze.extent
    s = maze.scale
    for r, c in np.argwhere(maze.walls):
        x0, y1 = xmin + c * s, ymax - r * s
        ax.add_patch(Rectangle((x0, y1 - s), s, s, facecolor="0.25", edgecolor="0.25", linewidth=0.3))
    if show_cells:
        for r, c in maze.free_cells():
            ax.text(*maze.cell_to_xy((r, c)), f"{r},{c}", ha="center", va="center", fontsize=5, color="0.6")
    ax.add_patch(Circle(tuple(scenario.goal_xy), SUCCESS_RADIUS, facecolor="tab:red", alpha=0.2, edgecolor="none"))
    ax.plot(*scenario.start_xy, "o", color="tab:green", markersize=9, label="start", zorder=5)
    ax.plot(*scenario.goal_xy, "*", color="tab:red", markersize=13, label="goal", zorder=5)
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def maze_figure(scenario: Scenario, ax=None, title_room: float = 0.4):
    """``(fig, ax)`` with the maze drawn: on ``ax`` if given, else on a new figure sized to the map
    (``title_room`` inches added for the title). A new figure uses the Agg backend unless one is set."""
    import matplotlib

    if ax is None:
        matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    if ax is None:
        h, w = scenario.maze.shape
        fig, ax = plt.subplots(figsize=(6, 6 * h / w + title_room))
    else:
        fig = ax.figure
    plot_maze(ax, scenario)
    return fig, ax


def save_figure(fig, path, dpi: int = 150, tight: bool = False) -> Path:
    """Write ``fig`` to ``path`` atomically, in the format its suffix names (png without one)."""
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format=path.suffix.lstrip(".") or "png", bbox_inches="tight" if tight else None)
    return path


def plot_trajectories(
    scenario: Scenario,
    trajectories: "Mapping[str, np.ndarray] | Sequence[np.ndarray]" = (),
    highlight: str | None = None,
    title: str | None = None,
    path=None,
    ax=None,
):
    """Figure of the maze with trajectories, each an (T, 2) xy array, maze units, world.

    ``trajectories``: a mapping label -> xy (labels go in the legend) or a sequence. The one
    named by ``highlight`` is drawn bold magenta on top (the paper draws its fused path so).
    With ``path`` the figure is saved (format from the suffix, atomically). Returns the Figure.
    """
    import matplotlib.pyplot as plt

    items = list(trajectories.items()) if isinstance(trajectories, Mapping) else [(f"path {i}", t) for i, t in enumerate(trajectories)]
    if highlight is not None and highlight not in dict(items):
        raise KeyError(f"highlight {highlight!r} is not one of the trajectories {[k for k, _ in items]}")
    fig, ax = maze_figure(scenario, ax)
    colours = plt.get_cmap("tab10")
    for i, (label, xy) in enumerate(items):
        xy = np.asarray(xy, dtype=float)
        if xy.ndim != 2 or xy.shape[1] != 2:
            raise ValueError(f"trajectory {label!r} must be an (T, 2) xy array, got shape {xy.shape}")
        if label == highlight:
            ax.plot(xy[:, 0], xy[:, 1], color="magenta", linewidth=2.6, label=label, zorder=4)
        else:
            ax.plot(xy[:, 0], xy[:, 1], color=colours(i % 10), linewidth=1.0, alpha=0.85, label=label, zorder=3)
    ax.set_title(title if title is not None else scenario.name)
    if items:
        ax.legend(loc="upper right", fontsize=7, framealpha=0.8)
    fig.tight_layout()
    if path is not None:
        save_figure(fig, path)
    return fig

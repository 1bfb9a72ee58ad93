"""Offscreen videos (MuJoCo + imageio) and 2-D maze figures (matplotlib) of trajectories.

Videos (:func:`write_plan_video`, :func:`write_hybrid_video`, :func:`write_comparison_video`;
``ditree-gym video`` from saved results) put a title line (scenario, agent, simulated time,
length so far) over the whole maze seen from straight above, with the trail drawn as it grows, the
start and goal region marked and the ant emphasised, beside a close view that follows the ant
from a fixed height. They are written as mp4 (H.264) or gif, by the path's suffix. Frames of the
environment's own cameras (``render_mode="rgb_array"``, ``camera="top"|"follow"``) come from
:func:`render_snapshots`. On a headless machine MuJoCo needs ``MUJOCO_GL=egl``, which ``import
ditree_gym`` sets when no display is configured and the variable is unset. Figures draw the maze
from its map, in the style of the paper's: walls dark, start green, goal red with its success
radius, candidate trajectories thin in colour and a highlighted one bold.

Every function that writes a video takes ``progress``, its progress bar (frames rendered so far, to
stderr): None (default) shows it when stderr is a terminal, True always, False never
(``ditree-gym ... --no-progress`` passes False).

Videos of another robot than the Ant (``robot=``, or a result's own robot for H-Graph videos): the
car's are drawn with numpy from straight above (:class:`TopViewTrajectoryRenderer`, the car
environment's top view: no MuJoCo, no follow view), in the maze as the car plans it (1 m cells),
its clock and real time its own (0.02 s a step); the Ant's are as they always were.
"""

from __future__ import annotations

import functools
import math
from pathlib import Path
from typing import Iterable, Iterator, Mapping, Sequence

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


def _with_progress(frames: Iterable[np.ndarray], total: int | None, desc: str,
                   progress: bool | None = None) -> Iterator[np.ndarray]:
    """``frames`` passed through, with a progress bar: ``progress`` None (a bar when stderr is a
    terminal, as tqdm's ``disable=None``), True (always) or False (none)."""
    from tqdm.auto import tqdm

    with tqdm(total=total, desc=desc, unit="frame", leave=False,
              disable=None if progress is None else not progress) as bar:
        for frame in frames:
            yield frame
            bar.update(1)


#: The video formats :func:`write_video` writes, by the output path's suffix.
VIDEO_SUFFIXES = (".mp4", ".gif")


def check_video_path(path) -> Path:
    """``path`` as a video file that can be written: suffix ``.mp4`` or ``.gif``, not a folder, in a
    folder that exists (or can be made) and can be written; else a ValueError naming the path and
    the problem. :func:`write_video` checks it before the first frame is rendered."""
    from ditree_gym._io import check_out_folder

    path = Path(path)
    if path.is_dir():
        raise ValueError(f"video output {str(path)!r} is a folder; name a file in it, e.g. {str(path / 'video.mp4')!r}")
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        problem = "has no suffix" if not path.suffix else f"has the suffix {path.suffix!r}, which is no video format"
        raise ValueError(f"video output {str(path)!r} {problem}: use {' or '.join(VIDEO_SUFFIXES)}")
    try:
        check_out_folder(path.parent, "folder")
    except ValueError as err:
        raise ValueError(f"video output {str(path)!r}: {err}") from None
    return path


def write_video(path, frames: Iterable[np.ndarray], fps: float = VIDEO_FPS, *, total: int | None = None,
                progress: bool | None = None) -> Path:
    """Write RGB frames, each (H, W, 3) uint8, to ``path``: an mp4 (H.264 via imageio-ffmpeg, frames
    streamed, sides padded to multiples of 8) or, for a ``.gif`` suffix, an animated gif (looping).
    Atomic: no partial file on failure. A progress bar counts the frames (of ``total``, if given;
    ``progress``: None, a bar when stderr is a terminal; True, always; False, none). A path
    :func:`check_video_path` refuses is refused before any frame is rendered."""
    import imageio.v2 as imageio

    path = check_video_path(path)
    it = iter(_with_progress(frames, total, f"video {path.name}", progress))
    first = next(it, None)
    if first is None:
        raise ValueError("no frames to write")
    with atomic_path(path) as tmp:
        if path.suffix.lower() == ".gif":
            import imageio.v3 as iio

            stack = np.stack([np.asarray(first, dtype=np.uint8)] + [np.asarray(f, dtype=np.uint8) for f in it])
            iio.imwrite(tmp, stack, extension=".gif", plugin="pillow", duration=1000.0 / fps, loop=0)
        else:
            with imageio.get_writer(tmp, fps=fps, codec="libx264", quality=7, macro_block_size=8, format="FFMPEG",
                                    pixelformat="yuv420p") as writer:
                writer.append_data(_pad_to(np.asarray(first, dtype=np.uint8)))
                for frame in it:
                    writer.append_data(_pad_to(np.asarray(frame, dtype=np.uint8)))
    return path


def write_rollout_video(path, scenario: "Scenario | str", snapshots, camera: str = "overview", every: int = 1,
                        width: int = 480, height: int = 480, agent: str | None = None, *,
                        progress: bool | None = None, robot=None) -> Path:
    """Render ``snapshots`` (T, S) of ``scenario`` into a video at ``path`` (.mp4 or .gif).

    ``camera="overview"`` (default): :func:`write_plan_video`'s frames (whole maze with trail and
    marked ant beside the follow view, title line with ``agent``), ``height`` px per view (``width``
    is then unused). ``"top"`` or ``"follow"``: the environment's own camera, ``width`` x ``height``
    (the Ant's only). ``progress``: the progress bar, as :func:`write_video`'s. ``robot``: whose
    states they are (:func:`video_robot`; None: the Ant's).
    """
    if camera == "overview":
        return write_plan_video(path, scenario, snapshots, agent=agent, every=every, height=height, progress=progress,
                                robot=robot)
    if video_robot(scenario, robot) is not None:
        raise ValueError(f"camera {camera!r} is the Ant environment's; another robot's video has the overview only")
    from ditree_gym.envs.ant_maze import DiTreeAntMazeEnv

    snaps = np.asarray(snapshots, dtype=np.float64)
    env = DiTreeAntMazeEnv(scenario, render_mode="rgb_array", camera=camera, width=width, height=height)
    try:
        env.reset(seed=0)
        if snaps.ndim != 2 or snaps.shape[1] != env.layout.size:
            raise ValueError(f"snapshots must have shape (T, {env.layout.size}), got {snaps.shape}")
        shown = snaps[:: max(1, int(every))]

        def frames():  # rendered one at a time, as the video is written (memory stays flat)
            for s in shown:
                env.set_snapshot(s)
                yield env.render()

        return write_video(path, frames(), fps=VIDEO_FPS / max(1, int(every)), total=len(shown), progress=progress)
    finally:
        env.close()


def write_actions_video(path, scenario: "Scenario | str", actions, camera: str = "overview", every: int = 1,
                        width: int = 480, height: int = 480, *, progress: bool | None = None) -> Path:
    """Replay ``actions`` (T, 8) from the scenario's start in a fresh environment and write the video."""
    from ditree_gym.envs.planning import replay

    return write_rollout_video(path, scenario, replay(scenario, actions).snapshots, camera, every, width, height,
                               progress=progress)


def plot_maze(ax, scenario: Scenario, show_cells: bool = False, *, success_radius: float | None = None) -> None:
    """Draw ``scenario``'s walls, start (green) and goal (red, with the success radius) on a matplotlib ``ax``.

    ``success_radius``: the goal region's radius in the scenario's units (None: the Ant's ``SUCCESS_RADIUS``;
    the car's is ``CarRobot.success_radius``, 0.5 m)."""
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
    radius = SUCCESS_RADIUS if success_radius is None else success_radius
    ax.add_patch(Circle(tuple(scenario.goal_xy), radius, facecolor="tab:red", alpha=0.2, edgecolor="none"))
    ax.plot(*scenario.start_xy, "o", color="tab:green", markersize=9, label="start", zorder=5)
    ax.plot(*scenario.goal_xy, "*", color="tab:red", markersize=13, label="goal", zorder=5)
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def maze_figure(scenario: Scenario, ax=None, title_room: float = 0.4, *, success_radius: float | None = None):
    """``(fig, ax)`` with the maze drawn: on ``ax`` if given, else on a new figure sized to the map
    (``title_room`` inches added for the title). When pyplot is not loaded yet and no backend is
    asked for (``MPLBACKEND``), a new figure uses the Agg backend (headless scripts); a notebook's
    or an application's backend is left alone."""
    import os
    import sys

    import matplotlib

    if ax is None and "matplotlib.pyplot" not in sys.modules and not os.environ.get("MPLBACKEND"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if ax is None:
        h, w = scenario.maze.shape
        fig, ax = plt.subplots(figsize=(6, 6 * h / w + title_room))
    else:
        fig = ax.figure
    plot_maze(ax, scenario, success_radius=success_radius)
    return fig, ax


# Colours a png figure is reduced to. Maze figures are flat colours and thin antialiased lines, so a
# 256-entry palette looks the same and is about a third of the size of matplotlib's RGBA output;
# that is what keeps the study's committed figures (one per pool) inside its 20 MB for results/.
PNG_PALETTE_COLOURS = 256


def save_figure(fig, path, dpi: int = 150, tight: bool = False) -> Path:
    """Write ``fig`` to ``path`` atomically, in the format its suffix names (png without one).

    A png is written with a palette of ``PNG_PALETTE_COLOURS`` colours (see there why)."""
    import io

    path = Path(path)
    fmt = path.suffix.lstrip(".").lower() or "png"
    bbox = "tight" if tight else None
    with atomic_path(path) as tmp:
        if fmt != "png":
            fig.savefig(tmp, dpi=dpi, format=fmt, bbox_inches=bbox)
        else:
            from PIL import Image

            buffer = io.BytesIO()
            fig.savefig(buffer, dpi=dpi, format="png", bbox_inches=bbox)
            buffer.seek(0)
            with Image.open(buffer) as image:
                paletted = image.convert("RGB").quantize(PNG_PALETTE_COLOURS, method=Image.Quantize.MEDIANCUT)
            paletted.save(tmp, format="png", optimize=True)
    return path


def plot_trajectories(
    scenario: Scenario,
    trajectories: "Mapping[str, np.ndarray] | Sequence[np.ndarray]" = (),
    highlight: str | None = None,
    title: str | None = None,
    path=None,
    ax=None,
    *,
    success_radius: float | None = None,
):
    """Figure of the maze with trajectories, each an (T, 2) xy array, maze units, world.

    ``trajectories``: a mapping label -> xy (labels go in the legend) or a sequence. The one
    named by ``highlight`` is drawn bold magenta on top (the paper draws its fused path so).
    With ``path`` the figure is saved (format from the suffix, atomically). ``success_radius``: as
    :func:`plot_maze`'s (None: the Ant's). Returns the Figure.
    """
    import matplotlib.pyplot as plt

    items = list(trajectories.items()) if isinstance(trajectories, Mapping) else [(f"path {i}", t) for i, t in enumerate(trajectories)]
    if highlight is not None and highlight not in dict(items):
        raise KeyError(f"highlight {highlight!r} is not one of the trajectories {[k for k, _ in items]}")
    fig, ax = maze_figure(scenario, ax, success_radius=success_radius)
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


# ----- videos ------------------------------------------------------------------------------------
# A video frame is a title line over two views rendered by MuJoCo from the scenario's own model:
# the whole maze from straight above (orthographic, so walls are flat squares and nothing hides the
# floor) and a close view that follows the ant from a fixed height, also from straight above, so a
# wall never stands between camera and ant. Drawn into both scenes as MuJoCo geoms: the executed
# trail as it grows, the start (green) and the goal's success region (red), a marker disk under the
# ant, and for H-Graph videos the candidates (faint), the fused route (bold) and its bridges. The
# render model is a copy of the environment's with a flat floor (the checker texture aliases at
# video resolution), dark walls, a bright ant, and no shadows or reflections (a 5x speed-up on a
# software renderer).

#: Height of the whole-maze and follow views in pixels (the title line comes on top).
VIDEO_HEIGHT = 480
#: Side of the square region the follow view shows, maze units (3 cells).
FOLLOW_EXTENT = 12.0
#: Default frame stride: render every n-th state (the video then plays n x real time). Chosen from
#: the measured rendering speed so that a typical plan (700-1500 states) renders in under 30 s on
#: the project's 2-core machine; see README, "Rendering".
VIDEO_EVERY = 8
#: Height of each panel of a comparison video.
COMPARE_HEIGHT = 360
TITLE_HEIGHT = 30

FLOOR_RGBA = (0.93, 0.93, 0.90, 1.0)
WALL_RGBA = (0.33, 0.35, 0.40, 1.0)
ANT_RGBA = (1.0, 0.42, 0.0, 1.0)            # vivid orange: nothing else in the frame has it
MARKER_RGBA = (1.0, 0.42, 0.0, 1.0)         # the whole-maze view's disk under the ant, same hue
MARKER_RING_RGBA = (0.0, 0.0, 0.0, 1.0)     # ... ringed in black
FOLLOW_DISK_RGBA = (1.0, 0.55, 0.1, 0.22)   # the follow view's collision disk, faint
TRAIL_RGBA = (0.05, 0.30, 0.95, 1.0)        # the executed trail, blue
START_RGBA = (0.10, 0.70, 0.20, 0.85)
GOAL_RGBA = (0.90, 0.10, 0.10, 0.35)
FUSED_RGBA = (0.96, 0.62, 0.96, 1.0)        # the whole fused route, bold and light, under the trail
HGRAPH_TRAIL_RGBA = (0.55, 0.0, 0.55, 1.0)  # the fused trajectory walked so far
BRIDGE_AHEAD_RGBA = (0.90, 0.10, 0.10, 0.45)
BRIDGE_PASSED_RGBA = (0.95, 0.05, 0.05, 1.0)
CANDIDATE_FAINT = 0.45                      # candidates: their colour, this much toward the floor's


@functools.lru_cache(maxsize=8)
def _font(size: int):
    """A TrueType font of ``size`` px (matplotlib's DejaVu Sans, always installed with it)."""
    from matplotlib import font_manager
    from PIL import ImageFont

    return ImageFont.truetype(font_manager.findfont(font_manager.FontProperties(family="DejaVu Sans")), size)


def _draw_text(image: np.ndarray, text: str, height: int, size: int | None = None,
               fill=(255, 255, 255), background=(30, 30, 34)) -> np.ndarray:
    """``image`` with a bar of ``height`` px on top holding ``text`` (one line, cut to fit)."""
    from PIL import Image, ImageDraw

    bar = Image.new("RGB", (image.shape[1], height), background)
    draw = ImageDraw.Draw(bar)
    font = _font(size or max(10, int(height * 0.55)))
    while len(text) > 4 and draw.textlength(text, font=font) > image.shape[1] - 12:
        text = text[:-4] + "..."
    draw.text((6, height / 2), text, font=font, fill=fill, anchor="lm")
    return np.concatenate([np.asarray(bar), image], axis=0)


def _pad_to(image: np.ndarray, multiple: int = 8, colour=(30, 30, 34)) -> np.ndarray:
    """``image`` padded at the bottom and right to sides that are multiples of ``multiple`` (H.264 blocks)."""
    h, w = image.shape[:2]
    H, W = -(-h // multiple) * multiple, -(-w // multiple) * multiple
    if (H, W) == (h, w):
        return image
    out = np.empty((H, W, 3), np.uint8)
    out[:] = colour
    out[:h, :w] = image
    return out


def cumulative_length(xy) -> np.ndarray:
    """(T,) path length from the first state to each state (units)."""
    xy = np.asarray(xy, dtype=float)
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))]) if len(xy) else np.zeros(0)


def _decimate(xy: np.ndarray, step: float) -> np.ndarray:
    """The points of ``xy`` at least ``step`` apart along the path (first and last kept): a trail
    drawn from them looks the same at video resolution with far fewer geoms."""
    xy = np.asarray(xy, dtype=float)
    if len(xy) < 3:
        return xy
    s = cumulative_length(xy)
    keep = np.unique(np.searchsorted(s, np.arange(0.0, s[-1], step)))
    keep = np.union1d(keep, [len(xy) - 1])
    return xy[keep]


class _View:
    """One MuJoCo camera onto the render model: a mujoco.Renderer, its camera, and a pixel scale."""

    def __init__(self, model, width: int, height: int, orthographic: bool, extent: float, max_geom: int):
        import mujoco

        self.width, self.height, self.orthographic, self.extent = int(width), int(height), orthographic, float(extent)
        # The offscreen buffer must hold the view (the env's model allows 640 x 480).
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), self.width)
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), self.height)
        self.renderer = mujoco.Renderer(model, self.height, self.width, max_geom=max_geom)
        self.cam = mujoco.MjvCamera()
        self.cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.cam.elevation, self.cam.azimuth = -90.0, 90.0  # straight down, x to the right, y up
        self.cam.orthographic = int(orthographic)
        fovy = math.radians(float(model.vis.global_.fovy))
        # Orthographic: the model's fovy is the vertical extent in units; perspective: the fixed
        # height that shows ``extent`` units across the shorter side at the floor.
        self.cam.distance = 200.0 if orthographic else (extent / 2) / math.tan(fovy / 2) * max(1.0, self.height / self.width)
        self.px_per_unit = self.height / (float(model.vis.global_.fovy) if orthographic else
                                          2 * self.cam.distance * math.tan(fovy / 2))

    def aim(self, x: float, y: float) -> None:
        self.cam.lookat[:] = (x, y, 0.0)

    def update(self, data) -> None:
        import mujoco

        self.renderer.update_scene(data, camera=self.cam)
        flags = self.renderer.scene.flags
        for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION, mujoco.mjtRndFlag.mjRND_SKYBOX,
                     mujoco.mjtRndFlag.mjRND_FOG, mujoco.mjtRndFlag.mjRND_HAZE):
            flags[flag] = 0

    def project(self, points) -> np.ndarray:
        """(..., 3) world points -> (..., 2) (column, row) pixel coordinates in this view."""
        p = np.asarray(points, dtype=float)
        look = np.asarray(self.cam.lookat, dtype=float)
        if self.orthographic:
            scale = np.full(p.shape[:-1], self.px_per_unit)
        else:  # pinhole straight down from height ``distance`` above the look-at point
            scale = self.px_per_unit * self.cam.distance / (self.cam.distance - (p[..., 2] - look[2]))
        col = self.width / 2 + (p[..., 0] - look[0]) * scale
        row = self.height / 2 - (p[..., 1] - look[1]) * scale
        return np.stack([col, row], axis=-1)

    # -- geoms added to the scene after update() --
    def _geom(self):
        scene = self.renderer.scene
        if scene.ngeom >= scene.maxgeom:
            return None
        g = scene.geoms[scene.ngeom]
        scene.ngeom += 1
        return g

    def disk(self, xy, radius: float, rgba, z: float = 0.02, thickness: float = 0.01) -> None:
        import mujoco

        g = self._geom()
        if g is None:
            return
        mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_CYLINDER, np.array([radius, thickness / 2, 0.0]),
                            np.array([xy[0], xy[1], z]), np.eye(3).ravel(), np.asarray(rgba, np.float32))

    def polyline(self, xy, radius: float, rgba, z: float = 0.05) -> None:
        """A flat ribbon ``2 * radius`` wide along (n, 2) ``xy``, its top at height ``z``: one thin box
        per segment, lengthened by ``radius`` at each end so that turns show no gaps. (Round
        capsules would stand ``radius`` tall and bury the layers drawn above them.)"""
        import mujoco

        xy = np.asarray(xy, dtype=float)
        if len(xy) < 2:
            return
        rgba = np.asarray(rgba, np.float32)
        # Only the segments that can show: an end within the view (plus a margin).
        half = np.array([self.width, self.height]) / 2 / self.px_per_unit + 1.0
        inside = np.all(np.abs(xy - np.asarray(self.cam.lookat[:2])) <= half, axis=1)
        keep = inside[:-1] | inside[1:]
        a, b = xy[:-1][keep], xy[1:][keep]
        d = b - a
        n = np.linalg.norm(d, axis=1)
        ok = n > 1e-9
        a, b, d, n = a[ok], b[ok], d[ok], n[ok]
        c, si = d[:, 0] / n, d[:, 1] / n
        thick = 0.004
        for k in range(len(a)):
            g = self._geom()
            if g is None:
                return
            mat = np.array([c[k], -si[k], 0.0, si[k], c[k], 0.0, 0.0, 0.0, 1.0])
            pos = np.array([(a[k, 0] + b[k, 0]) / 2, (a[k, 1] + b[k, 1]) / 2, z - thick])
            mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_BOX, np.array([n[k] / 2 + radius, radius, thick]), pos, mat, rgba)

    def render(self) -> np.ndarray:
        return self.renderer.render()

    def close(self) -> None:
        self.renderer.close()


def _render_model(env, fovy: float | None):
    """A copy of ``env``'s model restyled for video: flat floor, dark walls, bright ant, goal site hidden."""
    import copy

    import mujoco

    model = copy.deepcopy(env.model)
    ant = np.asarray(model.body_rootid)[np.asarray(model.geom_bodyid)] != 0  # geoms of the ant's body tree
    for i in range(model.ngeom):
        if ant[i]:
            model.geom_matid[i], model.geom_rgba[i] = -1, ANT_RGBA
        elif model.geom_type[i] == mujoco.mjtGeom.mjGEOM_PLANE:
            model.geom_matid[i], model.geom_rgba[i] = -1, FLOOR_RGBA
        else:
            model.geom_matid[i], model.geom_rgba[i] = -1, WALL_RGBA
    model.site_rgba[:, 3] = 0.0  # the env's own goal marker: ours is drawn instead
    model.vis.global_.ipd = 0.0  # mono rendering from the camera itself (no eye offset)
    for i in np.flatnonzero(np.asarray(model.geom_type) == mujoco.mjtGeom.mjGEOM_PLANE):
        model.geom_size[i, :2] = 0.0  # an infinite floor: the env's stops short of some maps' outer cells
    # One light from above and a soft headlight, no specular highlights: top faces come out at
    # their own colours (the env's lights add up to 1.5 and wash the colours out).
    model.light_diffuse[:] = 0.45
    model.light_ambient[:] = 0.0
    model.light_specular[:] = 0.0
    model.vis.headlight.ambient[:] = 0.4
    model.vis.headlight.diffuse[:] = 0.2
    model.vis.headlight.specular[:] = 0.0
    # Software rendering (no GPU) spends most of a frame on 4x multisampling and finely tessellated
    # capsules: 2x and 16 slices render about 2.5x faster and look the same at video size.
    model.vis.quality.offsamples = 2
    model.vis.quality.numslices = 16
    model.vis.quality.numstacks = 8
    if fovy is not None:
        model.vis.global_.fovy = fovy
    return model


class TrajectoryRenderer:
    """Renders video frames of one scenario: a title line over the whole-maze view and (with
    ``follow``) the close follow view beside it.

    ``scenario``: a Scenario, a benchmark name, or a DiTreeAntMazeEnv (wrappers allowed; a custom
    maze's env). ``height``: pixels of each view; the whole-maze view's width follows the map's
    aspect. ``follow_extent``: units across the follow view. Use as a context manager or call
    :meth:`close`.

    :meth:`frame` draws one state; ``trail`` is the xy walked so far. Overlays that stay for a
    whole video (candidates, a fused route, bridges) are given by :meth:`frame`'s ``layers``.
    :meth:`project` maps world points to pixels of a frame (the visibility test uses it).
    ``dt`` (simulated seconds per state) and :meth:`xy` (the workspace position of states) are the
    Ant's, as :class:`TopViewTrajectoryRenderer`'s are the car's.
    """

    dt = CONTROL_DT

    @staticmethod
    def xy(snapshots) -> np.ndarray:
        """Torso xy (..., 2) of Ant snapshots (..., S), maze units."""
        from ditree_gym.envs.dynamics import snapshot_xy

        return snapshot_xy(snapshots)

    def __init__(self, scenario, height: int = VIDEO_HEIGHT, follow: bool = True,
                 follow_extent: float = FOLLOW_EXTENT, title_height: int = TITLE_HEIGHT, max_geom: int = 20000):
        from ditree_gym.envs.ant_maze import DiTreeAntMazeEnv

        if hasattr(scenario, "unwrapped") and isinstance(scenario.unwrapped, DiTreeAntMazeEnv):
            scenario = scenario.unwrapped.scenario
        self._env = DiTreeAntMazeEnv(scenario)
        self._env.reset(seed=0)
        self.scenario = self._env.scenario
        xmin, xmax, ymin, ymax = self.scenario.maze.extent
        self.centre = ((xmin + xmax) / 2, (ymin + ymax) / 2)
        span_y = 1.04 * (ymax - ymin)
        height = int(height)
        width = int(round(height * (xmax - xmin) / (ymax - ymin) / 2)) * 2
        width = max(width, height // 2)
        span_y = max(span_y, 1.04 * (xmax - xmin) * height / width)
        self.title_height = int(title_height)
        self.maze = _View(_render_model(self._env, span_y), width, height, True, span_y, max_geom)
        self.maze.aim(*self.centre)
        self.follow = None
        if follow:
            self.follow = _View(_render_model(self._env, None), height, height, False, follow_extent, max_geom)
        self.gap = 4 if follow else 0
        # Sizes in units that come out at a fixed number of pixels in each view.
        self._px = {"maze": 1.0 / self.maze.px_per_unit, "follow": 1.0 / self.follow.px_per_unit if follow else 0.0}

    # ----- geometry of a frame -----------------------------------------------------------------
    @property
    def frame_shape(self) -> tuple[int, int]:
        """(rows, cols) of :meth:`frame`'s images, before padding."""
        w = self.maze.width + (self.gap + self.follow.width if self.follow else 0)
        return self.title_height + self.maze.height, w

    def project(self, xyz, view: str = "maze") -> np.ndarray:
        """(..., 3) world points -> (..., 2) (column, row) pixels in a frame of :meth:`frame`
        (``view`` "maze" or "follow"; the follow view as aimed by the last frame drawn)."""
        v = self.maze if view == "maze" else self.follow
        if v is None:
            raise ValueError("this renderer has no follow view")
        pix = v.project(xyz)
        offset = np.array([0.0 if view == "maze" else self.maze.width + self.gap, self.title_height])
        return pix + offset

    def marker_radius(self, view: str = "maze") -> float:
        """Radius (units) of the disk under the ant: the collision disk, and at least 10 px in the view."""
        from ditree_gym.params import COLLISION_RADIUS

        return max(COLLISION_RADIUS, 10 * self._px[view])

    # ----- drawing -------------------------------------------------------------------------------
    def _decorate(self, view: _View, name: str, trail, torso_xy, layers, trail_rgba) -> None:
        from ditree_gym.params import SUCCESS_RADIUS

        px = self._px[name]
        sc = self.scenario
        view.disk(sc.goal_xy, SUCCESS_RADIUS, GOAL_RGBA, z=0.01)
        view.disk(sc.goal_xy, max(0.25, 3 * px), (0.85, 0.05, 0.05, 1.0), z=0.065)
        view.disk(sc.start_xy, max(0.6, 5 * px), START_RGBA, z=0.066)
        for layer in layers:
            kind = layer[0]
            if kind == "path":  # ("path", xy, rgba, width_px)
                _, xy, rgba, width_px = layer
                view.polyline(_decimate(xy, max(2.5 * px, 0.2)), max(0.03, width_px * px / 2), rgba, z=0.03)
            elif kind == "dot":  # ("dot", xy, rgba, radius_px)
                _, xy, rgba, radius_px = layer
                view.disk(xy, max(0.15, radius_px * px), rgba, z=0.06)
        if trail is not None and len(trail) > 1:
            view.polyline(_decimate(trail, max(2.0 * px, 0.15)), max(0.06, 1.8 * px), trail_rgba, z=0.05)
        if name == "maze":  # the ant is a few pixels here: an opaque ringed disk under it
            r = self.marker_radius(name)
            view.disk(torso_xy, r + 2.5 * px, MARKER_RING_RGBA, z=0.07)
            view.disk(torso_xy, r, MARKER_RGBA, z=0.09)
        else:  # close up: the collision disk, faint, so the ant itself stands out
            view.disk(torso_xy, self.marker_radius(name), FOLLOW_DISK_RGBA, z=0.04)

    def frame(self, snapshot, trail=None, title: str = "", layers=(), trail_rgba=TRAIL_RGBA,
              follow_layers=None) -> np.ndarray:
        """(H, W, 3) uint8: the title line over the maze view (and the follow view) of state
        ``snapshot``, with ``trail`` ((n, 2) xy walked so far) drawn in ``trail_rgba``.

        ``layers``: overlays, each ``("path", xy, rgba, width_px)`` or ``("dot", xy, rgba, radius_px)``,
        drawn under the trail in both views (``follow_layers`` overrides them in the follow view).
        """
        self._env.set_snapshot(np.asarray(snapshot, dtype=np.float64))
        data = self._env.data
        torso = np.array(data.qpos[:2], dtype=float)
        self.maze.update(data)
        self._decorate(self.maze, "maze", trail, torso, layers, trail_rgba)
        image = self.maze.render()
        if self.follow is not None:
            self.follow.aim(*torso)
            self.follow.update(data)
            self._decorate(self.follow, "follow", trail, torso, layers if follow_layers is None else follow_layers,
                           trail_rgba)
            right = self.follow.render()
            gap = np.full((image.shape[0], self.gap, 3), 30, np.uint8)
            image = np.concatenate([image, gap, right], axis=1)
        return _draw_text(image, title, self.title_height) if self.title_height else image

    def close(self) -> None:
        self.maze.close()
        if self.follow is not None:
            self.follow.close()
        self._env.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _rgb8(rgba) -> tuple[int, int, int]:
    """An RGBA of floats in [0, 1] as the (r, g, b) of 0-255 a numpy-drawn frame takes: a translucent
    colour (the bridges ahead) mixed with the floor's by its alpha, as it shows over the floor."""
    alpha = float(rgba[3]) if len(rgba) > 3 else 1.0
    return tuple(int(round(255 * (alpha * float(c) + (1 - alpha) * f))) for c, f in zip(rgba[:3], FLOOR_RGBA[:3]))


class TopViewTrajectoryRenderer:
    """The car's video frames: a title line over the whole maze from straight above, drawn with numpy by
    the car environment's :class:`~ditree_gym.envs.car_maze.TopViewRenderer` (walls, the goal region of
    the car's success radius, the start, the car's outline and heading): :class:`TrajectoryRenderer`'s
    interface (:meth:`frame`, ``frame_shape``, ``scenario``, ``dt``, :meth:`xy`, a context manager),
    without MuJoCo and without a follow view (the car's 0.35 m outline is 28 px long in Narrow at
    480 px, 5 px in the 31-cell mazes: the trail and the heading line show where it goes).

    ``robot``: the live car robot (:func:`video_robot`): its scenario (1 m cells), success radius,
    control step (``dt``, s per state) and state layout. ``height``: pixels of the view; its width
    follows the map's aspect, as the Ant's whole-maze view's does.
    """

    def __init__(self, robot, height: int = VIDEO_HEIGHT, title_height: int = TITLE_HEIGHT):
        from ditree_gym.envs.car_maze import TopViewRenderer

        self.robot, self.scenario, self.dt = robot, robot.scenario, float(robot.control_dt)
        xmin, xmax, ymin, ymax = self.scenario.maze.extent
        height = int(height)
        width = max(int(round(height * (xmax - xmin) / (ymax - ymin) / 2)) * 2, height // 2)
        self.view = TopViewRenderer(self.scenario, width, height, robot.success_radius)
        self.title_height = int(title_height)

    def xy(self, snapshots) -> np.ndarray:
        """Centre xy (..., 2) of car states (..., 6), m."""
        return self.robot.xy(snapshots)

    @property
    def frame_shape(self) -> tuple[int, int]:
        """(rows, cols) of :meth:`frame`'s images, before padding."""
        return self.title_height + self.view.height, self.view.width

    def frame(self, snapshot, trail=None, title: str = "", layers=(), trail_rgba=TRAIL_RGBA,
              follow_layers=None) -> np.ndarray:
        """(H, W, 3) uint8: the title line over the maze with ``layers`` (as :meth:`TrajectoryRenderer.frame`'s,
        widths and radii in pixels), ``trail`` ((n, 2) xy, m) in ``trail_rgba`` and the car of state
        ``snapshot`` (6,). ``follow_layers`` is not used (there is no follow view)."""
        drawn = [(kind, xy, _rgb8(rgba), size) for kind, xy, rgba, size in layers]
        image = self.view.frame(np.asarray(snapshot, dtype=np.float64), trail, trail_colour=_rgb8(trail_rgba),
                                layers=drawn)
        return _draw_text(image, title, self.title_height) if self.title_height else image

    def close(self) -> None:
        pass  # numpy arrays only: nothing to free

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def video_robot(scenario, robot=None):
    """The live robot whose states a video of ``scenario`` draws: None for the Ant (``robot`` None,
    the Ant's spec or name: the MuJoCo views of :class:`TrajectoryRenderer`, as always), else the
    :class:`~ditree_gym.robots.base.Robot` of ``robot`` (a live one, returned as it is; a spec, a
    name or a saved run's ``params["robot"]``) in ``scenario`` as that robot plans it (the car's: 1 m cells)."""
    from ditree_gym.robots.base import DEFAULT_ROBOT, Robot, as_robot, robot_spec

    if isinstance(robot, Robot):
        return None if robot.spec.name == DEFAULT_ROBOT else robot
    if robot is None or robot_spec(robot).name == DEFAULT_ROBOT:
        return None
    if hasattr(scenario, "unwrapped"):  # an environment: its scenario
        scenario = scenario.unwrapped.scenario
    return as_robot(scenario, robot)


def video_fps(robot=None) -> float:
    """Frames per second of a video at real time, one frame per control step of ``robot`` (a live
    robot, ``1 / robot.control_dt``: the car's 50, the Ant's 20), or ``VIDEO_FPS`` (the Ant's) for None."""
    return VIDEO_FPS if robot is None else round(1 / float(robot.control_dt))


def trajectory_renderer(scenario, robot=None, *, height: int = VIDEO_HEIGHT, follow: bool = True,
                        title_height: int = TITLE_HEIGHT):
    """The renderer of ``robot``'s video frames in ``scenario`` (:func:`video_robot`): the Ant's
    :class:`TrajectoryRenderer` (MuJoCo, ``follow`` view beside the maze) for None, the car's
    :class:`TopViewTrajectoryRenderer` (numpy, the whole maze only); a ValueError for a robot
    without one."""
    live = video_robot(scenario, robot)
    if live is None:
        return TrajectoryRenderer(scenario, height=height, follow=follow, title_height=title_height)
    if live.spec.name != "car":
        raise ValueError(f"no video renderer for robot {live.spec.name!r}: videos draw the Ant (MuJoCo) and the car "
                         f"(its top view)")
    return TopViewTrajectoryRenderer(live, height=height, title_height=title_height)


def _frame_indices(n_states: int, every: int) -> np.ndarray:
    """States shown: every ``every``-th from the first, and always the last."""
    idx = np.arange(0, n_states, max(1, int(every)))
    return idx if idx[-1] == n_states - 1 else np.append(idx, n_states - 1)


def frame_count(n_states: int, every: int) -> int:
    """How many frames a video of ``n_states`` states shows at stride ``every`` (the last state always)."""
    return len(_frame_indices(n_states, every)) if n_states > 0 else 0


def _clock(i: int, dt: float = CONTROL_DT) -> float:
    return i * dt


def _title(scenario_name: str, agent: str | None, i: int, length_so_far: float, total: float | None = None,
           extra: str = "", dt: float = CONTROL_DT) -> str:
    parts = [scenario_name] + ([agent] if agent else []) + [f"t {_clock(i, dt):5.2f} s",
             f"length {length_so_far:6.2f}" + (f" / {total:.2f}" if total is not None else "")]
    return "  |  ".join(parts) + (f"  |  {extra}" if extra else "")


def plan_frames(scenario, snapshots, agent: str | None = None, every: int = VIDEO_EVERY, height: int = VIDEO_HEIGHT,
                follow: bool = True, layers=(), trail_rgba=TRAIL_RGBA, extra=None, *, robot=None) -> Iterator[np.ndarray]:
    """Frames of the video of one trajectory, generated one at a time (memory stays flat).

    ``snapshots``: (T, S) states of ``robot`` (:func:`video_robot`; None: the Ant). ``every``:
    render every n-th state (and the last). ``extra``: a function ``i -> (str, layers)`` adding
    text to the title and overlays for state ``i``.
    """
    snaps = np.asarray(snapshots, dtype=np.float64)
    with trajectory_renderer(scenario, robot, height=height, follow=follow) as r:
        xy = r.xy(snaps)
        s = cumulative_length(xy)
        for i in _frame_indices(len(snaps), every):
            text, more = extra(i) if extra is not None else ("", ())
            text = "  |  ".join(t for t in (f"{max(1, int(every))}x real time", text) if t)
            yield r.frame(snaps[i], xy[: i + 1], _title(r.scenario.name, agent, i, s[i], s[-1], text, dt=r.dt),
                          layers=list(layers) + list(more), trail_rgba=trail_rgba)


def write_plan_video(path, scenario, snapshots, agent: str | None = None, every: int = VIDEO_EVERY,
                     height: int = VIDEO_HEIGHT, follow: bool = True, *, progress: bool | None = None,
                     robot=None) -> Path:
    """The video of one trajectory (``snapshots`` (T, S) of ``robot``, :func:`video_robot`; None: the
    Ant) at ``path`` (.mp4 or .gif): whole maze with the growing trail beside the follow view (the
    car: the whole maze only), title with scenario, ``agent``, time and length. Plays ``every`` x
    real time. ``progress``: the progress bar, as :func:`write_video`'s."""
    robot = video_robot(scenario, robot)
    return write_video(path, plan_frames(scenario, snapshots, agent, every, height, follow, robot=robot),
                       fps=video_fps(robot), total=len(_frame_indices(len(snapshots), every)), progress=progress)


def bridge_steps(route) -> list[int]:
    """Indices, in the fused trajectory, of the states where it crosses each bridge (from a
    HybridResult's ``route``: each segment's executed ``steps``)."""
    out, total = [], 0
    for seg in list(route)[:-1]:
        if "steps" not in seg:
            return []
        total += int(seg["steps"])
        out.append(total)
    return out


def _faint(rgb, amount: float = CANDIDATE_FAINT) -> tuple:
    return tuple(amount * np.asarray(FLOOR_RGBA[:3]) + (1 - amount) * np.asarray(rgb[:3]))


def hybrid_frames(scenario, result, candidates=(), agent: str = "H-Graph", every: int = VIDEO_EVERY,
                  height: int = VIDEO_HEIGHT, follow: bool = True) -> Iterator[np.ndarray]:
    """Frames of an H-Graph video: ``candidates`` ((n, 2) xy each, or a label -> xy mapping) faint,
    the fused route bold, the ant (``result``'s robot: the car too) walking ``result``'s replayed
    trajectory, each bridge marked (hollow ahead, solid once passed)."""
    import matplotlib.pyplot as plt

    paths = list(candidates.values()) if isinstance(candidates, Mapping) else list(candidates)
    cmap = plt.get_cmap("tab10")
    # Faint: each candidate's colour mixed with the floor's (opaque, so overlapping capsules leave no dots).
    layers = [("path", np.asarray(p, dtype=float), (*_faint(cmap(k % 10)[:3]), 1.0), 2.0)
              for k, p in enumerate(paths) if p is not None]
    xy = result.xy  # the states' workspace position, as its robot lays them out
    layers.append(("path", xy, FUSED_RGBA, 7.0))
    marks = [] if result.fallback else [i for i in bridge_steps(result.route) if i < len(xy)]

    def extra(i):
        passed = sum(m <= i for m in marks)
        dots = [("dot", xy[m], BRIDGE_PASSED_RGBA if m <= i else BRIDGE_AHEAD_RGBA, 7 if m <= i else 5) for m in marks]
        if result.fallback:
            return "fallback: the best candidate", dots
        return f"bridges passed {passed}/{len(marks)}", dots

    yield from plan_frames(scenario, result.snapshots, agent, every, height, follow, layers=layers,
                           trail_rgba=HGRAPH_TRAIL_RGBA, extra=extra, robot=result.robot)


def write_hybrid_video(path, scenario, result, candidates=(), agent: str = "H-Graph", every: int = VIDEO_EVERY,
                       height: int = VIDEO_HEIGHT, follow: bool = True, *, progress: bool | None = None) -> Path:
    """The H-Graph video of ``result`` (a HybridResult) at ``path`` (.mp4 or .gif); see :func:`hybrid_frames`.
    ``progress``: the progress bar, as :func:`write_video`'s."""
    return write_video(path, hybrid_frames(scenario, result, candidates, agent, every, height, follow),
                       fps=video_fps(video_robot(scenario, result.robot)), total=len(_frame_indices(len(result.snapshots), every)), progress=progress)


def comparison_frames(scenario, trajectories: Mapping[str, np.ndarray], every: int = VIDEO_EVERY,
                      height: int = COMPARE_HEIGHT, columns: int | None = None, *, robot=None) -> Iterator[np.ndarray]:
    """Frames of a grid of whole-maze views, one per trajectory (label -> (T, S) snapshots of ``robot``,
    :func:`video_robot`; None: the Ant), all at the same simulated time; each panel is labelled with
    its length so far and in total, and a trajectory that has ended stays at its last state, marked "done"."""
    items = [(str(k), np.asarray(v, dtype=np.float64)) for k, v in trajectories.items()]
    if not items:
        raise ValueError("nothing to compare: no trajectories")
    n = len(items)
    cols = columns or math.ceil(math.sqrt(n))
    rows = math.ceil(n / cols)
    longest = max(len(s) for _, s in items)
    colours = [TRAIL_RGBA, (0.85, 0.0, 0.85, 1.0), (0.0, 0.6, 0.3, 1.0), (0.55, 0.3, 0.0, 1.0)]
    with trajectory_renderer(scenario, robot, height=height, follow=False, title_height=24) as r:
        xys = [r.xy(s) for _, s in items]
        lengths = [cumulative_length(xy) for xy in xys]
        blank = np.full((*r.frame_shape, 3), 30, np.uint8)
        for i in _frame_indices(longest, every):
            panels = []
            for k, ((label, snaps), xy, s) in enumerate(zip(items, xys, lengths)):
                j = min(i, len(snaps) - 1)
                done = "  done" if i >= len(snaps) - 1 else ""
                panels.append(r.frame(snaps[j], xy[: j + 1], f"{label}: {s[j]:.2f} / {s[-1]:.2f}{done}",
                                      trail_rgba=colours[k % len(colours)]))
            panels += [blank] * (rows * cols - n)
            grid = np.concatenate([np.concatenate([np.pad(p, ((0, 2), (0, 2), (0, 0)), constant_values=30)
                                                   for p in panels[rr * cols:(rr + 1) * cols]], axis=1)
                                   for rr in range(rows)], axis=0)
            yield _draw_text(grid, f"{r.scenario.name}  |  t {_clock(i, r.dt):5.2f} s  |  {n} trajectories, "
                                   f"{every}x real time", TITLE_HEIGHT)


def write_comparison_video(path, scenario, trajectories: Mapping[str, np.ndarray], every: int = VIDEO_EVERY,
                           height: int = COMPARE_HEIGHT, columns: int | None = None, *,
                           progress: bool | None = None, robot=None) -> Path:
    """The comparison video (see :func:`comparison_frames`) at ``path`` (.mp4 or .gif). ``progress``:
    the progress bar, as :func:`write_video`'s."""
    robot = video_robot(scenario, robot)
    return write_video(path, comparison_frames(scenario, trajectories, every, height, columns, robot=robot),
                       fps=video_fps(robot),
                       total=len(_frame_indices(max((len(v) for v in trajectories.values()), default=1), every)),
                       progress=progress)

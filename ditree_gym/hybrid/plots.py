"""Figures and files of an H-Graph result, in the style of the paper's figures.

:func:`plot_hybrid` draws the maze, every successful candidate of the pool (thin, in colour), the
fused trajectory (bold black) and the bridges it uses (a marker at each end: the candidate state it
leaves and the one it joins); the title gives the best candidate's length, the H-Graph length and
the gain, and says when the result fell back to the best candidate. :func:`write_hybrid_artifacts`
writes that figure and the H-Graph video of the fused trajectory's replay next to the saved result
(``ditree-gym plan --agent hgraph-rs`` calls it through
:func:`ditree_gym.cli.artifacts.write_artifacts`).
"""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np

from ditree_gym.store import Stem

from ditree_gym.envs.scenarios import Scenario
from ditree_gym.hybrid.pool import _label
from ditree_gym.hybrid.result import HybridResult


def _kept_paths(result: HybridResult, pool) -> list[np.ndarray | None]:
    """xy of the candidates the result's route indexes (``result.labels``, the pool's successful ones, in order)."""
    items = list(getattr(pool, "candidates", pool) or [])
    out: list[np.ndarray | None] = []
    j = 0
    for i, obj in enumerate(items):
        if j < len(result.labels) and bool(getattr(obj, "success", True)) and _label(obj, i) == result.labels[j]:
            out.append(np.asarray(obj.xy, dtype=float))
            j += 1
    return out + [None] * (len(result.labels) - len(out))


def used_bridges(result: HybridResult, pool) -> list[tuple[np.ndarray, np.ndarray]]:
    """(from xy, to xy) of each bridge the result's executed route takes, in order (none for a fallback)."""
    if result.fallback or len(result.route) < 2:
        return []
    paths = _kept_paths(result, pool)
    out = []
    for a, b in zip(result.route[:-1], result.route[1:]):
        pa, pb = paths[a["candidate"]], paths[b["candidate"]]
        if pa is not None and pb is not None:
            out.append((pa[a["stop"]], pb[b["start"]]))
    return out


def _title(scenario: Scenario, result: HybridResult, name: str, n_bridges: int) -> str:
    head = f"{scenario.name}: {name}, {result.n_successful}/{result.n_candidates} candidates solved"
    if result.status == "no_pool":
        return head + "\nno successful candidate: nothing to fuse"
    gain = result.gain_vs_best_pct
    best = "n/a" if result.best_individual is None else f"{result.best_individual:.2f}"
    length = f"{result.length:.2f}" if math.isfinite(result.length) else "n/a"
    line = f"best candidate {best}, H-Graph {length}, gain {'n/a' if gain is None else f'{gain:+.1f} %'}"
    if result.fallback:
        reason = textwrap.shorten(result.fallback_reason, 110)
        line += f"\nfallback to {result.source or 'the best candidate'}: {reason}"
    else:
        line += f" ({n_bridges} bridge{'s' if n_bridges != 1 else ''})"
    if result.status not in ("goal", "no_pool"):
        line += f"; replay ended in {result.status!r}"
    return f"{head}\n{line}"


def plot_hybrid(scenario: Scenario, result: HybridResult, pool, path=None, ax=None, title: str | None = None,
                name: str = "H-Graph", *, success_radius: float | None = None):
    """The paper-style figure of ``result``, hybridized from ``pool`` (a PoolResult or the candidate sequence).

    Candidates are matched to the result by label, in order (the successful ones, as hybridization
    kept them). ``name`` goes in the title (the agent's). ``scenario``: as the result's robot
    planned it (the car's at 1 m cells); ``success_radius``: its goal region's (None: the Ant's).
    With ``path`` the figure is saved (format from the suffix, atomically). Returns the Figure.
    """
    from ditree_gym.render import maze_figure, save_figure

    fig, ax = maze_figure(scenario, ax, title_room=0.6, success_radius=success_radius)  # Agg before pyplot loads
    import matplotlib.pyplot as plt

    colours = plt.get_cmap("tab10" if len(result.labels) <= 10 else "tab20")
    for i, (label, xy) in enumerate(zip(result.labels, _kept_paths(result, pool))):
        if xy is not None and result.status != "no_pool":
            ax.plot(xy[:, 0], xy[:, 1], color=colours(i % colours.N), linewidth=1.0, alpha=0.8, label=label, zorder=3)
    if len(result.actions):
        xy = result.xy
        ax.plot(xy[:, 0], xy[:, 1], color="black", linewidth=2.6, zorder=6,
                label="best candidate (fallback)" if result.fallback else "H-Graph")
    bridges = used_bridges(result, pool)
    for k, (a, b) in enumerate(bridges):
        ax.plot([a[0], b[0]], [a[1], b[1]], color="red", linewidth=1.5, zorder=7)
        ax.plot(*a, "o", markersize=9, markerfacecolor="white", markeredgecolor="red", markeredgewidth=1.6, zorder=8,
                label="bridge leaves" if k == 0 else None)
        ax.plot(*b, "s", markersize=4, color="red", zorder=8, label="bridge joins" if k == 0 else None)
    ax.set_title(title if title is not None else _title(scenario, result, name, len(bridges)), fontsize=9)
    ax.legend(loc="upper right", fontsize=6, framealpha=0.8)
    if path is not None:
        save_figure(fig, path, dpi=130, tight=True)
    return fig


def write_hybrid_artifacts(scenario: Scenario, result: HybridResult, pool, out, name: str = "hgraph",
                           video: bool = True, video_every: int = 1, progress: bool | None = None, *,
                           success_radius: float | None = None) -> list[Path]:
    """Into ``out/<scenario>/``: ``<name>.npz`` + ``<name>.json`` (saved unless already there),
    ``<name>.png`` (:func:`plot_hybrid`, ``success_radius`` its goal region's) and, unless ``video``
    is False or there is no trajectory, ``<name>.mp4`` (:func:`ditree_gym.render.write_hybrid_video`:
    the candidates faint, the fused route bold, the ant (the result's robot) walking its replayed
    states, every ``video_every``-th, bridges marked as they are passed; not rendered again when
    newer than the json; ``progress``: its progress bar, None for "when stderr is a terminal").
    Returns the paths."""
    import matplotlib.pyplot as plt

    from ditree_gym.render import write_hybrid_video

    folder = Path(out) / scenario.name
    stem = Stem(folder / name)
    sidecar = stem.json
    if not sidecar.is_file():
        result.save(stem)
    written = [stem.npz, sidecar]
    fig = plot_hybrid(scenario, result, pool, path=stem.file(".png"), name=name, success_radius=success_radius)
    plt.close(fig)
    written.append(stem.file(".png"))
    if video and len(result.actions):
        mp4 = stem.file(".mp4")
        if not (mp4.is_file() and mp4.stat().st_mtime >= sidecar.stat().st_mtime):
            cands = {label: xy for label, xy in zip(result.labels, _kept_paths(result, pool)) if xy is not None}
            write_hybrid_video(mp4, scenario, result, cands, agent=name, every=video_every, progress=progress)
        written.append(mp4)
    return written

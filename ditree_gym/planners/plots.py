"""Figures of planner results: the search tree with the executed path, and a pool's candidates."""

from __future__ import annotations

import numpy as np

from ditree_gym.envs.scenarios import Scenario
from ditree_gym.planners.results import PlanResult, PoolResult


def plot_tree(scenario: Scenario, result: PlanResult, path=None, ax=None, title: str | None = None, *,
              success_radius: float | None = None):
    """The maze, every tree edge (thin, along its simulated states) and the executed path (bold).

    ``scenario``: as the run's robot planned it (the car's at 1 m cells); ``success_radius``: its goal
    region's (None: the Ant's). With ``path`` the figure is saved (format from the suffix,
    atomically). Returns the Figure.
    """
    from matplotlib.collections import LineCollection

    from ditree_gym.render import maze_figure, save_figure

    fig, ax = maze_figure(scenario, ax, success_radius=success_radius)
    # An edge is drawn from its parent node through its own states.
    segments = []
    for node in range(1, len(result.tree_parent)):
        pts = result.edge_xy(node)
        if len(pts):
            segments.append(np.vstack([result.tree_xy[result.tree_parent[node]], pts]))
    if segments:
        ax.add_collection(LineCollection(segments, colors="tab:blue", linewidths=0.5, alpha=0.45, zorder=3))
    if len(result.tree_xy):
        ax.plot(result.tree_xy[:, 0], result.tree_xy[:, 1], ".", color="tab:blue", markersize=1.5, zorder=3)
    xy = result.xy
    ax.plot(xy[:, 0], xy[:, 1], color="m" if result.success else "tab:orange", linewidth=2.2, zorder=6,
            label="path" if result.success else "path to the node nearest the goal")
    p = result.params
    if title is None:
        rs = "" if p.get("rs") is None else f", RS {p['rs']:g}"
        outcome = f"success, length {result.length:.1f}" if result.success else f"no solution ({result.status})"
        title = (f"{scenario.name}: {p.get('agent', '')} seed {p.get('seed')}, DGB {p.get('dgb'):g}{rs}, {p.get('proposer')}\n"
                 f"{outcome}; {_work(result)}, {result.wall_time:.1f} s")
    ax.set_title(title, fontsize=9)
    ax.legend(loc="upper right", fontsize=7)
    if path is not None:
        save_figure(fig, path, dpi=130, tight=True)
    return fig


def plot_pool(scenario: Scenario, pool: PoolResult, path=None, *, success_radius: float | None = None):
    """Every successful candidate's path, the shortest highlighted (``success_radius``: as :func:`plot_tree`'s)."""
    from ditree_gym.render import plot_trajectories

    paths = {c.label: c.xy for c in pool.successes}
    best = pool.best
    stats = pool.statistics()
    title = (f"{scenario.name}: {pool.agent}, {stats['successes']}/{stats['candidates']} solved"
             + ("" if best is None else f", best {best.label} length {best.length:.1f}"))
    return plot_trajectories(scenario, paths, highlight=None if best is None else best.label, title=title, path=path,
                             success_radius=success_radius)



def _work(result) -> str:
    """What a result's ``iterations`` and ``tree_size`` count, in words: a tree's edges and nodes, or the
    policy-MPC controller's sampler queries and attempts (``params["planner"]``)."""
    if result.params.get("planner") == "policy-mpc":
        return f"{result.iterations} sampler queries, {result.stats.get('attempts', result.tree_size - 1)} attempts"
    return f"{result.iterations} edges, {result.tree_size} nodes"

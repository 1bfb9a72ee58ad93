"""The study's figures: per-pool H-Graph figures (the paper's Figures 1/3/4), gain per scenario
beside the paper's, and within-class Fréchet spread against gain (the paper's Figure 5)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


#: Resolution of the per-pool figures: 30 of them are committed with the study (results/ stays
#: under 20 MB), and at 100 dpi the candidates, the fused path and the bridge markers stay legible.
FIGURE_DPI = 100


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def gain_overview(rows: list[dict], paper: dict, title: str, path) -> Path:
    """Gain over the best individual per scenario: ours (bars) beside the paper's, '--' rows left empty."""
    from ditree_gym.render import save_figure

    plt = _pyplot()
    names = [r["env_name"] for r in rows]
    ours = [np.nan if r["vs_best_pct"] is None else r["vs_best_pct"] for r in rows]
    theirs = [np.nan if paper.get(n, {}).get("vs_best_pct") is None else paper[n]["vs_best_pct"] for n in names]
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(9, 3.6))
    ax.bar(x - 0.2, ours, 0.4, label="ours (H-Graph vs best individual)", color="tab:blue")
    if paper:  # none for a robot the paper did not study
        ax.bar(x + 0.2, theirs, 0.4, label="paper", color="tab:gray")
    for i, r in enumerate(rows):
        if not r["pool_formed"]:
            ax.text(i - 0.2, 0.2, "no pool" if r["complete"] else "open", rotation=90, fontsize=6, ha="center", va="bottom")
    ax.axhline(0, color="black", linewidth=0.6)
    ax.set_xticks(x, names, rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("gain vs best individual (%)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, dpi=130)
    plt.close(fig)
    return Path(path)


def spread_vs_gain(rows: list[dict], corr: dict, paper_r: float | None, path) -> Path:
    """One point per pool with a homotopy class of size >= 2 (both studies), the linear fit, r beside the paper's."""
    from ditree_gym.render import save_figure

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5, 4))
    for pool, marker, colour in (("factorial", "o", "tab:blue"), ("rs", "s", "tab:orange")):
        pts = [(r["spread"], r["gain_vs_best_pct"], r["env_name"]) for r in rows
               if r["pool"] == pool and r["spread"] is not None and r["gain_vs_best_pct"] is not None]
        if pts:
            xs, ys, names = zip(*pts)
            ax.scatter(xs, ys, marker=marker, color=colour, label=f"{pool} pools ({len(pts)})")
            for x, y, n in pts:
                ax.annotate(n, (x, y), fontsize=5, xytext=(2, 2), textcoords="offset points")
    if corr.get("slope") is not None:
        xs = np.array([r["spread"] for r in rows if r["spread"] is not None and r["gain_vs_best_pct"] is not None])
        line = np.linspace(xs.min(), xs.max(), 10)
        ax.plot(line, corr["slope"] * line + corr["intercept"], "--", color="black", linewidth=1)
    r = "n/a" if corr.get("r") is None else f"{corr['r']:.2f}"
    ax.set_title(f"within-class Fréchet spread vs gain: r = {r} over {corr['pools']} pools"
                 + ("" if paper_r is None else f" (paper: {paper_r:.2f})"),
                 fontsize=8)
    ax.set_xlabel("within-class Fréchet spread / best individual length")
    ax.set_ylabel("H-Graph gain vs best individual (%)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, dpi=130)
    plt.close(fig)
    return Path(path)


def pool_figure(scenario, result, candidates, title: str, path, *, success_radius: float | None = None) -> Path:
    """The paper's pool figure: candidates in colour, the fused path bold, start, goal (``success_radius``:
    its region's, None the Ant's) and bridges used."""
    import matplotlib.pyplot as plt

    from ditree_gym.hybrid.plots import plot_hybrid
    from ditree_gym.render import save_figure

    fig = plot_hybrid(scenario, result, candidates, name=title, success_radius=success_radius)
    save_figure(fig, path, dpi=FIGURE_DPI, tight=True)
    plt.close(fig)
    return Path(path)

"""What a planning command leaves in its output folder besides the results: figures, a video, a summary.

Layout, per scenario (``out/<scenario>/``): every candidate's ``<label>.npz`` + ``<label>.json``
(written by the agent as it finishes) and ``<label>.png`` (tree and path); ``<label>.mp4``, the
replayed trajectory of the agent's chosen candidate (a pool's shortest success); for pools
``pool.png`` (all successful candidates) and ``summary.json`` (statistics and every candidate).
An H-Graph agent's result (a :class:`~ditree_gym.hybrid.HybridResult`) adds, beside its pool's
files, ``<agent>.npz`` + ``<agent>.json`` (the fused result), ``<agent>.png`` (candidates, the
fused path and its bridges) and ``<agent>.mp4`` (the fused trajectory replayed).

:func:`result_row` is the one-line digest ``ditree-gym plan`` prints per scenario.
"""

from __future__ import annotations

import math
from pathlib import Path

from ditree_gym._io import write_json
from ditree_gym.envs.scenarios import Scenario
from ditree_gym.hybrid.plots import write_hybrid_artifacts
from ditree_gym.hybrid.result import HybridResult
from ditree_gym.planners.plots import plot_pool, plot_tree
from ditree_gym.planners.results import PlanResult, PoolResult
from ditree_gym.render import write_rollout_video
from ditree_gym.robots.base import as_robot
from ditree_gym.store import Stem


def write_artifacts(scenario: Scenario, result: PlanResult | PoolResult | HybridResult, out, video: bool = True,
                    video_every: int = 1, *, name: str | None = None, pool: PoolResult | None = None,
                    progress: bool | None = None, robot=None) -> list[Path]:
    """Figures (and a video unless ``video`` is False) for ``result`` into ``out/<scenario>/``; returns the paths.

    ``result``: a :class:`PlanResult`, a :class:`PoolResult` or an H-Graph agent's
    :class:`~ditree_gym.hybrid.HybridResult`; for the last, ``name`` is the agent's (the files'
    stem, default ``"hgraph"``) and ``pool`` the pool it fused (default: the one saved in
    ``out/<scenario>``), whose own figures and video are written too.

    ``video_every``: render every n-th state (the video then plays n times faster than real time;
    offscreen rendering costs about 0.1-0.2 s a frame on a 2-core machine without a GPU);
    ``progress``: each video's progress bar (None: when stderr is a terminal; False: none).

    ``robot``: the robot that planned ``result`` (a :class:`~ditree_gym.robots.base.RobotSpec`, a
    name or a live robot of ``scenario``; None: the Ant): the figures and videos draw ``scenario``
    as it plans it (the car's maze at 1 m cells), its goal region, and its video
    (:func:`~ditree_gym.render.video_robot`: the car's top view).

    A video already newer than its result's JSON (a resumed study) is not rendered again.
    """
    radius = None  # the goal region drawn: the Ant's unless a robot is given
    if robot is not None:
        robot = as_robot(scenario, robot)
        scenario, radius = robot.scenario, robot.success_radius
    if isinstance(result, HybridResult):
        pool = pool if pool is not None else PoolResult.load(Path(out) / scenario.name, scenario=scenario)
        pool_files = write_artifacts(scenario, pool, out, video=video, video_every=video_every, progress=progress,
                                     robot=robot)
        name = name or "hgraph"
        return pool_files + write_hybrid_artifacts(scenario, result, pool, out, name=name, video=video,
                                                   video_every=video_every, progress=progress, success_radius=radius)
    import matplotlib.pyplot as plt  # only here: figures are the one reason to load it

    folder = Path(out) / scenario.name
    written: list[Path] = []
    candidates = result.candidates if isinstance(result, PoolResult) else [result]
    for cand in candidates:
        fig = plot_tree(scenario, cand, path=folder / f"{cand.label}.png", success_radius=radius)
        plt.close(fig)
        written.append(folder / f"{cand.label}.png")
    if isinstance(result, PoolResult):
        fig = plot_pool(scenario, result, path=folder / "pool.png", success_radius=radius)
        plt.close(fig)
        written.append(folder / "pool.png")
        chosen = result.best
    else:
        chosen = result
        write_json(folder / "summary.json", dict(result.summary(), label=result.label))
        written.append(folder / "summary.json")
    if video and chosen is not None and len(chosen.actions):
        mp4 = folder / f"{chosen.label}.mp4"
        sidecar = Stem(folder / chosen.label).json
        if not (mp4.is_file() and sidecar.is_file() and mp4.stat().st_mtime >= sidecar.stat().st_mtime):
            write_rollout_video(mp4, scenario, chosen.snapshots, every=video_every, progress=progress, robot=robot)
        written.append(mp4)
    return written


def check_artifact_paths(out, scenarios: list[Scenario], agent, *, video: bool = True, post: bool = False) -> None:
    """A ValueError naming every file :func:`write_artifacts` (and ``--post shortcut``, with ``post``)
    would write for ``agent`` on ``scenarios`` into ``out`` that is a folder; ``plan`` calls it before
    planning, so that no planned result waits for a figure or video that cannot be written."""
    from ditree_gym.agents import HGraphAgent

    labels = [c.label for c in agent.candidates()]
    names = [f"{label}.png" for label in labels] + (["pool.png"] if agent.pool else []) + ["summary.json"]
    names += [f"{label}.mp4" for label in labels] if video else []
    if isinstance(agent, HGraphAgent):
        names += [f"{agent.name}.{ext}" for ext in ("npz", "json", "png", *(["mp4"] if video else []))]
    if post:
        names += [f"{agent.name}+shortcut.{ext}" for ext in ("npz", "json", "png", *(["mp4"] if video else []))]
    folders = [str(Path(out) / sc.name / name) for sc in scenarios for name in names
               if (Path(out) / sc.name / name).is_dir()]
    if folders:
        raise ValueError(f"plan writes {'a file' if len(folders) == 1 else 'files'} where there "
                         f"{'is a folder' if len(folders) == 1 else 'are folders'}: {', '.join(folders)}; remove or "
                         f"rename {'it' if len(folders) == 1 else 'them'}, or plan into another --out")


def planning_times(runs) -> dict:
    """Elapsed and CPU seconds of planning ``runs`` (PlanResults), summed, as each run recorded them
    (a resumed run reports the times it was planned in); CPU None if a run did not record it."""
    runs = list(runs)
    cpu = [r.stats.get("cpu_time") for r in runs]
    return {"planning_elapsed_s": round(sum(float(r.wall_time) for r in runs), 1),
            "planning_cpu_s": None if any(c is None for c in cpu) else round(sum(float(c) for c in cpu), 1)}


def result_row(scenario_name: str, result: PlanResult | PoolResult | HybridResult,
               pool: PoolResult | None = None) -> dict:
    """What ``ditree-gym plan`` reports for one scenario: solved runs, length(s), the planning's
    elapsed and CPU seconds (:func:`planning_times`), and for an H-Graph result (``pool``: the pool
    it fused) the best candidate's length, the H-Graph length, the gain over the best, the fallback
    and the fusion's own seconds."""
    if isinstance(result, HybridResult):
        def rounded(x):
            return None if x is None or not math.isfinite(x) else round(float(x), 2)

        times = planning_times(pool.candidates) if pool is not None else {}
        return {"scenario": scenario_name, "status": result.status,
                "solved": f"{result.n_successful}/{result.n_candidates}",
                "best_length": rounded(result.best_individual), "hgraph_length": rounded(result.length),
                "gain_vs_best_pct": rounded(result.gain_vs_best_pct), "fallback": bool(result.fallback),
                "fallback_reason": result.fallback_reason or None, "interrupted": False,
                **times, "hgraph_s": round(float(result.time_s), 1)}
    if isinstance(result, PoolResult):
        best, solved, runs = result.best, f"{len(result.successes)}/{len(result.candidates)}", result.candidates
    else:
        best, solved, runs = result, "yes" if result.success else "no", [result]
    return {"scenario": scenario_name, "solved": solved,
            "length": None if best is None or not best.success else round(best.length, 2),
            "interrupted": bool(getattr(result, "interrupted", False)), **planning_times(runs)}

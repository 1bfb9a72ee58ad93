"""Post-processing benchmark: best of N, kinodynamic shortcut, H-Graph and H-Graph + shortcut, against the bound.

    python benchmarks/postprocess.py [--study results/study] [--scenarios Narrow ...] [--unseen 5]
                                     [--pool-budget 60] [--rounds 8] [--workers 2] [--out results/postprocess]

Problems: the 15 benchmark scenarios with their committed factorial pools (``--study``: the study
folder, its H-Graph results reused while their inputs are unchanged), and ``--unseen`` generated
mazes that neither the expert nor the sampler was trained on (drawn by
:func:`ditree_gym.datasets.mazegen.generate_maze` from a seed stream the dataset never used; start at
one end of the maze's longest shortest cell path, goal halfway along it), each with a seed-only pool (5 seeds, DGB 0.85, RS
1) planned here for ``--pool-budget`` CPU seconds per candidate (resumable, under ``<out>/pools``).

Methods, per problem (every length is that of a trajectory replayed from the start in a fresh
environment to the goal): ``best`` (shortest candidate), ``shortcut`` (kinodynamic shortcutting of
it, :func:`ditree_gym.hybrid.shortcut`), ``hgraph`` (H-Graph, the paper's method, never worse than
the best; ``hgraph_raw`` is its fused replay before that rule), ``hgraph+shortcut``. Reported: length /
geodesic lower bound, post-processing seconds (the one-off model load excluded), executions tried,
and the tracking overhead: the tracker executing the best candidate's own xy route from the start,
executed length / the candidate's length (``tracking_status`` says whether it reached the goal).

On the one runner (:mod:`ditree_gym.runner`): the unseen pools' candidates are plan jobs (saved compact
under ``<out>/pools/<maze>/``, the agents' resume rule), then each problem's row is a job written to
``<out>/rows/<problem>.json`` as it finishes and reused while the settings and the code's identity are
unchanged (only the unseen mazes whose row is made again have their pool planned or loaded);
``postprocess.csv`` and ``postprocess.md`` (per-problem table, means) are rewritten after each. The row
jobs read the pools from disk: they run on this machine's processes (the local backend).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

METHODS = ["best", "shortcut", "hgraph", "hgraph+shortcut"]
#: The unseen mazes' generator seed stream: the dataset draws its mazes from SeedSequence([seed, chunk])
#: with seed 0 (ditree_gym.datasets.record); these come from SeedSequence([UNSEEN_SEED, k]).
UNSEEN_SEED = 20261214
#: Sizes and styles of the unseen mazes: the smaller end of the benchmark's range (6 to 31 cells a
#: side), so that a 5-candidate pool forms within the per-candidate budget on this machine.
UNSEEN_SPECS = [dict(rows=9, cols=11, style="corridors", loop_fraction=0.3),
                dict(rows=10, cols=12, style="blocks", block_density=0.15),
                dict(rows=11, cols=9, style="corridors", loop_fraction=0.35),
                dict(rows=12, cols=10, style="blocks", block_density=0.25),
                dict(rows=9, cols=13, style="corridors", loop_fraction=0.2),
                dict(rows=12, cols=14, style="blocks", block_density=0.1)]


def unseen_scenario(k: int):
    """The k-th unseen maze as a scenario: start at one end of its longest shortest cell path, goal halfway."""
    import numpy as np

    from ditree_gym.datasets.mazegen import generate_maze
    from ditree_gym.envs.scenarios import make_scenario

    spec = UNSEEN_SPECS[k % len(UNSEEN_SPECS)]
    walls = generate_maze(np.random.default_rng(np.random.SeedSequence([UNSEEN_SEED, k])), **spec)
    free = [tuple(int(v) for v in c) for c in np.argwhere(walls == 0)]

    def distances(src):
        dist, frontier = {src: 0}, [src]
        while frontier:
            nxt = []
            for r, c in frontier:
                for n in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
                    if n not in dist and 0 <= n[0] < walls.shape[0] and 0 <= n[1] < walls.shape[1] and walls[n] == 0:
                        dist[n] = dist[(r, c)] + 1
                        nxt.append(n)
            frontier = nxt
        return dist

    d0 = distances(free[0])
    start = max(d0, key=lambda n: (d0[n], n))  # one end of a longest shortest path (double sweep)
    d = distances(start)
    # The goal halfway to the farthest cell: problems of 10-13 cells, like the benchmark's middle ones.
    half = max(d.values()) // 2
    goal = min((n for n in d if d[n] == half), key=lambda n: n)
    return make_scenario(walls.tolist(), start, goal, name=f"Unseen{k}-{spec['style']}")


#: How the generated mazes' problems are named: ``Unseen<k>`` (their scenarios: ``Unseen<k>-<style>``).
UNSEEN_PREFIX = "Unseen"


def unseen_index(name: str) -> int | None:
    """k for a problem named ``Unseen<k>`` or a scenario named ``Unseen<k>-<style>``, else None."""
    if not name.startswith(UNSEEN_PREFIX):
        return None
    k = name[len(UNSEEN_PREFIX):].split("-", 1)[0]
    return int(k) if k.isdigit() else None


def problem_scenario(name: str):
    """The scenario a problem or scenario name stands for: the k-th unseen maze for ``Unseen<k>``
    (:func:`unseen_scenario`; a ``-<style>`` suffix must be that maze's own), else the registered
    scenario (a KeyError naming the known ones when there is none)."""
    from ditree_gym.envs.scenarios import get_scenario

    k = unseen_index(name)
    if k is None:
        return get_scenario(name)
    scen = unseen_scenario(k)
    if name not in (f"{UNSEEN_PREFIX}{k}", scen.name):
        raise KeyError(f"{name!r} is not an unseen maze's name: the {k}-th is {scen.name!r}")
    return scen


def _shortcut_row(prefix: str, res, bound: float) -> dict:
    return {f"{prefix}_over_bound": res.length / bound, f"{prefix}_s": res.time_s,
            f"{prefix}_tried": res.bridges_verified, f"{prefix}_accepted": res.shortcuts_accepted}


def pool_agent():
    """The unseen mazes' pool agent: seed-only (5 seeds, DGB 0.85, RS 1)."""
    from ditree_gym.agents import make_agent

    return make_agent("seed-only", progress=False)


def pool_jobs(k: int, pool_budget: float) -> list:
    """The plan jobs of the k-th unseen maze's pool (keys ``pools/<maze>/<label>``), ``pool_budget`` CPU s each.

    The maze is generated, not registered: each job's run configuration carries the scenario itself."""
    from ditree_gym.agents.registry import plan_job_of
    from ditree_gym.budget import Budget

    agent, scen = pool_agent(), unseen_scenario(k)
    budget = Budget(pool_budget, None, "cpu")
    return [plan_job_of(agent, scen, c, budget, f"pools/{scen.name}/{c.label}") for c in agent.candidates()]


def row_job(*, problem: str, study: str, pool: list[str], pool_budget: float, rounds: int, config: dict):
    """A runner job: one problem's row (``pool``: the stems of an unseen maze's saved pool, in candidate
    order), as a JSON-only product ``{"config": config, "row": ...}``."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)
    import numpy as np

    from ditree_gym.hybrid import HybridConfig, hybridize, shortcut, track_route
    from ditree_gym.metrics import path_length
    from ditree_gym.planners.results import PlanResult
    from ditree_gym.robots.base import as_robot
    from ditree_gym.runner import Product
    from ditree_gym.study import analysis

    t0 = time.perf_counter()
    if unseen_index(problem) is not None:
        scen = unseen_scenario(unseen_index(problem))
        runs = [PlanResult.load(Path(stem), scenario=scen) for stem in pool]  # replayed from the start
        t0 -= sum(r.wall_time for r in runs)  # the row's wall seconds include planning its pool, as ever
        cands = [r for r in runs if r.success]
        hg = hybridize(cands, scen, HybridConfig(), baseline_length=None) if cands else None
        source = f"seed-only pool, {pool_budget:g} CPU-s per candidate"
    else:
        from ditree_gym.envs.scenarios import get_scenario

        scen = get_scenario(problem)
        data = analysis.load_study_pool(study, "factorial", scen, replay=True)
        cands = data.successes
        hg = analysis.fuse(study, "factorial", scen, data=data) if cands else None
        source = "committed factorial pool"
    bound = scen.geodesic_lower_bound()
    row = {"problem": scen.name, "source": source, "bound": bound, "candidates": len(cands)}
    if not cands:
        return Product(None, {"config": config, "row": dict(row, note="no successful candidate")})
    best = min(cands, key=lambda c: c.length)
    row.update(best_over_bound=best.length / bound, hgraph_over_bound=hg.length / bound,
               hgraph_raw_over_bound=None if hg.fused_length is None else hg.fused_length / bound,
               hgraph_s=hg.time_s, hgraph_tried=hg.bridges_verified, hgraph_fallback=hg.fallback)
    # Tracking overhead: the tracker executing the best candidate's own xy route from the start,
    # executed length / the candidate's (what re-tracking alone costs or saves, before any shortcut).
    own = track_route(best.snapshots[0], np.vstack([best.xy, scen.goal_xy]), as_robot(scen))
    row.update(tracking_status=own.status,
               tracking_overhead=path_length(np.vstack([best.xy[:1], own.xy])) / best.length if len(own.actions) else None)
    row.update(_shortcut_row("shortcut", shortcut(best, scen, rounds=rounds), bound))
    row.update(_shortcut_row("hgraph+shortcut", shortcut(hg, scen, rounds=rounds), bound))
    row["wall_s"] = time.perf_counter() - t0
    return Product(None, {"config": config, "row": row})


def _fmt(x, nd=3):
    return "" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"


def _overhead(r: dict) -> str:
    if r.get("tracking_status") == "goal":
        return _fmt(r["tracking_overhead"])
    return f"{r.get('tracking_status')} after {_fmt(r.get('tracking_overhead'))}"


def write_tables(rows: list[dict], out: Path, config: dict) -> None:
    from ditree_gym._io import write_csv, write_json, write_text

    rows = sorted(rows, key=lambda r: (r["problem"].startswith(UNSEEN_PREFIX), r["problem"]))
    write_csv(out / "postprocess.csv", rows, sorted({k for r in rows for k in r}, key=lambda k: (k != "problem", k)))
    lines = ["| problem | N | best | shortcut | H-Graph (raw) | H-Graph + shortcut | shortcut s | H-Graph s | "
             "H-Graph+shortcut s | executions tried (sc / hg / hg+sc) | tracking overhead |", "|" + "---|" * 11]
    groups: dict = {"benchmark": [], "unseen": []}
    for r in rows:
        if "best_over_bound" not in r:
            lines.append(f"| {r['problem']} | 0 | {r.get('note', '')} |" + " |" * 8)
            continue
        groups["unseen" if r["problem"].startswith(UNSEEN_PREFIX) else "benchmark"].append(r)
        lines.append(f"| {r['problem']} | {r['candidates']} | {_fmt(r['best_over_bound'])} | {_fmt(r['shortcut_over_bound'])} | "
                     f"{_fmt(r['hgraph_over_bound'])} ({_fmt(r['hgraph_raw_over_bound'])}) | "
                     f"{_fmt(r['hgraph+shortcut_over_bound'])} | {_fmt(r['shortcut_s'], 1)} | {_fmt(r['hgraph_s'], 1)} | "
                     f"{_fmt(r['hgraph+shortcut_s'], 1)} | {r['shortcut_tried']} / {r['hgraph_tried']} / "
                     f"{r['hgraph+shortcut_tried']} | {_overhead(r)} |")
    means = {}
    for name, group in groups.items():
        if not group:
            continue
        m = {k: sum(r[k] for r in group) / len(group) for k in
             ("best_over_bound", "shortcut_over_bound", "hgraph_over_bound", "hgraph+shortcut_over_bound",
              "shortcut_s", "hgraph_s", "hgraph+shortcut_s")}
        m["hgraph+shortcut_never_longer_than_hgraph"] = all(
            r["hgraph+shortcut_over_bound"] <= r["hgraph_over_bound"] + 1e-12 for r in group)
        tracked = [r["tracking_overhead"] for r in group if r.get("tracking_status") == "goal"]
        m["tracking_overhead"] = sum(tracked) / len(tracked) if tracked else None
        m["tracking_reached_goal"] = f"{len(tracked)}/{len(group)}"
        m["problems"] = len(group)
        means[name] = m
        lines.append(f"| **mean, {name} ({len(group)})** | | {_fmt(m['best_over_bound'])} | {_fmt(m['shortcut_over_bound'])} | "
                     f"{_fmt(m['hgraph_over_bound'])} | {_fmt(m['hgraph+shortcut_over_bound'])} | {_fmt(m['shortcut_s'], 1)} | "
                     f"{_fmt(m['hgraph_s'], 1)} | {_fmt(m['hgraph+shortcut_s'], 1)} | | "
                     f"{_fmt(m['tracking_overhead'])} ({m['tracking_reached_goal']} reached) |")
    header = (f"Length / geodesic lower bound per method (lower is better; a trajectory ends on the goal "
              f"region's rim, so below 1 is possible). Settings: {json.dumps(config)}.\n\n")
    write_text(out / "postprocess.md", header + "\n".join(lines) + "\n")
    write_json(out / "postprocess.json", {"config": config, "means": means, "rows": rows})


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--study", default="results/study", help="study folder with the factorial pools")
    ap.add_argument("--scenarios", nargs="*", default=None, help="benchmark scenarios (default: all 15, table order)")
    ap.add_argument("--unseen", type=int, default=5, help="generated mazes outside the training set (default 5)")
    ap.add_argument("--pool-budget", type=float, default=60.0, help="CPU seconds per candidate of an unseen maze's pool")
    ap.add_argument("--rounds", type=int, default=None, help="shortcut attempts (default SHORTCUT_ROUNDS)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="results/postprocess")
    args = ap.parse_args(argv)
    from ditree_gym.hybrid.params import SHORTCUT_ROUNDS

    if args.unseen < 0 or args.unseen > len(UNSEEN_SPECS) or args.workers < 1 or args.pool_budget <= 0:
        ap.error(f"need 0 <= --unseen <= {len(UNSEEN_SPECS)}, --workers >= 1 and --pool-budget > 0")
    rounds = SHORTCUT_ROUNDS if args.rounds is None else args.rounds
    from ditree_gym.hybrid import ShortcutConfig

    defaults = ShortcutConfig()
    # What the rows depend on (a row made with other settings is run again); workers do not change them.
    from ditree_gym.hybrid.core import code_identity

    config = {"rounds": rounds, "suffix_attempts": defaults.suffix_attempts, "margins": list(defaults.margins),
              "pool_budget_cpu_s": args.pool_budget, **code_identity()}
    out = Path(args.out)
    from ditree_gym import runner, store
    from ditree_gym.agents.registry import reuse_plan
    from ditree_gym.bench import check_run_settings, table_scenarios

    scenarios = table_scenarios() if args.scenarios is None else list(args.scenarios)
    unknown = sorted(set(scenarios) - set(table_scenarios()))
    if unknown:
        ap.error(f"--scenarios: unknown {unknown}; the benchmark scenarios are {', '.join(table_scenarios())}")
    check_run_settings(ap, args.workers, args.out)
    problems = scenarios + [f"Unseen{k}" for k in range(args.unseen)]
    identity = {"config": config}
    todo = [p for p in problems if store.reuse(out / "rows" / p, identity, stale="redo") is None]
    print(f"{len(problems) - len(todo)} problems done, {len(todo)} to run", file=sys.stderr, flush=True)
    # The unseen pools whose rows are made first (plan jobs), then the rows, which read the pools (and
    # the study) from disk: the local backend, this machine's processes.
    pools = {p: pool_jobs(unseen_index(p), args.pool_budget) for p in todo if unseen_index(p) is not None}
    res = runner.run_all([j for js in pools.values() for j in js], out, workers=args.workers, reuse=reuse_plan,
                         desc="postprocess: unseen pools")
    if pools:
        print(f"unseen pools: {res['reused']} candidates reused, {res['made']} planned", file=sys.stderr, flush=True)
    if res["interrupted"]:
        print(f"\ninterrupted; the finished pool candidates are kept in {out} (rerun to resume)", file=sys.stderr)
        return 0
    jobs = [runner.Job(f"rows/{p}", "ditree_gym.bench.postprocess:row_job",
                       {"problem": p, "study": args.study, "pool_budget": args.pool_budget, "rounds": rounds,
                        "config": config, "pool": [str((out / j.key).resolve()) for j in pools.get(p, [])]}, identity)
            for p in problems]
    rows = []

    def finish(done):
        row = done.sidecar["row"]
        rows.append(row)
        if not done.reused:
            write_tables(rows, out, config)
            print(f"{done.job.kwargs['problem']}: " + ", ".join(f"{k}={_fmt(v) if isinstance(v, float) else v}"
                                                               for k, v in row.items() if k.endswith("over_bound")),
                  file=sys.stderr, flush=True)

    runner.run_all(jobs, out, workers=args.workers, stale="redo", on_done=finish, desc="postprocess")
    write_tables(rows, out, config)
    return 0

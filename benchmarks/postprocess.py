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

Each problem's row is written to ``<out>/rows/<problem>.json`` as it finishes (a rerun skips finished
problems); ``postprocess.csv`` and ``postprocess.md`` (per-problem table, means) are rewritten after each.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

SCENARIOS = ["RandXLargeEasy", "Boxes", "Boxes2", "Boxes3", "Narrow", "Shapes", "Shapes2", "RandLarge2", "RandLarge3",
             "RandXLarge2", "RandXLarge3", "RandHugeEasy", "RandHugeMedium", "RandHugeMedium2", "RaceTrack"]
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


def _shortcut_row(prefix: str, res, bound: float) -> dict:
    return {f"{prefix}_over_bound": res.length / bound, f"{prefix}_s": res.time_s,
            f"{prefix}_tried": res.bridges_verified, f"{prefix}_accepted": res.shortcuts_accepted}


def run_problem(problem: str, study: str, out: str, pool_budget: float, rounds: int) -> dict:
    """One problem's row (in a worker process)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)
    import numpy as np

    from ditree_gym.envs.validity import StateValidity
    from ditree_gym.hybrid import HybridConfig, hybridize, shortcut, track_route
    from ditree_gym.metrics import path_length
    from ditree_gym.planners import make_agent
    from ditree_gym.planners.rrt import Budget
    from ditree_gym.study import analysis

    t0 = time.perf_counter()
    if problem.startswith("Unseen"):
        scen = unseen_scenario(int(problem[len("Unseen"):]))
        pool = make_agent("seed-only", progress=False).plan(scen, Budget(pool_budget, clock="cpu"),
                                                            out=Path(out) / "pools")
        cands = pool.successes
        hg = hybridize(cands, scen, HybridConfig(), baseline_length=None) if cands else None
        source = f"seed-only pool, {pool_budget:g} CPU-s per candidate"
    else:
        from ditree_gym.envs.scenarios import get_scenario

        scen = get_scenario(problem)
        data = analysis.load_pool(study, "factorial", scen, replay=True)
        cands = data.successes
        hg = analysis.fuse(study, "factorial", scen, data=data) if cands else None
        source = "committed factorial pool"
    bound = scen.geodesic_lower_bound()
    row = {"problem": scen.name, "source": source, "bound": bound, "candidates": len(cands)}
    if not cands:
        return dict(row, note="no successful candidate")
    best = min(cands, key=lambda c: c.length)
    row.update(best_over_bound=best.length / bound, hgraph_over_bound=hg.length / bound,
               hgraph_raw_over_bound=None if hg.fused_length is None else hg.fused_length / bound,
               hgraph_s=hg.time_s, hgraph_tried=hg.bridges_verified, hgraph_fallback=hg.fallback)
    # Tracking overhead: the tracker executing the best candidate's own xy route from the start,
    # executed length / the candidate's (what re-tracking alone costs or saves, before any shortcut).
    own = track_route(best.snapshots[0], np.vstack([best.xy, scen.goal_xy]), StateValidity(scen.maze, scen.goal_xy))
    row.update(tracking_status=own.status,
               tracking_overhead=path_length(np.vstack([best.xy[:1], own.xy])) / best.length if len(own.actions) else None)
    row.update(_shortcut_row("shortcut", shortcut(best, scen, rounds=rounds), bound))
    row.update(_shortcut_row("hgraph+shortcut", shortcut(hg, scen, rounds=rounds), bound))
    row["wall_s"] = time.perf_counter() - t0
    return row


def _fmt(x, nd=3):
    return "" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"


def _overhead(r: dict) -> str:
    if r.get("tracking_status") == "goal":
        return _fmt(r["tracking_overhead"])
    return f"{r.get('tracking_status')} after {_fmt(r.get('tracking_overhead'))}"


def write_tables(rows: list[dict], out: Path, config: dict) -> None:
    from ditree_gym._io import write_csv, write_json, write_text

    rows = sorted(rows, key=lambda r: (r["problem"].startswith("Unseen"), r["problem"]))
    write_csv(out / "postprocess.csv", rows, sorted({k for r in rows for k in r}, key=lambda k: (k != "problem", k)))
    lines = ["| problem | N | best | shortcut | H-Graph (raw) | H-Graph + shortcut | shortcut s | H-Graph s | "
             "H-Graph+shortcut s | executions tried (sc / hg / hg+sc) | tracking overhead |", "|" + "---|" * 11]
    groups: dict = {"benchmark": [], "unseen": []}
    for r in rows:
        if "best_over_bound" not in r:
            lines.append(f"| {r['problem']} | 0 | {r.get('note', '')} |" + " |" * 8)
            continue
        groups["unseen" if r["problem"].startswith("Unseen") else "benchmark"].append(r)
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
    ap.add_argument("--scenarios", nargs="*", default=SCENARIOS, help="benchmark scenarios (default: all 15)")
    ap.add_argument("--unseen", type=int, default=5, help="generated mazes outside the training set (default 5)")
    ap.add_argument("--pool-budget", type=float, default=60.0, help="CPU seconds per candidate of an unseen maze's pool")
    ap.add_argument("--rounds", type=int, default=None, help="shortcut attempts (default SHORTCUT_ROUNDS)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="results/postprocess")
    args = ap.parse_args(argv)
    from ditree_gym._io import read_json_object, write_json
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
    (out / "rows").mkdir(parents=True, exist_ok=True)
    problems = list(args.scenarios) + [f"Unseen{k}" for k in range(args.unseen)]
    rows, todo = [], []
    for p in problems:
        path = out / "rows" / f"{p}.json"
        saved = read_json_object(path, "row") if path.is_file() else None
        if saved is not None and saved.get("config") == config:
            rows.append(saved["row"])
        else:
            todo.append(p)
    print(f"{len(rows)} problems done, {len(todo)} to run", file=sys.stderr, flush=True)
    with ProcessPoolExecutor(args.workers) as pool:
        futures = {pool.submit(run_problem, p, args.study, str(out), args.pool_budget, rounds): p for p in todo}
        for fut in as_completed(futures):
            p = futures[fut]
            row = fut.result()
            write_json(out / "rows" / f"{p}.json", {"config": config, "row": row})
            rows.append(row)
            write_tables(rows, out, config)
            print(f"{p}: " + ", ".join(f"{k}={_fmt(v) if isinstance(v, float) else v}" for k, v in row.items()
                                      if k.endswith("over_bound")), file=sys.stderr, flush=True)
    write_tables(rows, out, config)
    return 0


if __name__ == "__main__":
    sys.exit(main())

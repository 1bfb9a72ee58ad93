"""Where OMPL's propagations go: env steps served to the planner, simulated, and thrown away (a benchmark).

    python benchmarks/ompl_steps.py [--planners rrt kpiece est] [--scenarios Narrow] [--seed 42]
                                    [--budget 30] [--workers 2] [--out results/ompl_steps]

The peers benchmark (``benchmarks/peers.py``) reports an OMPL planner's env steps as the steps its
propagator served to OMPL. The propagator simulates more than that: it runs a look-ahead chunk of
``LOOKAHEAD_STEPS`` whenever a motion starts, and a motion that collides or flips at its first step
still pays for the chunk (``ditree_gym/planners/ompl.py``). This benchmark plans each
planner x scenario once for ``--budget`` CPU seconds (first solution) and reports, per run: env steps
served and simulated, both per CPU second, the share of simulated steps that reached OMPL, the
look-ahead chunks and the share of them whose first step collided or flipped, and tree size. It
answers whether OMPL's planners are slow at physics or spend it on motions that fail at once.

Outputs in ``<out>``: ``ompl_steps.csv`` and ``ompl_steps.md`` (rewritten atomically at the end), and
``rows/<scenario>/<planner>.json``: each run's row, a job of the one runner (identity: its config), so a
rerun with the same settings plans nothing.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

COLUMNS = ["planner", "scenario", "seed", "budget_s", "success", "cpu_s", "tree_size", "served_steps", "simulated_steps",
           "served_per_cpu_s", "simulated_per_cpu_s", "served_share", "lookaheads", "first_step_failure_share"]


def row_job(*, planner: str, scenario: str, seed: int, budget: float):
    """A runner job: one OMPL run for ``budget`` CPU seconds, its row of env steps served and simulated,
    as a JSON-only product ``{"config": the kwargs, "row": ...}``."""
    from ditree_gym.planners.ompl import OMPLPlanner
    from ditree_gym.budget import Budget
    from ditree_gym.runner import Product

    res = OMPLPlanner(scenario, planner, seed=seed).plan(Budget(budget, None, "cpu"))
    st = res.stats
    _, cpu = res.clock_times("cpu")  # search CPU seconds, as the peers benchmark reads them
    served, simulated = int(st["env_steps"]), int(st["simulated_steps"])
    row = {"planner": planner, "scenario": scenario, "seed": seed, "budget_s": budget, "success": bool(res.success),
           "cpu_s": round(cpu, 2), "tree_size": int(res.tree_size), "served_steps": served,
           "simulated_steps": simulated, "served_per_cpu_s": round(served / cpu, 1),
           "simulated_per_cpu_s": round(simulated / cpu, 1), "served_share": round(served / max(simulated, 1), 3),
           "lookaheads": int(st["lookaheads"]),
           "first_step_failure_share": round(st["first_step_failures"] / max(st["lookaheads"], 1), 3)}
    config = {"planner": planner, "scenario": scenario, "seed": seed, "budget": budget}
    return Product(None, {"config": config, "row": row})


def markdown(rows: list[dict]) -> str:
    lines = ["| planner | scenario | solved | CPU s | tree | served steps / CPU s | simulated steps / CPU s | "
             "served / simulated | look-aheads failing at their first step |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['planner']} | {r['scenario']} | {'yes' if r['success'] else 'no'} | {r['cpu_s']:.1f} | "
                     f"{r['tree_size']} | {r['served_per_cpu_s']:.0f} | {r['simulated_per_cpu_s']:.0f} | "
                     f"{r['served_share']:.0%} | {r['first_step_failure_share']:.0%} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    """``python benchmarks/ompl_steps.py``: the benchmark's command line (the module's docstring)."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--planners", nargs="+", default=["rrt", "kpiece", "est"])
    parser.add_argument("--scenarios", nargs="+", default=["Narrow"])
    parser.add_argument("--seed", type=int, default=42)
    parser.add_argument("--budget", type=float, default=30.0, help="CPU seconds per run")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default="results/ompl_steps")
    args = parser.parse_args(argv)
    if args.budget <= 0 or args.workers < 1:
        parser.error("--budget must be positive and --workers at least 1")
    from ditree_gym._io import write_csv, write_text
    from ditree_gym.envs.scenarios import get_scenario
    from ditree_gym.planners.ompl import import_ompl, planner_class_name

    import_ompl()  # a missing install names the extra before any work starts
    for p in args.planners:
        planner_class_name(p)  # an unknown planner is named now, not inside a worker
    for s in args.scenarios:
        get_scenario(s)
    from ditree_gym import runner
    from ditree_gym.bench import check_run_settings

    check_run_settings(parser, args.workers, args.out)

    out = Path(args.out)
    jobs = [runner.Job(f"rows/{s}/{p}", "ditree_gym.bench.ompl_steps:row_job", config, {"config": config})
            for s in args.scenarios for p in args.planners
            for config in [{"planner": p, "scenario": s, "seed": args.seed, "budget": args.budget}]]
    res = runner.run_all(jobs, out, workers=args.workers, stale="redo", desc="ompl steps")
    print(f"ompl steps: {res['reused']} rows reused, {res['made']} planned", file=sys.stderr)
    rows = [d.sidecar["row"] for d in sorted(res["done"], key=lambda d: jobs.index(d.job))]
    write_csv(out / "ompl_steps.csv", rows, COLUMNS)
    text = markdown(rows)
    write_text(out / "ompl_steps.md", text)
    print(text)
    return 0

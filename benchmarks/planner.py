"""Planner benchmark: the baseline configuration on every scenario x seed (a benchmark, not a test).

    python benchmarks/planner.py [--proposer flow|uniform] [--budget 120] [--scenarios Narrow Shapes2 ...]
                                 [--seeds 42 142 242] [--clock cpu|wall] [--workers 2] [--out runs/benchmarks/planner]

Each run is the baseline agent (``planners/baseline.toml``: DGB 0.85, RS 1) with the given seed and
proposer, on one torch thread, for ``--budget`` seconds on ``--clock`` (cpu by default, as the study). Per run it reports success, time
to the first solution, iterations (edges attempted), tree size, path length and the time breakdown
(proposer / physics / replay check / rest), and the rates (edges/s, env steps/s). Results go to
``<out>/<proposer>/``: every run's result files (``<scenario>/<label>.{npz,json}``, so a rerun skips
finished runs), and ``planner.csv`` + ``planner.json`` (all rows so far, rewritten atomically after
each run). ``--workers 2`` runs two plans side by side in separate processes (timings then share
the machine: compare runs made with the same ``--workers``).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

COLUMNS = ["scenario", "seed", "proposer", "success", "time_to_solution", "wall_time", "iterations", "tree_size",
           "length", "steps", "proposer_s", "physics_s", "replay_s", "rest_s", "edges_per_s", "env_steps_per_s",
           "edges_kept", "edges_collided", "edges_flipped"]


def row_of(scenario: str, seed: int, proposer: str, res: dict) -> dict:
    """The table row of one run, from its sidecar (:meth:`~ditree_gym.planners.results.PlanResult.summary`)."""
    tb, st = res["time_breakdown"], res["stats"]
    search = max(1e-9, res["wall_time"] - tb["replay"])
    return {
        "scenario": scenario, "seed": seed, "proposer": proposer, "success": bool(res["success"]),
        "time_to_solution": None if res["time_to_solution"] is None else round(res["time_to_solution"], 3),
        "wall_time": round(res["wall_time"], 3), "iterations": res["iterations"], "tree_size": res["tree_size"],
        "length": round(res["length"], 3) if res["success"] else None, "steps": res["steps"],
        "proposer_s": round(tb["proposer"], 3), "physics_s": round(tb["physics"], 3), "replay_s": round(tb["replay"], 3),
        "rest_s": round(tb["rest"], 3), "edges_per_s": round(res["iterations"] / search, 2),
        "env_steps_per_s": round(st.get("env_steps", 0) / search, 1), "edges_kept": st.get("edges_kept"),
        "edges_collided": st.get("edges_collided"), "edges_flipped": st.get("edges_flipped"),
    }


def write_tables(rows: list[dict], folder: Path, config: dict) -> None:
    from ditree_gym._io import write_csv, write_json
    from ditree_gym.bench import table_scenarios

    order = table_scenarios()
    rows = sorted(rows, key=lambda r: (order.index(r["scenario"]) if r["scenario"] in order else len(order),
                                       r["scenario"], r["seed"]))
    write_csv(folder / "planner.csv", rows, COLUMNS)
    write_json(folder / "planner.json", {"config": config, "runs": rows})


def print_table(rows: list[dict]) -> None:
    head = (f"{'scenario':<16} {'seed':>5} {'ok':>3} {'t_sol s':>8} {'iters':>6} {'nodes':>6} {'length':>7} "
            f"{'prop s':>7} {'phys s':>7} {'rest s':>7} {'edge/s':>7}")
    print(head)
    print("-" * len(head))
    for r in rows:
        t = "-" if r["time_to_solution"] is None else f"{r['time_to_solution']:.1f}"
        length = "-" if r["length"] is None else f"{r['length']:.1f}"
        print(f"{r['scenario']:<16} {r['seed']:>5} {'y' if r['success'] else 'n':>3} {t:>8} {r['iterations']:>6} "
              f"{r['tree_size']:>6} {length:>7} {r['proposer_s']:>7.2f} {r['physics_s']:>7.2f} {r['rest_s']:>7.2f} "
              f"{r['edges_per_s']:>7.1f}")
    if rows:
        ok = sum(r["success"] for r in rows)
        print(f"\nsolved {ok}/{len(rows)} runs")


def main(argv=None) -> int:
    from ditree_gym.bench import check_run_settings, table_scenarios

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--proposer", choices=["flow", "flow-torch", "uniform"], default="flow")
    parser.add_argument("--budget", type=float, default=120.0, help="seconds per run (default 120)")
    parser.add_argument("--clock", choices=["wall", "cpu"], default="cpu",
                        help="what --budget counts: cpu (default, as the study) or wall")
    parser.add_argument("--scenarios", nargs="+", default=table_scenarios())
    parser.add_argument("--seeds", nargs="+", type=int, default=[42, 142, 242])
    parser.add_argument("--workers", type=int, default=1, help="runs side by side, one process each (default 1)")
    parser.add_argument("--out", default="runs/benchmarks/planner")
    args = parser.parse_args(argv)
    if not (math.isfinite(args.budget) and args.budget > 0) or args.workers < 1:
        parser.error("--budget must be positive and --workers at least 1")
    if any(seed < 0 for seed in args.seeds):
        parser.error(f"--seeds must be non-negative integers, got {args.seeds}")

    from ditree_gym import runner
    from ditree_gym.agents import make_agent
    from ditree_gym.agents.registry import plan_job_of, reuse_plan
    from ditree_gym.envs.scenarios import get_scenario
    from ditree_gym.planners import Budget, load_preset, proposer_factory
    from ditree_gym.planners.proposer import ProposerUnavailable

    try:  # an unknown name fails before anything runs
        scenarios = [get_scenario(name) for name in args.scenarios]
    except KeyError as err:
        parser.error(f"--scenarios: {err.args[0] if err.args else err}")
    try:  # and a proposer that cannot be built here (e.g. no trained sampler shipped)
        proposer_factory(args.proposer)[1](load_preset("baseline")["params"].get("rs", 1.0))
    except ProposerUnavailable as err:
        print(f"planner benchmark: {err}", file=sys.stderr)
        return 2
    check_run_settings(parser, args.workers, args.out)
    folder = Path(args.out) / args.proposer
    budget = Budget(args.budget, None, args.clock)
    config = {"proposer": args.proposer, "budget": args.budget, "clock": args.clock, "agent": "baseline",
              "workers": args.workers, "scenarios": args.scenarios, "seeds": args.seeds, "torch_threads": 1}
    jobs, seed_of = [], {}
    for sc in scenarios:
        for seed in args.seeds:
            agent = make_agent("baseline", proposer=args.proposer, seed=seed, progress=False)
            cand = agent.candidates()[0]
            jobs.append(plan_job_of(agent, sc, cand, budget, f"{sc.name}/{cand.label}"))
            seed_of[jobs[-1].key] = seed
    rows: list[dict] = []

    def add(done):
        scenario = done.job.key.split("/", 1)[0]
        rows.append(row_of(scenario, seed_of[done.job.key], args.proposer, done.sidecar))
        write_tables(rows, folder, config)

    res = runner.run_all(jobs, folder, workers=args.workers, reuse=reuse_plan, on_done=add,
                         desc=f"planner benchmark ({args.proposer})")
    print(f"planner benchmark: {res['reused']} runs reused, {res['made']} planned", file=sys.stderr)
    if res["interrupted"]:
        print(f"\ninterrupted; {len(rows)} finished runs kept in {folder} (rerun to resume)", file=sys.stderr)
    write_tables(rows, folder, config)
    print_table(sorted(rows, key=lambda r: (r["scenario"], r["seed"])))
    print(f"\nwrote {folder / 'planner.csv'} and {folder / 'planner.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

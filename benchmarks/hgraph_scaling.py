"""H-Graph scaling: hybridization time and bridges against pool size, with kinodynamic verification.

    python benchmarks/hgraph_scaling.py [--scenario RandHugeMedium] [--sizes 5 15 45 90] [--budget 120]
                                        [--workers 2] [--study results/study] [--out runs/benchmarks/scaling]

The pool is the factorial design widened to more seeds: seeds 42, 142, ..., (100 k + 42) x DGB 0.15,
0.5, 0.85, as many seeds as the largest size needs, each candidate planned for ``--budget`` CPU
seconds with the shipped sampler (the study's protocol, so the study's own 15 candidates of the
scenario are copied in from ``--study`` and reused rather than planned again). Pools of each size
are nested prefixes of that list in seed order (5 = seed 42's three DGBs and seed 142's first two).
Each pool is fused by :func:`ditree_gym.hybrid.hybridize` with the default configuration, in this
process on one thread; reported per size: successful candidates, H-Graph states, candidate bridges,
bridges verified / rejected, rounds, hybridization seconds (graph + search + verification, the
model load excluded) and the replay check's, length / geodesic bound, gain over the best.

Planning is resumable (candidate files under ``<out>/<scenario>/``); the table is written to
``<out>/scaling.csv``, ``scaling.json`` and ``scaling.md``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

DGBS = (0.15, 0.5, 0.85)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="RandHugeMedium", help="default: the fastest-solving huge maze (long paths)")
    ap.add_argument("--sizes", type=int, nargs="+", default=[5, 15, 45, 90])
    ap.add_argument("--budget", type=float, default=120.0, help="CPU seconds per candidate (the factorial study's)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--study", default="results/study", help="study folder whose factorial candidates are reused")
    ap.add_argument("--out", default="runs/benchmarks/scaling")
    args = ap.parse_args(argv)
    if min(args.sizes) < 2 or args.budget <= 0 or args.workers < 1:
        ap.error("sizes must be >= 2, --budget > 0 and --workers >= 1")
    import torch

    torch.set_num_threads(1)
    from ditree_gym._io import write_csv, write_json, write_text
    from ditree_gym.agents import make_agent
    from ditree_gym.budget import Budget
    from ditree_gym.envs.scenarios import get_scenario
    from ditree_gym.hybrid import hybridize
    from ditree_gym.planners.results import PlanResult
    from ditree_gym.study.analysis import markdown_table
    from ditree_gym.study.catalogue import POOLS

    scen = get_scenario(args.scenario)
    n_seeds = -(-max(args.sizes) // len(DGBS))
    seeds = [42 + 100 * k for k in range(n_seeds)]
    out = Path(args.out)
    folder = out / scen.name
    folder.mkdir(parents=True, exist_ok=True)
    study_folder = Path(args.study) / POOLS["factorial"].study / scen.name
    for src in sorted(study_folder.glob("seed*.json")) if study_folder.is_dir() else []:
        for suffix in (".json", ".npz"):  # reused only if its identity matches (the agent checks)
            dst = folder / (src.stem + suffix)
            if not dst.exists():
                shutil.copy(src.with_suffix(suffix), dst)
    agent = make_agent("factorial", seeds=seeds, dgbs=DGBS, progress=True)
    budget = Budget(args.budget, clock="cpu")
    _plan_parallel(agent, scen, budget, out, args.workers)
    order = [f"seed{s}-dgb{d}-rs1" for s in seeds for d in DGBS]
    cands = [PlanResult.load(folder / label, scenario=scen) for label in order]
    bound = scen.geodesic_lower_bound()
    rows = []
    for size in sorted(args.sizes):
        pool = cands[:size]
        res = hybridize(pool, scen)
        rows.append({"pool_size": size, "successful": res.n_successful,
                     "states": int(sum(len(c.actions) + 1 for c in pool if c.success)),
                     "candidate_bridges": res.candidate_bridges, "bridges_verified": res.bridges_verified,
                     "bridges_rejected": res.bridges_rejected, "rounds": res.rounds, "time_s": round(res.time_s, 2),
                     "replay_s": round(res.replay_time_s, 2), "best_over_bound": round(res.best_individual / bound, 4),
                     "hgraph_over_bound": round(res.length / bound, 4),
                     "gain_vs_best_pct": round(res.gain_vs_best_pct, 2), "fallback": res.fallback})
        print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    cols = list(rows[0])
    write_csv(out / "scaling.csv", rows, cols)
    write_text(out / "scaling.md", f"{scen.name}, {args.budget:g} CPU-s per candidate, one core.\n\n"
               + markdown_table(cols, [[r[c] for c in cols] for r in rows]))
    write_json(out / "scaling.json", {"scenario": scen.name, "budget_cpu_s": args.budget, "rows": rows})
    return 0


def _plan_parallel(agent, scen, budget, out: Path, workers: int) -> None:
    """Plan the agent's missing candidates as plan jobs on ``workers`` processes (the one runner; resumable).

    ``out/<scenario>/<label>``, as the study's folders: the fusion then loads them in-process."""
    from ditree_gym import runner
    from ditree_gym.agents.registry import reuse_plan
    from ditree_gym.study.planning import study_jobs

    def show(done):
        if not done.reused:
            print(f"{done.job.key}: {done.sidecar['status']} {done.sidecar.get('length')}", file=sys.stderr, flush=True)

    res = runner.run_all(study_jobs(agent, budget, [scen]), out, workers=workers, reuse=reuse_plan, on_done=show,
                         progress=False)
    print(f"{res['reused']} candidates saved, {res['made']} planned", file=sys.stderr, flush=True)


if __name__ == "__main__":
    sys.exit(main())

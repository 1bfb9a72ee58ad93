"""H-Graph on pools of other planners' runs: how much it gains where the candidates leave slack (a benchmark).

    python benchmarks/peer_pools.py [--peers results/peers] [--planners ditree rrt ompl-est guided] [--out results/peer_pools]

The pools are the peers benchmark's runs (``benchmarks/peers.py``, saved compact under
``<peers>/runs/<planner>/<scenario>/``): for each planner and scenario, its successful runs over the
benchmark's seeds (3 at most), fused by H-Graph with the study's configuration wherever at least
two succeeded. DiTree's pools of the same seeds are the comparison: the uniform-control RRT's
paths are 2-4x longer than the bound, DiTree's about 1.2x, so the two show H-Graph with much and
with little slack to remove. Every candidate is replayed from the start in a fresh environment when
loaded, and every fused result is replayed too.

Per pool: candidates, best / bound, pool mean / bound, H-Graph / bound (and its raw fused length
before the never-worse rule), gain vs best and vs pool mean (%), bridges verified, fusion CPU
seconds; then kinodynamic shortcutting (:func:`ditree_gym.hybrid.shortcut`, its default
configuration) of the best candidate and of the H-Graph result, over the bound: whether a pool
still leaves H-Graph something that shortcutting one path would not find. The bound is the geodesic
lower bound to the goal *point* (:meth:`~ditree_gym.envs.scenarios.Scenario.geodesic_lower_bound`): a success ends on entering
the 1.8-unit goal disk, so a ratio may fall below 1 (the peers benchmark divides by the bound to the
goal region instead). Rows are saved to ``<out>/rows/<planner>-<scenario>.json`` and reused while their inputs
(the runs' array checksums) and the fusion code (:func:`ditree_gym.hybrid.core.made_with`) are
unchanged; ``peer_pools.csv``/``.md`` are rewritten at the end.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ditree_gym.runner import Job

COLUMNS = ["planner", "scenario", "candidates", "best_over_bound", "pool_mean_over_bound", "hgraph_over_bound",
           "hgraph_raw_over_bound", "gain_vs_best_pct", "gain_vs_pool_mean_pct", "fallback", "bridges_verified",
           "fusion_cpu_s", "shortcut_over_bound", "hgraph_shortcut_over_bound", "shortcut_cpu_s", "fallback_reason"]
#: Bumped when a saved row gains or changes a field, so older rows are made again instead of read short
#: (3: the shortcut columns).
ROW_FORMAT = 3


def pool_job(peers: Path, planner: str, scenario: str) -> Job | None:
    """The runner job of one planner's pool on one scenario (None with fewer than two successes).

    Its identity: the row format, the successful runs' array checksums (each run read and verified
    here once, on the driver, :func:`ditree_gym.store.read`) and the fusion code
    (:func:`~ditree_gym.hybrid.core.made_with`). The job reads the runs from ``peers`` on disk: run it
    on the local backend (a Ray cluster's nodes would need that folder too).
    """
    from ditree_gym import store
    from ditree_gym.hybrid import HybridConfig
    from ditree_gym.hybrid.core import made_with
    from ditree_gym.planners.results import ResultLoadError, checked_sidecar

    folder = peers / "runs" / planner / scenario
    stems = sorted(p.with_suffix("") for p in folder.glob("*.json"))
    runs = [store.read(s, "result", ResultLoadError) for s in stems]
    ok = [saved for saved in runs if checked_sidecar(saved)["success"]]
    if len(ok) < 2:
        return None
    identity = {"format": ROW_FORMAT, "inputs": {saved.stem.name: saved.sha256 for saved in ok},
                "made_with": made_with(HybridConfig())}
    return Job(f"rows/{planner}-{scenario}", "ditree_gym.bench.peer_pools:row_job",
               {"runs": [str(saved.stem.path.resolve()) for saved in ok], "planner": planner, "scenario": scenario,
                "identity": identity}, identity)


def row_job(*, runs: list[str], planner: str, scenario: str, identity: dict):
    """A runner job: H-Graph over the runs ``runs`` (the pool's successful runs, replayed from the start
    when loaded), its row as a JSON-only product ``{**identity, "row": ...}``."""
    import numpy as np

    from ditree_gym.bench.postprocess import problem_scenario
    from ditree_gym.hybrid import HybridConfig, hybridize, shortcut
    from ditree_gym.hybrid.result import gain_pct
    from ditree_gym.planners.results import PlanResult
    from ditree_gym.runner import Product

    scen = problem_scenario(scenario)  # a registered scenario or an unseen maze of the peers benchmark
    cands = [PlanResult.load(Path(s), scenario=scen) for s in runs]  # replayed: states rebuilt and checked
    bound = scen.geodesic_lower_bound()
    lengths = np.array([c.length for c in cands])
    t = time.process_time()
    hg = hybridize(cands, scen, HybridConfig(), baseline_length=None)
    fusion_cpu = time.process_time() - t
    t = time.process_time()
    best = cands[int(np.argmin(lengths))]
    sc_best, sc_hg = shortcut(best, scen), shortcut(hg, scen)
    shortcut_cpu = time.process_time() - t
    row = {"planner": planner, "scenario": scenario, "candidates": len(cands),
           "best_over_bound": float(lengths.min() / bound), "pool_mean_over_bound": float(lengths.mean() / bound),
           "hgraph_over_bound": hg.length / bound,
           "hgraph_raw_over_bound": None if hg.fused_length is None else hg.fused_length / bound,
           "gain_vs_best_pct": gain_pct(float(lengths.min()), hg.length),
           "gain_vs_pool_mean_pct": gain_pct(float(lengths.mean()), hg.length),
           "fallback": bool(hg.fallback), "bridges_verified": hg.bridges_verified, "fusion_cpu_s": fusion_cpu,
           "shortcut_over_bound": sc_best.length / bound, "hgraph_shortcut_over_bound": sc_hg.length / bound,
           "shortcut_cpu_s": shortcut_cpu, "fallback_reason": hg.fallback_reason}
    return Product(None, {**identity, "row": row})


def markdown(rows: list[dict], planners: list[str]) -> str:
    def f(x, nd=3):
        return "-" if x is None else f"{x:.{nd}f}"

    lines = ["H-Graph over each planner's successful peers-benchmark runs (seeds 42/142/242; pools of 2-3), lengths "
             "over the geodesic lower bound to the goal point (a success ends on entering the goal disk, so a ratio "
             "may fall below 1).", "",
             "| planner | scenario | N | best | pool mean | H-Graph (raw) | gain vs best % | gain vs mean % | bridges verified "
             "| shortcut(best) | shortcut(H-Graph) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['planner']} | {r['scenario']} | {r['candidates']} | {f(r['best_over_bound'])} | "
                     f"{f(r['pool_mean_over_bound'])} | {f(r['hgraph_over_bound'])} ({f(r['hgraph_raw_over_bound'])}) | "
                     f"{f(r['gain_vs_best_pct'], 1)} | {f(r['gain_vs_pool_mean_pct'], 1)} | {r['bridges_verified']} | "
                     f"{f(r['shortcut_over_bound'])} | {f(r['hgraph_shortcut_over_bound'])} |")
    fallbacks = [r for r in rows if r["fallback"]]
    if fallbacks:  # H-Graph returned the pool's best candidate: say why, it is the reader's first question
        lines += ["", "Where H-Graph returned the best candidate:"]
        lines += [f"- {r['planner']} {r['scenario']}: {r['fallback_reason']}" for r in fallbacks]
    lines += ["", "| planner | pools | mean best / bound | mean H-Graph / bound | mean gain vs best % | mean gain vs pool mean % "
                  "| mean shortcut(best) / bound | mean shortcut(H-Graph) / bound |",
              "|---|---|---|---|---|---|---|---|"]
    for p in planners:
        rs = [r for r in rows if r["planner"] == p]
        if not rs:
            lines.append(f"| {p} | 0 | - | - | - | - | - | - |")
            continue
        m = {k: sum(r[k] for r in rs) / len(rs) for k in ("best_over_bound", "hgraph_over_bound", "gain_vs_best_pct",
                                                          "gain_vs_pool_mean_pct", "shortcut_over_bound",
                                                          "hgraph_shortcut_over_bound")}
        lines.append(f"| {p} | {len(rs)} | {f(m['best_over_bound'])} | {f(m['hgraph_over_bound'])} | "
                     f"{f(m['gain_vs_best_pct'], 1)} | {f(m['gain_vs_pool_mean_pct'], 1)} | "
                     f"{f(m['shortcut_over_bound'])} | {f(m['hgraph_shortcut_over_bound'])} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--peers", default="results/peers", help="the peers benchmark's output folder")
    parser.add_argument("--planners", nargs="+", default=["ditree", "rrt", "ompl-est"])
    parser.add_argument("--out", default="results/peer_pools")
    args = parser.parse_args(argv)
    peers, out = Path(args.peers), Path(args.out)
    if not (peers / "runs").is_dir():
        parser.error(f"--peers {peers}: no runs/ folder there (run benchmarks/peers.py first)")
    import os

    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)
    from ditree_gym import runner
    from ditree_gym._io import write_csv, write_text
    from ditree_gym.envs.scenarios import load_scenarios

    order = list(load_scenarios())  # the scenario table's order
    jobs = []
    for p in args.planners:
        folder = peers / "runs" / p
        if not folder.is_dir():
            print(f"peer pools: no runs of {p!r} in {peers}", file=sys.stderr)
            continue
        for sc in sorted((d.name for d in folder.iterdir() if d.is_dir()), key=lambda n: order.index(n) if n in order else 99):
            job = pool_job(peers, p, sc)
            if job is not None:
                jobs.append(job)

    def show(done):
        row = done.sidecar["row"]
        print(f"  {row['planner']} {row['scenario']}: {row['candidates']} candidates, gain vs best "
              f"{row['gain_vs_best_pct']:.1f}%", file=sys.stderr)

    # The local backend, one process: the jobs read the peers' runs from disk (see pool_job). A row is
    # reused only when its saved inputs are exactly the job's (exact): a pool that lost a run is fused
    # again, although its other runs' checksums still match.
    res = runner.run_all(jobs, out, stale="redo", exact=True, on_done=show, progress=False, desc="peer pools")
    rows = [d.sidecar["row"] for d in sorted(res["done"], key=lambda d: jobs.index(d.job))]
    write_csv(out / "peer_pools.csv", rows, COLUMNS)
    text = markdown(rows, args.planners)
    write_text(out / "peer_pools.md", text)
    print(text)
    return 0

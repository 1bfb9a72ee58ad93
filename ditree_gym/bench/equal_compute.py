"""Equal-compute comparison: a 15-candidate pool fused by H-Graph against one long planner run (a benchmark).

    python benchmarks/equal_compute.py [--study results/study] [--scenarios RaceTrack ...] [--seed 42]
                                       [--rounds 8] [--workers 2] [--out results/equal_compute]

The question: given the compute a pool costs, is it better spent on 15 short runs and H-Graph, or
on one run that keeps improving? For each scenario the compute is the committed factorial pool's
(``--study``): the sum of its 15 candidates' CPU seconds (each ran at most 120 CPU-s and stopped at
its first solution, so the pool spent far less than 15 x 120 s). Against it, on the same CPU clock:

* ``best of k``: the shortest of the pool's first k candidates (preset order), at their summed CPU;
* ``H-Graph of k`` (k = 5, 10, 15): H-Graph over those candidates, at their CPU plus the fusion's;
* ``one long run``: the baseline (seed ``--seed``, DGB 0.85, RS 1) continued past its first solution
  for the pool's whole compute (:class:`~ditree_gym.planners.rrt.KinodynamicRRT` with
  ``anytime=True``: our RRT, which does not rewire; SST, the planner that would, is not reachable
  from ompl 2.0.1's bindings, see ``ditree_gym/planners/ompl.py``); its curve is the shortest
  solution found by each CPU time (as the planner measured it; the final one is replayed);
* ``shortcut``: kinodynamic shortcutting (:func:`ditree_gym.hybrid.shortcut`) of the pool's best,
  of the H-Graph result and of the long run's result, at their inputs' CPU plus the shortcut's.

Every final length is that of a trajectory replayed from the start in a fresh environment to the
goal, over the scenario's geodesic lower bound. Default scenarios: the six whose factorial best
candidate leaves the most slack over the bound (so there is something to gain).

Resumable, on the one runner (:mod:`ditree_gym.runner`): the long runs are plan jobs saved compact to
``<out>/runs/<scenario>/`` (the agents' resume rule), each scenario's row a job saved to
``<out>/rows/<scenario>.json`` and reused while its settings and the code's identity are unchanged
(only the scenarios whose row is made again have their long run planned or loaded);
``equal_compute.csv``/``.md``/``.png`` are rewritten after each scenario. The row jobs read the study's
pool and the long run from disk: they run on this machine's processes (the local backend).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

from ditree_gym.study.catalogue import POOLS

SCENARIOS = ["RaceTrack", "RandXLarge3", "RandLarge3", "RandXLargeEasy", "Shapes", "Boxes3"]
#: Pool prefixes fused by H-Graph (the full pool last).
HGRAPH_PREFIXES = (5, 10, 15)
COLUMNS = ["scenario", "bound", "pool_cpu_s", "best_over_bound", "hgraph_over_bound", "hgraph_cpu_s",
           "shortcut_over_bound", "shortcut_cpu_s", "hgraph+shortcut_over_bound", "hgraph+shortcut_cpu_s",
           "long_first_over_bound", "long_first_cpu_s", "long_over_bound", "long_improvements", "long_tree_size",
           "long+shortcut_over_bound", "long+shortcut_cpu_s"]


def _cpu(fn, *args, **kwargs):
    """``(fn(...), CPU seconds it took)``."""
    t = time.process_time()
    out = fn(*args, **kwargs)
    return out, time.process_time() - t


def long_run_planner(scenario, seed: int):
    """The one long run's planner: the baseline (DGB 0.85, RS 1, the flow sampler) at ``seed``, anytime."""
    from ditree_gym.planners import proposer_factory
    from ditree_gym.planners.rrt import KinodynamicRRT

    proposer = proposer_factory("flow")[1](1.0)
    return KinodynamicRRT(scenario, proposer, dgb=0.85, seed=seed, anytime=True,
                          record={"agent": "baseline-anytime", "rs": 1.0, "proposer": "flow"})


def long_run_job(*, scenario: str, seed: int, budget: dict):
    """A runner job: the long run on ``scenario`` under ``budget`` (:meth:`Budget.as_dict`), compact."""
    from ditree_gym.budget import Budget
    from ditree_gym.envs.scenarios import get_scenario

    return long_run_planner(get_scenario(scenario), seed).plan(Budget(**budget)).product(compact=True)


def pool_cpu_s(cpu_times) -> list[float]:
    """The pool's compute after each candidate (CPU seconds, summed in preset order)."""
    import numpy as np

    return [float(t) for t in np.cumsum(cpu_times)]


def long_run_of(name: str, study: str, seed: int, key: str):
    """The plan job of the long run on ``name``: its budget the factorial pool's CPU, read from the pool's
    sidecars (a ValueError when the pool is incomplete)."""
    from ditree_gym.budget import Budget
    from ditree_gym.envs.scenarios import get_scenario
    from ditree_gym.planners.results import identity_of, read_sidecar
    from ditree_gym.runner import Job
    from ditree_gym.store import Stem
    from ditree_gym.study import analysis

    scen = get_scenario(name)
    pool = POOLS["factorial"]
    labels, _ = analysis.pool_labels(pool.preset)
    stems = [Path(study) / pool.study / name / label for label in labels]
    missing = [s.name for s in stems if not Stem.of(s).json.is_file()]
    if missing:
        raise ValueError(f"{name}: the factorial pool under {study} is incomplete (missing {', '.join(missing)})")
    budget = Budget(round(pool_cpu_s([read_sidecar(s)["stats"]["cpu_time"] for s in stems])[-1], 1), None, "cpu")
    return Job(key, "ditree_gym.bench.equal_compute:long_run_job", {"scenario": name, "seed": seed, "budget": budget.as_dict()},
               {"params": identity_of(long_run_planner(scen, seed).params(budget))})


def row_job(*, name: str, study: str, long_run: str, rounds: int, config: dict):
    """A runner job: one scenario's row and curves (``long_run``: the saved long run's stem), as a
    JSON-only product ``{"config": config, "result": {"row", "curves"}}``."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)  # the planner benchmarks' setting: a CPU second is one core's
    from ditree_gym.envs.scenarios import get_scenario
    from ditree_gym.hybrid import HybridConfig, hybridize, shortcut
    from ditree_gym.planners.results import PlanResult
    from ditree_gym.runner import Product
    from ditree_gym.study import analysis

    scen = get_scenario(name)
    bound = scen.geodesic_lower_bound()
    data = analysis.load_study_pool(study, "factorial", scen, replay=True)
    if not data.complete:
        raise ValueError(f"{name}: the factorial pool under {study} is incomplete ({len(data.results)}/{len(data.labels)})")
    cands = [data.results[label] for label in data.labels]
    cpu = pool_cpu_s([c.stats["cpu_time"] for c in cands])
    pool_cpu = cpu[-1]

    best_curve = []  # [cpu s, best length / bound] after each candidate
    best = None
    for c, t in zip(cands, cpu):
        if c.success and (best is None or c.length < best.length):
            best = c
        best_curve.append([t, None if best is None else best.length / bound])
    ref = data.results.get(data.reference)
    baseline = ref.length if ref is not None and ref.success else None

    hgraph_curve, hg = [], None
    for k in HGRAPH_PREFIXES:
        succ = [c for c in cands[:k] if c.success]
        if not succ:
            continue
        # Fused here, not loaded from the study, so that its compute is measured (the full pool's
        # result is the study's: same candidates, same config, deterministic).
        hg, t = _cpu(hybridize, succ, scen, HybridConfig(), baseline_length=baseline)
        hgraph_curve.append([float(cpu[k - 1] + t), hg.length / bound, k])
    hg_cpu = hgraph_curve[-1][0] - pool_cpu

    sc_best, t_sc = _cpu(shortcut, best, scen, rounds=rounds)
    sc_hg, t_schg = _cpu(shortcut, hg, scen, rounds=rounds)

    long = PlanResult.load(long_run, scenario=scen)  # replayed from the start
    budget_s = round(pool_cpu, 1)  # the long run's budget (long_run_of)
    improvements = long.stats.get("improvements", [])
    long_curve = [[float(c), float(length) / bound] for c, _, length in improvements]
    row = {"scenario": name, "bound": bound, "pool_cpu_s": pool_cpu, "best_over_bound": best.length / bound,
           "hgraph_over_bound": hg.length / bound, "hgraph_cpu_s": pool_cpu + hg_cpu,
           "shortcut_over_bound": sc_best.length / bound, "shortcut_cpu_s": pool_cpu + t_sc,
           "hgraph+shortcut_over_bound": sc_hg.length / bound, "hgraph+shortcut_cpu_s": pool_cpu + hg_cpu + t_schg,
           "long_first_over_bound": long_curve[0][1] if long_curve else None,
           "long_first_cpu_s": long_curve[0][0] if long_curve else None,
           "long_over_bound": long.length / bound if long.success else None,
           "long_improvements": len(improvements), "long_tree_size": long.tree_size}
    if long.success:
        sc_long, t_scl = _cpu(shortcut, long, scen, rounds=rounds)
        row.update({"long+shortcut_over_bound": sc_long.length / bound, "long+shortcut_cpu_s": budget_s + t_scl})
    else:
        row.update({"long+shortcut_over_bound": None, "long+shortcut_cpu_s": None})
    result = {"row": row, "curves": {"best": best_curve, "hgraph": hgraph_curve, "long": long_curve,
                                     "long_budget_s": budget_s}}
    return Product(None, {"config": config, "result": result})


def _fmt(x, nd=3):
    return "-" if x is None else f"{x:.{nd}f}"


def write_outputs(results: dict, out: Path, scenarios: list[str], config: dict) -> None:
    from ditree_gym._io import write_csv, write_json, write_text

    names = [s for s in scenarios if s in results]
    rows = [results[s]["row"] for s in names]
    write_csv(out / "equal_compute.csv", rows, COLUMNS)
    write_json(out / "equal_compute.json", {"config": config, "scenarios": {s: results[s] for s in names}})
    lines = ["Length / geodesic lower bound at equal compute (CPU seconds on one core; lower is better). The pool's "
             "compute is its 15 candidates' CPU; every method below spends that plus its own post-processing.", "",
             "| scenario | pool CPU s | best of 15 | H-Graph | shortcut of best | H-Graph + shortcut | long run: first | "
             "long run at pool CPU | long run + shortcut | long-run improvements |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['scenario']} | {r['pool_cpu_s']:.0f} | {_fmt(r['best_over_bound'])} | "
                     f"{_fmt(r['hgraph_over_bound'])} (+{r['hgraph_cpu_s'] - r['pool_cpu_s']:.0f} s) | "
                     f"{_fmt(r['shortcut_over_bound'])} (+{r['shortcut_cpu_s'] - r['pool_cpu_s']:.0f} s) | "
                     f"{_fmt(r['hgraph+shortcut_over_bound'])} (+{r['hgraph+shortcut_cpu_s'] - r['pool_cpu_s']:.0f} s) | "
                     f"{_fmt(r['long_first_over_bound'])} at {_fmt(r['long_first_cpu_s'], 0)} s | "
                     f"{_fmt(r['long_over_bound'])} | {_fmt(r['long+shortcut_over_bound'])} | {r['long_improvements']} |")
    if rows:
        def mean(k):
            v = [r[k] for r in rows if r[k] is not None]
            return sum(v) / len(v) if v else None

        lines.append(f"| **mean ({len(rows)})** | {mean('pool_cpu_s'):.0f} | {_fmt(mean('best_over_bound'))} | "
                     f"{_fmt(mean('hgraph_over_bound'))} | {_fmt(mean('shortcut_over_bound'))} | "
                     f"{_fmt(mean('hgraph+shortcut_over_bound'))} | {_fmt(mean('long_first_over_bound'))} | "
                     f"{_fmt(mean('long_over_bound'))} | {_fmt(mean('long+shortcut_over_bound'))} | |")
    write_text(out / "equal_compute.md", "\n".join(lines) + "\n")
    if names:
        write_figure({s: results[s] for s in names}, out / "equal_compute.png")


def write_figure(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ditree_gym.render import save_figure

    n = len(results)
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.3 * rows), squeeze=False)
    for ax, (name, res) in zip(axes.flat, results.items()):
        r, c = res["row"], res["curves"]
        best = [(t, y) for t, y in c["best"] if y is not None]
        if best:
            ax.step(*zip(*best), where="post", color="tab:blue", label="best of k")
        if c["hgraph"]:
            ax.plot([p[0] for p in c["hgraph"]], [p[1] for p in c["hgraph"]], "o-", color="tab:orange", label="H-Graph of k")
        if c["long"]:
            pts = c["long"] + [[c["long_budget_s"], c["long"][-1][1]]]
            ax.step([p[0] for p in pts], [p[1] for p in pts], where="post", color="tab:green", label="one long run")
        for key, marker, colour, label in (("shortcut", "s", "tab:blue", "best + shortcut"),
                                           ("hgraph+shortcut", "D", "tab:orange", "H-Graph + shortcut"),
                                           ("long+shortcut", "^", "tab:green", "long run + shortcut")):
            if r.get(f"{key}_over_bound") is not None:
                ax.plot(r[f"{key}_cpu_s"], r[f"{key}_over_bound"], marker, color=colour, mfc="none", ms=7, label=label)
        ax.axvline(r["pool_cpu_s"], color="grey", lw=0.8, ls=":")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("CPU s (one core)", fontsize=8)
        ax.set_ylabel("length / bound", fontsize=8)
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=6, loc="upper right")
    fig.suptitle("Equal compute: the pool's CPU (dotted) spent on 15 runs + H-Graph, or on one long run", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--study", default="results/study", help="study folder with the factorial pools")
    parser.add_argument("--scenarios", nargs="+", default=SCENARIOS)
    parser.add_argument("--seed", type=int, default=42, help="the long run's seed (default 42, the baseline's)")
    parser.add_argument("--rounds", type=int, default=None, help="shortcut attempts (default: SHORTCUT_ROUNDS)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default="results/equal_compute")
    args = parser.parse_args(argv)

    from ditree_gym.envs.scenarios import get_scenario
    from ditree_gym.hybrid.params import SHORTCUT_ROUNDS

    if args.workers < 1 or args.seed < 0 or len(set(args.scenarios)) < len(args.scenarios):
        parser.error("--workers must be at least 1, --seed non-negative, and --scenarios must not repeat")
    try:
        for s in args.scenarios:
            get_scenario(s)
    except KeyError as err:
        parser.error(str(err.args[0] if err.args else err))
    if not (Path(args.study) / POOLS["factorial"].study).is_dir():
        parser.error(f"--study {args.study}: no factorial study there (run `ditree-gym study factorial` first)")
    rounds = SHORTCUT_ROUNDS if args.rounds is None else args.rounds
    if rounds < 1:
        parser.error("--rounds must be at least 1")
    from ditree_gym.bench import check_run_settings

    check_run_settings(parser, args.workers, args.out)

    out = Path(args.out)
    from ditree_gym import runner, store
    from ditree_gym.agents.registry import reuse_plan
    from ditree_gym.hybrid.core import code_identity

    # What a row depends on (one made otherwise is run again; the long runs resume by their own identity).
    config = {"study": args.study, "seed": args.seed, "rounds": rounds, "hgraph_prefixes": list(HGRAPH_PREFIXES),
              "clock": "cpu", "torch_threads": 1, **code_identity()}
    identity = {"config": config}
    todo = [s for s in args.scenarios if store.reuse(out / "rows" / s, identity, stale="redo") is None]
    print(f"equal compute: {len(args.scenarios) - len(todo)} scenarios done in {out}, {len(todo)} to run",
          file=sys.stderr)
    try:
        plans = {s: long_run_of(s, args.study, args.seed, f"runs/{s}/anytime-seed{args.seed}") for s in todo}
    except ValueError as err:
        parser.error(str(err))
    # The long runs first (plan jobs), then the rows, which read them (and the study) from disk: the
    # local backend, this machine's processes.
    res = runner.run_all(plans.values(), out, workers=args.workers, reuse=reuse_plan, desc="equal compute: long runs")
    if plans:
        print(f"equal compute: {res['reused']} long runs reused, {res['made']} planned", file=sys.stderr)
    if res["interrupted"]:
        print(f"\ninterrupted; the finished long runs are kept in {out} (rerun to resume)", file=sys.stderr)
        return 0
    jobs = [runner.Job(f"rows/{s}", "ditree_gym.bench.equal_compute:row_job",
                       {"name": s, "study": args.study, "rounds": rounds, "config": config,
                        "long_run": str((out / plans[s].key).resolve()) if s in plans else ""}, identity)
            for s in args.scenarios]
    results = {}

    def finish(done):
        s = done.job.kwargs["name"]
        results[s] = done.sidecar["result"]
        if not done.reused:
            write_outputs(results, out, args.scenarios, config)
            print(f"  {s}: done", file=sys.stderr)

    res = runner.run_all(jobs, out, workers=args.workers, stale="redo", on_done=finish, desc="equal compute")
    if res["interrupted"]:
        print(f"\ninterrupted; {len(results)} finished rows kept in {out} (rerun to resume)", file=sys.stderr)
    write_outputs(results, out, args.scenarios, config)
    print((out / "equal_compute.md").read_text() if results else "no results")
    return 0

"""Speed of the DiTree planner, old and new side by side (issue 22; a benchmark, never a test).

    python benchmarks/speed.py --compare                       # rev1 and rev2 on 15 scenarios x 3 seeds
    python benchmarks/speed.py --compare --old-tree /tmp/old   # and "old": another checkout's code
    python benchmarks/speed.py --compare --scenarios Narrow Shapes2 --seeds 42 --budget 60   # a sample

Each problem (scenario, seed) is planned by every arm, each run in a fresh Python process with one
torch / BLAS thread (so that no arm inherits another's caches or imports), at the baseline's DGB
0.85, RS 1, portable ``flow`` proposer (unless the arm says otherwise), stopping at the first solution within ``--budget`` CPU
seconds. The arms:

* ``rev1``: planner revision 1, 16 edges in flight: the committed study's algorithm, this code;
* ``rev2``: planner revision 2 (one edge at a time; a node whose edges keep failing is retired,
  ``planners/params.py``);
* ``rev1-batch1``: revision 1 with one edge in flight (what revision 2 adds beyond that);
* ``guided``: the guided agents' planner (revision 2 with workspace guidance,
  :mod:`ditree_gym.planners.guidance`, the sampler in ``GUIDED_EULER_STEPS`` Euler steps; beyond
  the paper);
* ``guided-torch``: the same with the float32 torch sampler (``flow-torch``), whose bits follow the
  CPU: what portability costs the guided planner;
* ``old`` (with ``--old-tree DIR``): revision 1 run by the code in ``DIR`` (e.g. ``git archive
  b78259b ditree_gym envs planners | tar -x -C DIR``), to measure code changes that keep trajectories.

``--unseen K`` adds the first K generated mazes of ``benchmarks/postprocess.py``
(:func:`ditree_gym.bench.postprocess.unseen_scenario`, mazes no model saw) as problems ``Unseen<k>``,
for every arm but ``old`` (another checkout need not generate the same maze); the table gives them
their own summary.

Every run is a job of the one runner (:mod:`ditree_gym.runner`): a JSON-only product
``<out>/runs/<arm>/<scenario>/seed<seed>.json`` holding its config and row, so a rerun with the same
settings plans nothing, ``--workers 2`` runs two plans side by side (each on its own clock: the
budget and the figures are CPU seconds of the planning process), and Ctrl-C keeps what finished.
Per run: success, CPU and elapsed time to the first solution, CPU time of the search, rounds
(sampler calls), env steps simulated, path steps, length. The table (``<out>/speed.md``, rewritten
atomically) gives per arm the success count, TTS quartiles (an unsolved run counts as never
solved), env steps per CPU-s of search and per solution.

The worker side (:func:`run_one`) imports, for the ``old`` arm, only ``ditree_gym.planners.proposer``
and ``ditree_gym.planners.rrt``, which every checkout has, because that arm runs this file as a
script on another checkout's package; the guided arms plan with the agents' own planner builder
(:class:`ditree_gym.agents.base.RunConfig`) and the unseen mazes come from this checkout's bench.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
from pathlib import Path

SEEDS = [42, 142, 242]
ARMS = {"old": {"revision": 1}, "rev1": {"revision": 1}, "rev1-batch1": {"revision": 1, "batch": 1},
        "rev2": {"revision": 2}, "guided": {"revision": 2, "guided": True},
        "guided-torch": {"revision": 2, "guided": True, "proposer": "flow-torch"}}
#: Problem names of the generated mazes (``Unseen<k>``, :func:`ditree_gym.bench.postprocess.unseen_scenario`).
UNSEEN_PREFIX = "Unseen"


def problem_scenario(name: str):
    """What the planner is given for a problem name: a registered scenario's name as it is, the k-th
    generated maze's scenario for ``Unseen<k>`` (:func:`ditree_gym.bench.postprocess.problem_scenario`,
    imported only then: the worker of the old arm imports nothing of this checkout's bench)."""
    if not name.startswith(UNSEEN_PREFIX):
        return name
    from ditree_gym.bench.postprocess import problem_scenario as resolve

    return resolve(name)


def arm_identity(arm: str) -> dict:
    """What a run's identity adds to its config for ``arm``: the guided arms' sampler Euler steps (a guided
    row planned with other steps is another run, made again); nothing for the others, whose rows keep
    the identity they were saved with."""
    if not ARMS[arm].get("guided"):
        return {}
    from ditree_gym.planners.params import GUIDED_EULER_STEPS

    return {"guided_euler_steps": GUIDED_EULER_STEPS}


def run_one(scenario: str, seed: int, arm: str, budget: float, dgb: float, physics_threads: int) -> dict:
    """One plan in this process (the subprocess of :func:`speed_job`); returns its row."""
    import time

    from ditree_gym.budget import Budget
    from ditree_gym.planners.proposer import proposer_factory
    from ditree_gym.planners.rrt import KinodynamicRRT

    kwargs = {} if arm == "old" else dict(ARMS[arm])
    name = kwargs.pop("proposer", "flow")
    if physics_threads > 1 and arm != "old":  # the old code may not know it (it changes no result)
        kwargs["physics_threads"] = physics_threads
    if kwargs.get("guided"):
        # The guided agents' own planner builder, so that the arm is what the agent plans (its
        # sampler's Euler steps included, GUIDED_EULER_STEPS).
        from ditree_gym.agents.base import RunConfig, RunSpec
        from ditree_gym.robots import robot_spec

        planner = RunConfig("guided", "rrt", problem_scenario(scenario), RunSpec(seed, dgb, 1.0), name, robot_spec(),
                            tuple(kwargs.items())).build()
    else:
        # Only this checkout generates the unseen mazes (the old arm never plans them: see main).
        planner = KinodynamicRRT(scenario if arm == "old" else problem_scenario(scenario), proposer_factory(name)[1](1.0),
                                 dgb=dgb, seed=seed, **kwargs)
    c0, w0 = time.process_time(), time.perf_counter()
    res = planner.plan(Budget(seconds=budget, clock="cpu"))
    s = res.stats
    return {"scenario": scenario, "seed": seed, "arm": arm, "success": bool(res.success),
            "tts_cpu": s.get("cpu_time_to_solution"), "tts_wall": res.time_to_solution,
            "search_cpu": s["cpu_time"], "plan_cpu": time.process_time() - c0, "plan_wall": time.perf_counter() - w0,
            "rounds": s["rounds"], "iterations": res.iterations, "env_steps": s["env_steps"],
            "path_steps": len(res.actions), "length": float(res.length), "batch": planner.batch,
            "edges_kept": s["edges_kept"], "edges_collided": s["edges_collided"], "edges_flipped": s["edges_flipped"],
            "nodes_retired": s.get("nodes_retired", 0),
            "breakdown": {k: round(v, 3) for k, v in res.time_breakdown.items()}}


def speed_job(*, scenario: str, seed: int, arm: str, budget: float, dgb: float, physics_threads: int,
              old_tree: str | None = None):
    """A runner job: :func:`run_one` in a fresh process (on ``old_tree``'s package for the ``old`` arm),
    as a JSON-only product ``{"config": the kwargs, "row": ...}``."""
    import ditree_gym
    from ditree_gym.runner import Product

    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    # The old arm runs the old tree's package; the others the package this process runs (a frozen
    # copy of the code stays the code measured even while the working tree is edited).
    env["PYTHONPATH"] = old_tree if arm == "old" else str(Path(ditree_gym.__file__).resolve().parents[1])
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", scenario, str(seed), arm, "--budget", str(budget),
           "--dgb", str(dgb), "--physics-threads", str(physics_threads)]
    # The old arm runs from "/" so that this checkout (the current folder) is not on its path.
    out = subprocess.run(cmd, env=env, cwd="/" if arm == "old" else None, capture_output=True, text=True,
                         preexec_fn=_die_with_parent)
    if out.returncode != 0:
        raise RuntimeError(f"{arm} {scenario} seed {seed} failed:\n{out.stderr[-3000:]}")
    row = json.loads(out.stdout.strip().splitlines()[-1])
    config = {"scenario": scenario, "seed": seed, "arm": arm, "budget": budget, "dgb": dgb,
              "physics_threads": physics_threads, "old_tree": old_tree}
    return Product(None, {"config": config, **arm_identity(arm), "row": row})


def _die_with_parent() -> None:
    """In the plan's process, before it starts (Linux): killed when the runner's worker that waits
    for it is stopped (Ctrl-C terminates the workers), instead of planning on unseen."""
    try:
        import ctypes
        import signal

        ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux: the plan may outlive an interrupted run
        pass


def quartiles(values: list[float]) -> tuple[float, float, float]:
    """q1, median, q3; an unsolved run (inf) counts as slower than every solved one (a quartile that
    falls on or beside one is inf)."""
    import numpy as np

    big = 1e12
    a = np.minimum(np.asarray(values, dtype=float), big)
    return tuple(float("inf") if v > big / 1e3 else float(v) for v in (np.percentile(a, q) for q in (25, 50, 75)))


def table(rows: list[dict], budget: float) -> str:
    """The markdown table: one line per arm (the benchmark scenarios, then the unseen mazes if any),
    then one per problem (TTS and length per arm)."""
    arms = [a for a in ARMS if any(r["arm"] == a for r in rows)]
    problems = sorted({(r["scenario"], r["seed"]) for r in rows}, key=lambda p: (p[0].startswith(UNSEEN_PREFIX), p))
    unseen = [r for r in rows if r["scenario"].startswith(UNSEEN_PREFIX)]
    lines = [f"Budget {budget:g} CPU-s per run, first solution; {len(problems)} problems; one process per run, "
             f"one thread.", ""]

    def fmt(v):
        return f">{budget:g}" if v == math.inf else f"{v:.1f}"

    for title, group in (("benchmark scenarios", [r for r in rows if r not in unseen]), ("unseen generated mazes", unseen)):
        if not group:
            continue
        if unseen:
            lines += [f"**{title}** ({len({(r['scenario'], r['seed']) for r in group})} problems)", ""]
        lines += _summary_lines(group, arms, fmt) + [""]
    lines.pop()
    lines += ["", "| scenario | seed | " + " | ".join(f"{a} TTS | {a} len" for a in arms) + " |",
              "| --- | ---: | " + " | ".join("---: | ---:" for _ in arms) + " |"]
    for sc, seed in problems:
        cells = []
        for arm in arms:
            r = next((r for r in rows if r["arm"] == arm and r["scenario"] == sc and r["seed"] == seed), None)
            if r is None:
                cells += ["-", "-"]
            elif r["success"]:
                cells += [f"{r['tts_cpu']:.1f}", f"{r['length']:.2f}"]
            else:
                cells += [fmt(math.inf), "-"]
        lines.append(f"| {sc} | {seed} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _summary_lines(rows: list[dict], arms: list[str], fmt) -> list[str]:
    """One line per arm (of those with rows here): success, TTS quartiles and the step counts."""
    lines = ["| arm | runs | solved | TTS q1 | TTS median | TTS q3 | elapsed TTS median | env steps / CPU-s "
             "| env steps / solution | sampler calls / solution |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for arm in arms:
        rs = [r for r in rows if r["arm"] == arm]
        if not rs:
            continue
        tts = [r["tts_cpu"] if r["success"] else math.inf for r in rs]
        wall = [r["tts_wall"] if r["success"] else math.inf for r in rs]
        solved = [r for r in rs if r["success"]]
        steps_per_s = sum(r["env_steps"] for r in rs) / max(1e-9, sum(r["search_cpu"] for r in rs))
        per_sol = sum(r["env_steps"] for r in solved) / max(1, len(solved))
        calls = sum(r["rounds"] for r in solved) / max(1, len(solved))
        q1, q2, q3 = quartiles(tts)
        lines.append(f"| {arm} | {len(rs)} | {len(solved)} | {fmt(q1)} | {fmt(q2)} | {fmt(q3)} | "
                     f"{fmt(quartiles(wall)[1])} | {steps_per_s:.0f} | {per_sol:.0f} | {calls:.0f} |")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="benchmarks/speed.py", description=__doc__.split("\n")[0])
    ap.add_argument("--compare", action="store_true", help="run the arms side by side (rev1, rev2, and old with --old-tree)")
    ap.add_argument("--arms", nargs="+", default=None, choices=list(ARMS))
    ap.add_argument("--scenarios", nargs="+", default=None, help="default: the 15 in table order")
    ap.add_argument("--seeds", nargs="+", type=int, default=SEEDS)
    ap.add_argument("--unseen", type=int, default=0, metavar="K",
                    help="also the first K generated mazes of benchmarks/postprocess.py (every arm but old)")
    ap.add_argument("--budget", type=float, default=120.0, help="CPU seconds per run (default 120)")
    ap.add_argument("--dgb", type=float, default=0.85)
    ap.add_argument("--physics-threads", type=int, default=1)
    ap.add_argument("--old-tree", default=None, help="a checkout whose code runs the 'old' arm (revision 1)")
    ap.add_argument("--workers", type=int, default=1, help="plans side by side (each on its own CPU clock)")
    ap.add_argument("--out", default="runs/benchmarks/speed")
    ap.add_argument("--worker", nargs=3, metavar=("SCENARIO", "SEED", "ARM"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        sc, seed, arm = args.worker
        print(json.dumps(run_one(sc, int(seed), arm, args.budget, args.dgb, args.physics_threads)), flush=True)
        return 0
    from ditree_gym import runner
    from ditree_gym._io import write_text
    from ditree_gym.bench import table_scenarios

    if not args.compare:
        ap.error("nothing to do: give --compare")
    arms = args.arms or (["old", "rev1", "rev2"] if args.old_tree else ["rev1", "rev2"])
    if "old" in arms and not args.old_tree:
        ap.error("the 'old' arm needs --old-tree DIR")
    old_tree = None if args.old_tree is None else str(Path(args.old_tree).resolve())
    if old_tree is not None and not (Path(old_tree) / "ditree_gym" / "planners" / "rrt.py").is_file():
        ap.error(f"--old-tree {args.old_tree}: no ditree_gym/planners/rrt.py there")
    from ditree_gym.bench.postprocess import UNSEEN_SPECS

    if not 0 <= args.unseen <= len(UNSEEN_SPECS):
        ap.error(f"--unseen must be between 0 and {len(UNSEEN_SPECS)}, got {args.unseen}")
    scenarios = args.scenarios or table_scenarios()
    unseen = [f"{UNSEEN_PREFIX}{k}" for k in range(args.unseen)]
    jobs = []
    for seed in args.seeds:  # problem-major: a problem's arms run one after another, under like conditions
        for sc in scenarios + unseen:
            for arm in arms:
                if arm == "old" and sc in unseen:
                    continue
                kw = {"scenario": sc, "seed": seed, "arm": arm, "budget": args.budget, "dgb": args.dgb,
                      "physics_threads": args.physics_threads, "old_tree": old_tree if arm == "old" else None}
                jobs.append(runner.Job(f"runs/{arm}/{sc}/seed{seed}", "ditree_gym.bench.speed:speed_job", kw,
                                       {"config": kw, **arm_identity(arm)}))
    out = Path(args.out)
    rows: list[dict] = []

    def on_done(done):
        rows.append(done.sidecar["row"])
        if not done.reused:
            r = done.sidecar["row"]
            tts = f"{r['tts_cpu']:6.2f}" if r["success"] else "   -  "
            print(f"{r['arm']:5s} {r['scenario']:16s} {r['seed']:4d} {'ok ' if r['success'] else 'FAIL'} TTS {tts} "
                  f"CPU-s  {r['rounds']:5d} calls  {r['env_steps']:6d} steps  len {r['length']:.2f}", flush=True)

    try:
        res = runner.run_all(jobs, out, workers=args.workers, stale="redo", desc="speed", on_done=on_done)
    except runner.RunnerError as err:
        print(f"speed: {err}", file=sys.stderr)
        return 2
    text = table(rows, args.budget)
    write_text(out / "speed.md", text)
    print(text)
    print(f"{res['reused']} runs already in {out}, {res['made']} planned", file=sys.stderr)
    return 130 if res["interrupted"] else 0


if __name__ == "__main__":
    sys.exit(main())

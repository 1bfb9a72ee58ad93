"""Planner memory: peak resident memory of one long run, and a fingerprint of what it returned.

    python benchmarks/memory.py [--scenario RandXLarge2] [--rs 0.25] [--iterations 110805 | --budget 500]
                                [--out runs/benchmarks/memory.json]

One DiTree run (seed 42, DGB 0.85, the given RS, the shipped sampler, one torch thread) in this
process; afterwards it prints and writes (atomically) the peak resident set size of the process
(``ru_maxrss``: the interpreter, torch, MuJoCo and the sampler included), the tree size, and SHA-256
digests of the returned actions and states. The defaults are the RS study's candidate that used
its whole 500 s without reaching the goal (RandXLarge2, RS 0.25: 110,805 edges attempted, 5,685
nodes): the largest tree of the study. Under ``--iterations`` the run is the same on any code
revision that keeps the planner's semantics, so running this script with ``PYTHONPATH`` pointing at
an older checkout compares memory at identical trajectories (the digests must match).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import sys
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="RandXLarge2")
    ap.add_argument("--rs", type=float, default=0.25)
    ap.add_argument("--iterations", type=int, default=None, help="edges attempted (default 110805 unless --budget)")
    ap.add_argument("--budget", type=float, default=None, help="CPU seconds instead of an iteration count")
    ap.add_argument("--out", default=None, help="also write the numbers to this JSON file")
    args = ap.parse_args(argv)
    if args.iterations is None and args.budget is None:
        args.iterations = 110805
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import numpy as np
    import torch

    torch.set_num_threads(1)
    from ditree_gym.agents import make_agent
    from ditree_gym.budget import Budget
    from ditree_gym.envs.scenarios import get_scenario

    # Every setting named before the run, which takes minutes; with what an older checkout has too
    # (this script runs on one through PYTHONPATH).
    if not 0.0 <= args.rs <= 1.0:
        ap.error(f"--rs must be a number in [0, 1], got {args.rs}")
    try:
        get_scenario(args.scenario)
    except KeyError as err:
        ap.error(f"--scenario: {err.args[0] if err.args else err}")
    try:
        budget = (Budget(args.budget, args.iterations, clock="cpu") if args.budget is not None
                  else Budget(None, args.iterations))
    except ValueError as err:
        ap.error(f"--budget/--iterations: {err}")

    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    agent = make_agent("baseline", seed=42, dgb=0.85, rs=args.rs, progress=False)
    t0 = time.process_time()
    res = agent.plan(args.scenario, budget)
    row = {
        "scenario": args.scenario, "rs": args.rs, "iterations": res.iterations, "tree_size": res.tree_size,
        "status": res.status, "cpu_s": round(time.process_time() - t0, 1),
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "rss_before_planning_mb": round(base / 1024, 1),
        "actions_sha256": hashlib.sha256(np.ascontiguousarray(res.actions, dtype=np.float64).tobytes()).hexdigest()[:16],
        "states_sha256": hashlib.sha256(np.ascontiguousarray(res.snapshots, dtype=np.float64).tobytes()).hexdigest()[:16],
        "code": os.environ.get("PYTHONPATH", "installed package"),
    }
    print(json.dumps(row, indent=2))
    if args.out:
        from ditree_gym._io import write_json

        write_json(args.out, row)
    return 0


if __name__ == "__main__":
    sys.exit(main())

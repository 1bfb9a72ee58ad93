"""The cost of portable numerics: the sampler, the expert and short plans, torch against portable, side by side.

    python benchmarks/numerics.py --out results/numerics

Writes ``numerics.json`` and ``numerics.md`` to ``--out`` (default ``runs/benchmarks/numerics``: the
committed ``results/numerics`` is rewritten only when named). Everything runs in this one process on
one thread (OpenBLAS and torch limited to one), alternating the two numerics call by call so that a
change of machine load hits both alike; figures are medians. The plans use an iteration budget, so both
numerics do the same number of sampler calls (their trees differ: a plan's digest depends on its
numerics); what is compared is CPU seconds per sampler call and per plan. The portable sampler is
also timed on numpy's product kernel beside the default one (``ditree_gym.numerics.set_kernel``:
the same bits), and the report names the kernel every portable figure was made on.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads OpenBLAS

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from ditree_gym._io import check_out_folder, write_json, write_text  # noqa: E402
from ditree_gym.bench import at_least_one  # noqa: E402


def _median_cpu(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        times.append(time.process_time() - t0)
    return float(np.median(times))


def sampler_rows(batches, repeats: int) -> list[dict]:
    from ditree_gym import numerics as nx
    from ditree_gym.sampler.sampler import FlowSampler

    kernel = nx.prepare_kernel()  # numba's import and code load stay outside the timings
    torch_s = FlowSampler.load(numerics="torch")
    port_s = torch_s.with_numerics("portable")
    rng = np.random.default_rng(0)
    rows = []
    for b in batches:
        cond = rng.standard_normal((b, torch_s.net.config["cond_dim"])).astype(np.float32)
        maps = (rng.random((b, 20, 20)) < 0.25).astype(np.float32)
        t_torch, t_port, t_cached, t_numpy = [], [], [], []
        for _ in range(repeats):  # alternate: the two see the same machine
            t_torch.append(_median_cpu(lambda: torch_s.sample(cond, maps, np.random.default_rng(1)), 1))
            port_s.portable_net._map_cache.clear()
            t_port.append(_median_cpu(lambda: port_s.sample(cond, maps, np.random.default_rng(1)), 1))
            t_cached.append(_median_cpu(lambda: port_s.sample(cond, maps, np.random.default_rng(1)), 1))
            nx.set_kernel("numpy")
            port_s.portable_net._map_cache.clear()
            t_numpy.append(_median_cpu(lambda: port_s.sample(cond, maps, np.random.default_rng(1)), 1))
            nx.set_kernel(kernel)
        rows.append({"batch": b, "torch_ms": 1e3 * float(np.median(t_torch)), "portable_ms": 1e3 * float(np.median(t_port)),
                     "portable_cached_maps_ms": 1e3 * float(np.median(t_cached)), "kernel": kernel,
                     "portable_numpy_kernel_ms": 1e3 * float(np.median(t_numpy))})
    return rows


def expert_row(repeats: int) -> dict:
    from ditree_gym.expert.policy import ExpertPolicy

    pols = {n: ExpertPolicy.load(numerics=n) for n in ("torch", "portable")}
    rng = np.random.default_rng(2)
    qpos = rng.standard_normal(15)
    qpos[3:7] /= np.linalg.norm(qpos[3:7])
    qvel, goal = rng.standard_normal(14), rng.standard_normal(2)
    out = {}
    for name, pol in pols.items():
        out[f"{name}_us"] = 1e6 * _median_cpu(lambda: [pol.act(qpos, qvel, goal) for _ in range(100)], repeats) / 100
    return out


def plan_rows(scenarios, iterations: int) -> list[dict]:
    from ditree_gym.budget import Budget
    from ditree_gym.planners.proposer import proposer_factory
    from ditree_gym.planners.rrt import KinodynamicRRT

    rows = []
    for scen in scenarios:
        for name in ("flow-torch", "flow"):
            proposer = proposer_factory(name)[1](1.0)
            t0 = time.process_time()
            res = KinodynamicRRT(scen, proposer, dgb=0.85, seed=42).plan(Budget(iterations=iterations))
            cpu = time.process_time() - t0
            calls = res.stats["proposer_calls"]
            rows.append({"scenario": scen, "proposer": name, "iterations": iterations, "calls": calls,
                         "cpu_s": cpu, "proposer_s": res.time_breakdown["proposer"],
                         "proposer_ms_per_call": 1e3 * res.time_breakdown["proposer"] / max(1, calls),
                         "physics_s": res.time_breakdown["physics"]})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("runs/benchmarks/numerics"),
                    help="output folder (default: %(default)s; the committed table is results/numerics)")
    ap.add_argument("--repeats", type=at_least_one, default=15, help="timed repeats per figure (default: %(default)s)")
    ap.add_argument("--scenarios", nargs="+", default=["Narrow", "Shapes2", "Boxes2", "RandHugeMedium"],
                    help="scenarios of the short plans (default: %(default)s)")
    ap.add_argument("--iterations", type=at_least_one, default=48, help="edges per plan (default: %(default)s)")
    args = ap.parse_args(argv)
    from ditree_gym.envs.scenarios import get_scenario

    try:  # before minutes of timing
        for name in args.scenarios:
            get_scenario(name)
    except KeyError as err:
        ap.error(f"--scenarios: {err.args[0] if err.args else err}")
    try:
        check_out_folder(args.out)
    except ValueError as err:
        ap.error(f"--out: {err}")
    import torch

    torch.set_num_threads(1)
    from ditree_gym.numerics import platform_record

    sampler = sampler_rows((1, 16, 64), args.repeats)
    expert = expert_row(args.repeats)
    plans = plan_rows(args.scenarios, args.iterations)
    report = {"machine": platform_record(), "threads": 1, "kernel": sampler[0]["kernel"], "sampler": sampler,
              "expert": expert, "plans": plans}
    write_json(args.out / "numerics.json", report)
    lines = ["# The cost of portable numerics", "",
             f"Made by `python benchmarks/numerics.py --out {args.out}` on {report['machine']['cpu']} "
             f"({report['machine']['machine']}, one thread, CPU time, medians of {args.repeats}; portable products on the "
             f"{report['kernel']} kernel).", "",
             f"| sampler call, batch | torch ms | portable ms ({sampler[0]['kernel']} kernel) | portable, maps seen before | "
             "portable / torch | portable ms, numpy kernel |",
             "|---|---|---|---|---|---|"]
    for r in sampler:
        lines.append(f"| {r['batch']} | {r['torch_ms']:.2f} | {r['portable_ms']:.2f} | {r['portable_cached_maps_ms']:.2f} | "
                     f"{r['portable_ms'] / r['torch_ms']:.2f} | {r['portable_numpy_kernel_ms']:.2f} |")
    lines += ["", f"Expert action (batch 1): torch {expert['torch_us']:.0f} us, portable {expert['portable_us']:.0f} us "
              f"(portable / torch {expert['portable_us'] / expert['torch_us']:.2f}).", "",
              f"| plan ({args.iterations} edges, seed 42, DGB 0.85) | numerics | sampler calls | proposer ms per call | "
              "proposer s | physics s | CPU s |", "|---|---|---|---|---|---|---|"]
    for r in plans:
        lines.append(f"| {r['scenario']} | {'torch' if r['proposer'] == 'flow-torch' else 'portable'} | {r['calls']} | "
                     f"{r['proposer_ms_per_call']:.1f} | {r['proposer_s']:.2f} | {r['physics_s']:.2f} | {r['cpu_s']:.2f} |")
    tor = [r for r in plans if r["proposer"] == "flow-torch"]
    por = [r for r in plans if r["proposer"] == "flow"]
    ratio = float(np.median([p["proposer_ms_per_call"] / t["proposer_ms_per_call"] for p, t in zip(por, tor)]))
    cpu_ratio = float(np.median([p["cpu_s"] / t["cpu_s"] for p, t in zip(por, tor)]))
    lines += ["", f"Median portable / torch: {ratio:.2f} per sampler call, {cpu_ratio:.2f} per plan (CPU s)."]
    write_text(args.out / "numerics.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Propagation speed against raw MuJoCo, side by side in one run (a benchmark, not a test).

    python benchmarks/propagation.py [--scenarios Narrow Shapes RandHugeMedium] [--repeats 5] [--steps 2000]

For each scenario it times, in interleaved repeats, MuJoCo physics steps per second of:
- ``raw mj_step (maze)``: a bare Python loop of ``mujoco.mj_step`` on the full AntMaze model;
- ``raw mj_step (no walls)``: the same loop on the wall-free Ant model that propagation uses;
- ``propagate``: :meth:`PlanningWrapper.propagate` (snapshot restore, sub-step collision and flip
  checks, goal checks, a snapshot recorded per env step), in edges of 64 actions;
- ``in-plan edges (2/call)``: the same edges as a guided plan grows them, batch 1: loaded into the
  Ant's edge batch (``robot.edges(1)``) and stepped ``INPLAN_HORIZON`` actions per call (the flow
  sampler's action horizon), each call judging its sub-steps and writing its states;
- ``in-plan t_phys (2/call)``: the same calls made through the planner's own step
  (``_Search.step``, what a plan's ``time_breakdown["physics"]`` times: the edge batch plus the
  planner's bookkeeping and goal test);
- ``in-plan t_phys, swept``: those calls with ``SWEEP_BYTES`` read between two of them (untimed), as
  a plan's sampler call streams its weights through the caches between two physics calls: the part
  of the in-plan cost that is the physics' working set evicted, not Python around it;
- ``gym step``: the ``env.step`` loop of the registered environment;
- ``mujoco.rollout``: MuJoCo's native open-loop rollout on the maze model (no checks), for reference.
Reports medians, the ratios of each to raw ``mj_step`` on the maze model and the microseconds per
env step of ``propagate`` and the in-plan rows (the issue's "in-plan physics cost per env step"),
and writes ``runs/benchmarks/propagation.json``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import gymnasium as gym
import mujoco
import mujoco.rollout
import numpy as np

import ditree_gym  # noqa: F401
from ditree_gym._io import write_json
from ditree_gym.budget import Budget
from ditree_gym.envs.dynamics import SNAPSHOT_SPEC, smooth_random_actions
from ditree_gym.envs.planning import PlanningWrapper
from ditree_gym.params import FRAME_SKIP
from ditree_gym.planners.proposer import UniformControlProposer
from ditree_gym.planners.rrt import KinodynamicRRT, _Search

EDGE = 64  # the paper's prediction horizon: propagation is called in edges of this length
INPLAN_HORIZON = 2  # the flow sampler's action horizon: env steps a plan propagates per call
IN_PLAN = ("in-plan edges (2/call)", "in-plan t_phys (2/call)", "in-plan t_phys, swept")
#: Bytes read between two swept in-plan calls: a batch-1 sampler call's weight traffic in float32
#: (11 MB, issue 31's floor measurement; float64 exact products read twice that).
SWEEP_BYTES = 11_000_000


# Every method runs the same edges: EDGE actions each, every edge from the start snapshot, as a
# planner grows edges from tree nodes. Rates are MuJoCo steps per second.

def _raw_loop(model, data, start, edges) -> float:
    t0 = time.perf_counter()
    for edge in edges:
        mujoco.mj_setState(model, data, start, SNAPSHOT_SPEC)
        for a in edge:
            data.ctrl[:] = a
            for _ in range(FRAME_SKIP):
                mujoco.mj_step(model, data)
    return edges.shape[0] * edges.shape[1] * FRAME_SKIP / (time.perf_counter() - t0)


def _propagate(env, start, edges) -> float:
    t0 = time.perf_counter()
    steps = sum(len(env.propagate(start, edge, stop_at_goal=False)) for edge in edges)
    return steps * FRAME_SKIP / (time.perf_counter() - t0)


def _in_plan_edges(batch, start, edges) -> float:
    slot, states = np.zeros(1, dtype=np.int64), np.empty((INPLAN_HORIZON, len(start)))
    t0 = time.perf_counter()
    for edge in edges:
        batch.load(0, start)
        for s in range(0, len(edge), INPLAN_HORIZON):
            batch.step(slot, edge[None, s : s + INPLAN_HORIZON], [states])
    return edges.shape[0] * edges.shape[1] * FRAME_SKIP / (time.perf_counter() - t0)


def _in_plan_search(search, start, edges) -> float:
    slot = np.zeros(1, dtype=np.int64)
    t0 = time.perf_counter()
    for edge in edges:
        search.edges.load(0, start)
        search.slot_steps[0] = 0
        for s in range(0, len(edge), INPLAN_HORIZON):
            search.step(slot, edge[None, s : s + INPLAN_HORIZON])
            search.slot_steps[0] = s + INPLAN_HORIZON  # what the planner's commit advances
    return edges.shape[0] * edges.shape[1] * FRAME_SKIP / (time.perf_counter() - t0)


def _in_plan_swept(search, start, edges, sweep) -> float:
    slot, spent = np.zeros(1, dtype=np.int64), 0.0
    for edge in edges:
        search.edges.load(0, start)
        search.slot_steps[0] = 0
        for s in range(0, len(edge), INPLAN_HORIZON):
            sweep.sum()  # one thread, like the planner's sampler
            t0 = time.perf_counter()
            search.step(slot, edge[None, s : s + INPLAN_HORIZON])
            spent += time.perf_counter() - t0
            search.slot_steps[0] = s + INPLAN_HORIZON
    return edges.shape[0] * edges.shape[1] * FRAME_SKIP / spent


def _gym_loop(env, start, edges) -> float:
    t0 = time.perf_counter()
    for edge in edges:
        env.set_state(start)
        for a in edge:
            env.step(a)
    return edges.shape[0] * edges.shape[1] * FRAME_SKIP / (time.perf_counter() - t0)


def _rollout(model, data, start, edges) -> float:
    controls = np.repeat(edges, FRAME_SKIP, axis=1)
    full = np.empty(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    mujoco.mj_setState(model, data, start, SNAPSHOT_SPEC)
    mujoco.mj_getState(model, data, full, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    t0 = time.perf_counter()
    mujoco.rollout.rollout(model, data, full[None], controls)  # the batch of edges in one call, one thread
    return controls.shape[0] * controls.shape[1] / (time.perf_counter() - t0)


def bench(name: str, repeats: int, steps: int) -> dict:
    env = PlanningWrapper(gym.make(f"DiTreeAntMaze-{name}", terminate_on_collision=False))
    env.reset(seed=0)
    start = env.get_state()
    # Small smooth torques keep the ant upright and clear of walls within an edge, so every method
    # simulates the same steps and propagation is never cut short by a collision.
    rng = np.random.default_rng(0)
    wanted, edges = max(1, steps // EDGE), []
    for _ in range(20 * wanted):  # keep only edges that stay valid (rejection sampling)
        edge = smooth_random_actions(rng, EDGE, amplitude=0.4)
        if env.propagate(start, edge, stop_at_goal=False).valid:
            edges.append(edge)
            if len(edges) == wanted:
                break
    else:
        raise RuntimeError(f"{name}: could not draw {wanted} collision-free benchmark edges")
    edges = np.stack(edges)
    maze_model, maze_data = env.base.model, mujoco.MjData(env.base.model)
    free_model, free_data = env.dynamics.model, mujoco.MjData(env.dynamics.model)
    # A batch-1 revision-2 planner (a guided plan's) on the same scenario; its proposer is never called.
    rrt = KinodynamicRRT(env.scenario, UniformControlProposer(action_horizon=INPLAN_HORIZON), revision=2)
    batch, search_batch = rrt.robot.edges(1), rrt.robot.edges(1)
    search = _Search(rrt, Budget.of(None, 1), search_batch)
    sweep = np.ones(SWEEP_BYTES // 8)
    methods = ("raw mj_step (maze)", "raw mj_step (no walls)", "propagate", *IN_PLAN, "gym step", "mujoco.rollout")
    runs: dict[str, list[float]] = {k: [] for k in methods}
    for _ in range(repeats):  # interleaved, so that machine noise hits every method alike
        runs["raw mj_step (maze)"].append(_raw_loop(maze_model, maze_data, start, edges))
        runs["raw mj_step (no walls)"].append(_raw_loop(free_model, free_data, start, edges))
        runs["propagate"].append(_propagate(env, start, edges))
        runs[IN_PLAN[0]].append(_in_plan_edges(batch, start, edges))
        runs[IN_PLAN[1]].append(_in_plan_search(search, start, edges))
        runs[IN_PLAN[2]].append(_in_plan_swept(search, start, edges, sweep))
        runs["gym step"].append(_gym_loop(env, start, edges))
        runs["mujoco.rollout"].append(_rollout(maze_model, maze_data, start, edges))
    medians = {k: statistics.median(v) for k, v in runs.items()}
    base = medians["raw mj_step (maze)"]
    return {
        "scenario": name,
        "wall_geoms": int(sum(1 for g in range(maze_model.ngeom) if (mujoco.mj_id2name(maze_model, mujoco.mjtObj.mjOBJ_GEOM, g) or "").startswith("block_"))),
        "mj_steps_per_s_median": {k: round(v) for k, v in medians.items()},
        "ratio_to_raw_maze": {k: round(v / base, 3) for k, v in medians.items()},
        "ratio_propagate_to_raw_no_walls": round(medians["propagate"] / medians["raw mj_step (no walls)"], 3),
        "us_per_env_step_median": {k: round(1e6 * FRAME_SKIP / medians[k], 1) for k in ("propagate", *IN_PLAN)},
        "ratio_in_plan_to_propagate": {k: round(medians["propagate"] / medians[k], 3) for k in IN_PLAN},
        "repeats": repeats,
        "env_steps": int(edges.shape[0] * edges.shape[1]),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenarios", nargs="+", default=["Narrow", "Shapes", "RandHugeMedium"])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--steps", type=int, default=2000, help="env steps per timing (x5 MuJoCo steps)")
    parser.add_argument("--out", default="runs/benchmarks/propagation.json")
    args = parser.parse_args(argv)
    results = []
    for name in args.scenarios:
        r = bench(name, args.repeats, args.steps)
        results.append(r)
        print(f"\n{name} ({r['wall_geoms']} wall geoms), MuJoCo steps/s, median of {args.repeats}:")
        for k, v in r["mj_steps_per_s_median"].items():
            print(f"  {k:<24} {v:>8,d}   x{r['ratio_to_raw_maze'][k]:.2f} of raw mj_step on the maze model")
        print(f"  propagate / raw mj_step on the wall-free model: x{r['ratio_propagate_to_raw_no_walls']:.2f}")
        for k, us in r["us_per_env_step_median"].items():
            cost = "" if k == "propagate" else f"   x{r['ratio_in_plan_to_propagate'][k]:.2f} of propagate's time"
            print(f"  {k:<24} {us:>8.1f} us per env step{cost}")
    out = write_json(args.out, {"python": sys.version.split()[0], "mujoco": mujoco.__version__, "results": results})
    print(f"\nwrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""H-Graph hybridization benchmark: both bridge strategies on the same pools (a benchmark, not a test).

    python benchmarks/hybrid.py --pools runs/factorial/Shapes2 runs/factorial/Narrow [--scenario NAME]
    python benchmarks/hybrid.py --demo [--demo-scenarios OpenRoom Narrow Shapes2] [--demo-runs 5]
    common: [--strategies radius alignment] [--figures] [--out runs/benchmarks/hybrid]

Pools: ``--pools`` takes folders of candidates, each an ``.npz`` with ``actions`` and ``snapshots``
and an optional JSON sidecar (``success``, ``label``), as the planners' studies write them
(``out/<scenario>/<label>.{npz,json}``) or :func:`ditree_gym.hybrid.save_pool` does. The scenario
comes from ``--scenario``, else from the folder's ``pool.json`` / ``summary.json`` or a sidecar's
``params.scenario``; a ``summary.json`` with ``reference_length`` gives the baseline length.
``--demo`` builds pools with the shipped expert instead: ``OpenRoom`` (an open 3 x 5-cell room, three
runs through hand-placed waypoints that loop and cross), and any benchmark scenario (``--demo-runs``
runs of the maze navigator: BFS routes with random detours and action noise, one seed each).

Per pool and strategy it reports: pool size and successes, candidate bridges, bridges verified and
rejected, hybridization time (graph, search, verification; the final replay separately), best
individual, pool mean, H-Graph length and the gains (the paper's definitions), whether it fell back
to the best candidate and why, and the scenario's geodesic lower bound. Writes ``<out>/hybrid.csv``
and ``<out>/hybrid.json`` atomically (and ``<out>/<pool>-<strategy>.png`` with ``--figures``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

COLUMNS = ["pool", "scenario", "strategy", "pool_size", "successes", "candidate_bridges", "bridges_verified",
           "bridges_rejected", "rounds", "time_s", "replay_time_s", "simulated_steps", "best_individual", "pool_mean",
           "baseline_length", "hgraph_length", "graph_length", "n_states", "gain_vs_best_pct", "gain_vs_pool_mean_pct",
           "gain_vs_baseline_pct", "fallback", "fallback_reason", "geodesic_lower_bound", "geodesic_to_goal_region"]

OPEN_ROOM = [[1] * 7] + [[1, 0, 0, 0, 0, 0, 1] for _ in range(3)] + [[1] * 7]
OPEN_ROOM_WAYPOINTS = {"A": [(-4, 0), (2, 0), (4, 4), (6.5, 4)],
                       "B": [(-5, -4), (-2, -4), (-1, 0), (2, 0), (5, 0)],
                       "C": [(-3, 3), (3, -3)]}


# ----- pools -----------------------------------------------------------------------------------------

def _drive(scenario, controller, max_steps: int, label: str):
    """Run ``controller(qpos, qvel, xy) -> action`` from the scenario's start through the Ant's true dynamics."""
    from ditree_gym.hybrid import PoolTrajectory
    from ditree_gym.robots.base import as_robot

    robot = as_robot(scenario)
    layout = robot.layout
    s = robot.start_state()
    states, actions, status = [s], [], "running"
    for _ in range(max_steps):
        prop = robot.propagate(s, np.asarray(controller(s[layout.qpos], s[layout.qvel], robot.xy(s)))[None])
        s = prop.snapshots[-1]
        states.append(s)
        actions.append(prop.actions[-1])
        status = prop.status
        if status != "running":
            break
    return PoolTrajectory(np.array(actions), np.array(states), success=status == "goal", label=label, meta={"status": status})


def open_room_pool():
    from ditree_gym.envs.scenarios import make_scenario
    from ditree_gym.robots.ant import shipped_expert

    scenario = make_scenario(OPEN_ROOM, (2, 1), (2, 5), name="OpenRoom")
    policy = shipped_expert()
    pool = []
    for label, waypoints in OPEN_ROOM_WAYPOINTS.items():
        targets = [np.array(w, float) for w in waypoints] + [scenario.goal_xy]
        state = {"k": 0}

        def controller(qpos, qvel, xy, targets=targets, state=state):
            while state["k"] < len(targets) - 1 and np.linalg.norm(xy - targets[state["k"]]) < 0.6:
                state["k"] += 1
            return policy.act(qpos, qvel, targets[state["k"]])

        pool.append(_drive(scenario, controller, 800, label))
    return scenario, pool, None


def navigator_pool(name: str, runs: int):
    from ditree_gym.datasets.navigator import MazeNavigator
    from ditree_gym.envs.scenarios import get_scenario
    from ditree_gym.robots.ant import shipped_expert

    scenario = get_scenario(name)
    pool = []
    limit = int(4 * scenario.geodesic_lower_bound() / (0.4 * 0.05)) + 200  # a third of walking speed, with slack
    for seed in range(runs):
        nav = MazeNavigator(scenario.maze, shipped_expert(), np.random.default_rng(seed))
        nav.plan(scenario.start_xy, scenario.goal_cell)
        pool.append(_drive(scenario, lambda q, v, xy, nav=nav: nav.act(q, v, noise=True), limit, f"navigator seed {seed}"))
    return scenario, pool, None


def folder_pool(folder: Path, scenario_name: str | None):
    from ditree_gym.envs.scenarios import get_scenario
    from ditree_gym.hybrid import load_trajectories

    pool = load_trajectories(folder)
    baseline, found = None, scenario_name
    for meta_name in ("pool.json", "summary.json"):
        path = folder / meta_name
        if path.is_file():
            meta = json.loads(path.read_text())
            found = found or meta.get("scenario") or (meta.get("meta") or {}).get("scenario")
            baseline = meta.get("reference_length", baseline)
    if found is None:
        for side in sorted(folder.glob("*.json")):
            params = json.loads(side.read_text()).get("params") or {}
            if params.get("scenario"):
                found = params["scenario"]
                break
    if found is None:
        raise SystemExit(f"{folder}: cannot tell the scenario; pass --scenario")
    return get_scenario(found), pool, baseline


# ----- benchmark ----------------------------------------------------------------------------------------

def bench(pool_name: str, scenario, pool, baseline, strategies, out: Path, figures: bool) -> list[dict]:
    from ditree_gym.hybrid import PoolError, hybridize
    from ditree_gym.params import SUCCESS_RADIUS

    bound = scenario.geodesic_lower_bound()
    rows = []
    for strategy in strategies:
        row = {"pool": pool_name, "scenario": scenario.name, "strategy": strategy, "pool_size": len(pool),
               "successes": sum(bool(c.success) for c in pool), "geodesic_lower_bound": round(bound, 3),
               "geodesic_to_goal_region": round(max(0.0, bound - SUCCESS_RADIUS), 3)}
        try:
            r = hybridize(pool, scenario, strategy=strategy, baseline_length=baseline)
        except PoolError as err:
            row.update(fallback=True, fallback_reason=f"no hybridization: {err}")
            rows.append(row)
            continue
        s = r.summary()
        row.update({k: s[k] for k in ("candidate_bridges", "bridges_verified", "bridges_rejected", "rounds", "time_s",
                                      "replay_time_s", "simulated_steps", "best_individual", "pool_mean",
                                      "baseline_length", "graph_length", "n_states", "gain_vs_best_pct",
                                      "gain_vs_pool_mean_pct", "gain_vs_baseline_pct", "fallback", "fallback_reason")})
        row["hgraph_length"] = r.length
        row = {k: (round(v, 4) if isinstance(v, float) else v) for k, v in row.items()}
        rows.append(row)
        print(f"{pool_name:>14} {strategy:>9}: {row['successes']}/{row['pool_size']} ok, {row['candidate_bridges']} bridges, "
              f"{row['bridges_verified']} verified / {row['bridges_rejected']} rejected, {row['time_s']:.2f} s; "
              f"best {row['best_individual']:.2f}, mean {row['pool_mean']:.2f}, H-Graph {row['hgraph_length']:.2f} "
              f"({row['gain_vs_best_pct']:+.1f} %), bound {bound:.2f}"
              + (f"  [fallback: {r.fallback_reason}]" if r.fallback else ""))
        if figures:
            from ditree_gym.render import plot_trajectories

            trajs = {c.label: np.asarray(c.xy) for c in pool if c.success}
            trajs["H-Graph"] = r.xy
            plot_trajectories(scenario, trajs, highlight="H-Graph",
                              title=f"{pool_name} ({strategy}): {r.length:.2f} vs best {r.best_individual:.2f}",
                              path=out / f"{pool_name}-{strategy}.png")
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pools", nargs="*", default=[], type=Path, help="folders of saved candidates")
    parser.add_argument("--scenario", default=None, help="scenario of the --pools folders (default: read from them)")
    parser.add_argument("--demo", action="store_true", help="build expert pools instead (see --demo-scenarios)")
    parser.add_argument("--demo-scenarios", nargs="+", default=["OpenRoom", "Narrow", "Shapes2"])
    parser.add_argument("--demo-runs", type=int, default=5, help="navigator runs per benchmark scenario")
    parser.add_argument("--strategies", nargs="+", default=["radius", "alignment"], choices=["radius", "alignment"])
    parser.add_argument("--figures", action="store_true", help="save a figure per pool and strategy")
    parser.add_argument("--out", type=Path, default=Path("runs/benchmarks/hybrid"))
    args = parser.parse_args(argv)
    if not args.pools and not args.demo:
        parser.error("give --pools FOLDER ... or --demo")
    missing = [str(folder) for folder in args.pools if not folder.is_dir()]
    if missing:
        parser.error(f"--pools: no such folder {', '.join(missing)}")
    if args.demo_runs < 1:
        parser.error(f"--demo-runs must be at least 1, got {args.demo_runs}")
    from ditree_gym.envs.scenarios import get_scenario

    named = [args.scenario] if args.scenario else []
    named += [n for n in args.demo_scenarios if args.demo and n != "OpenRoom"]
    try:  # before any pool is built
        for name in named:
            get_scenario(name)
    except KeyError as err:
        parser.error(f"--scenario/--demo-scenarios: {err.args[0] if err.args else err}")
    import torch

    torch.set_num_threads(1)
    from ditree_gym._io import write_csv, write_json

    jobs = [(folder.name, lambda folder=folder: folder_pool(folder, args.scenario)) for folder in args.pools]
    if args.demo:
        for name in args.demo_scenarios:
            build = open_room_pool if name == "OpenRoom" else (lambda name=name: navigator_pool(name, args.demo_runs))
            jobs.append((name, build))
    rows = []
    from ditree_gym.hybrid import PoolError

    for pool_name, build in jobs:
        try:
            scenario, pool, baseline = build()
        except PoolError as err:  # e.g. a folder without candidates
            parser.error(f"--pools: {err}")
        rows += bench(pool_name, scenario, pool, baseline, args.strategies, args.out, args.figures)
    write_csv(args.out / "hybrid.csv", rows, COLUMNS)
    out = write_json(args.out / "hybrid.json", {"python": sys.version.split()[0], "rows": rows})
    print(f"wrote {out} and {args.out / 'hybrid.csv'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

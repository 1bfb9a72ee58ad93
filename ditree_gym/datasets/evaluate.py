"""Measure the maze navigator (expert + BFS waypoints) on random start/goal pairs in random mazes.

    python -m ditree_gym.datasets.evaluate --pairs 100 --seed 2026 [--noise] [--out runs/navigator_eval.json]

Mazes come from the same generator as the dataset but from a stream the dataset never uses (the
dataset seeds chunk ``i`` with ``SeedSequence([seed, i])``, this script with
``SeedSequence([EVAL_STREAM, seed])``), and none is a benchmark map. Reports the share of goals
reached (within the success radius, in a time limit of 30 s plus 6 s per cell of the BFS route,
about twice the walking time at the expert's 1.4 units/s),
flips, the mean walking speed and how often the planners' collision disk touched a wall.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from ditree_gym._io import write_json
from ditree_gym.params import CONTROL_DT

#: Seeds of evaluation mazes live in their own stream, apart from any dataset seed.
EVAL_STREAM = 7_777_777


def evaluate(pairs: int, seed: int, noise: bool, expert_path: str | None = None, min_cells: int = 3) -> dict:
    import torch

    from ditree_gym.datasets.episodes import navigate, random_free_cell
    from ditree_gym.datasets.mazegen import generate_maze, sample_maze_spec
    from ditree_gym.envs.maze import MazeMap
    from ditree_gym.expert import ExpertPolicy
    from tqdm import tqdm

    torch.set_num_threads(1)
    policy = ExpertPolicy.load(expert_path)
    rng = np.random.default_rng(np.random.SeedSequence([EVAL_STREAM, seed]))
    rows = []
    for _ in tqdm(range(pairs), desc="navigations", unit="pair"):
        maze = MazeMap.parse(generate_maze(rng, **sample_maze_spec(rng)))
        while True:  # a pair at least `min_cells` apart along the route, so that it is a real trip
            start = random_free_cell(maze, rng)
            goal = random_free_cell(maze, rng, start)
            route = maze.shortest_cell_path(start, goal)
            if len(route) > min_cells or len(maze.free_cells()) <= min_cells + 1:
                break
        limit = int((30 + 6 * len(route)) / CONTROL_DT)
        t0 = time.perf_counter()
        ep = navigate(maze, start, goal, policy, rng, max_steps=limit, noise=noise)
        length = float(np.linalg.norm(np.diff(ep.xy, axis=0), axis=1).sum())
        rows.append({"maze": list(maze.shape), "start": list(start), "goal": list(goal), "route_cells": len(route),
                     "status": ep.status, "steps": len(ep), "length": length, "speed": length / (len(ep) * CONTROL_DT),
                     "invalid_steps": int(ep.invalid.sum()), "wall_s": time.perf_counter() - t0,
                     # The map of a failure, so that it can be looked at again (1 = wall).
                     **({"walls": ["".join(str(v) for v in row) for row in maze.walls.astype(int)]}
                        if ep.status != "goal" else {})})
    n = len(rows)
    reached = [r for r in rows if r["status"] == "goal"]
    return {
        "pairs": n, "seed": seed, "action_noise": noise,
        "reached_pct": 100.0 * len(reached) / n,
        "flip_pct": 100.0 * sum(r["status"] == "flip" for r in rows) / n,
        "timeout_pct": 100.0 * sum(r["status"] == "timeout" for r in rows) / n,
        "mean_speed_units_per_s": float(np.mean([r["speed"] for r in reached])) if reached else None,
        "invalid_step_pct": 100.0 * sum(r["invalid_steps"] for r in rows) / max(1, sum(r["steps"] for r in rows)),
        "pairs_touching_a_wall_pct": 100.0 * sum(r["invalid_steps"] > 0 for r in rows) / n,
        "rows": rows,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pairs", type=int, default=100)
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument("--noise", action="store_true", help="add the dataset's action noise (NavigatorConfig.action_noise)")
    parser.add_argument("--expert", default=None, help="expert artifact folder (default: the shipped one)")
    parser.add_argument("--out", default=None, help="write the full result (JSON) here")
    args = parser.parse_args(argv)
    if args.pairs < 1:
        parser.error("--pairs must be at least 1")
    result = evaluate(args.pairs, args.seed, args.noise, args.expert)
    if args.out:
        write_json(args.out, result)
    print(json.dumps({k: v for k, v in result.items() if k != "rows"}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

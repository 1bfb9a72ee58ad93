"""``ditree-gym scenarios`` and ``ditree-gym rollout``: the benchmark mazes and the ant in them, nothing planned."""

from __future__ import annotations

import json
import sys
import time

import numpy as np

from ditree_gym._io import atomic_path, check_out_folder, write_json

#: What ``rollout`` writes into ``--out``.
ROLLOUT_FILES = ("rollout.npz", "trajectory.png", "rollout_top.mp4", "rollout_follow.mp4", "summary.json")


def cmd_scenarios(args) -> int:
    from ditree_gym.envs.scenarios import load_scenarios, scenario_summary
    from ditree_gym.params import COLLISION_RADIUS, MAZE_SCALE, SUCCESS_RADIUS

    rows = [scenario_summary(s) for s in load_scenarios().values()]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    head = (f"{'id':<30} {'map':<15} {'size':>7} {'start':>9} {'goal':>9} {'straight':>9} {'geodesic':>9} "
            f"{'to region':>9}")
    print(head)
    print("-" * len(head))
    for r in rows:
        size = f"{r['rows']}x{r['cols']}"
        geo, region = (("unreach.", "unreach.") if r["geodesic_lower_bound"] is None
                       else (f"{r['geodesic_lower_bound']:.2f}", f"{r['geodesic_to_goal_region']:.2f}"))
        print(f"{'DiTreeAntMaze-' + r['name']:<30} {r['maze']:<15} {size:>7} {str(r['start_cell']):>9} "
              f"{str(r['goal_cell']):>9} {r['straight_line']:>9.2f} {geo:>9} {region:>9}")
    print(f"\nLengths in maze units (cell = {MAZE_SCALE:g}). geodesic: shortest path of the centre among walls inflated "
          f"by the {COLLISION_RADIUS:g} collision radius, start to goal point; to region: the same to the goal's "
          f"{SUCCESS_RADIUS:g}-unit success disk, below which no successful trajectory can go.")
    return 0


def cmd_rollout(args) -> int:
    from ditree_gym.envs.dynamics import smooth_random_actions
    from ditree_gym.envs.planning import replay
    from ditree_gym.envs.scenarios import get_scenario
    from ditree_gym.render import plot_trajectories, write_rollout_video

    scenario = get_scenario(args.scenario)
    if args.seed < 0:  # numpy's and the env's seeds are non-negative; their error names no flag
        raise ValueError(f"--seed must be a non-negative integer, got {args.seed}")
    # The output folder and files are checked before the drive, which takes minutes at the default --steps.
    out = check_out_folder(args.out, "--out folder")
    folders = [name for name in ROLLOUT_FILES if (out / name).is_dir()]
    if folders:
        raise ValueError(f"--out {out}: {', '.join(folders)} {'is a folder' if len(folders) == 1 else 'are folders'} "
                         f"where rollout writes a file; remove or rename it, or give another --out")
    rng = np.random.default_rng(args.seed)
    progress = False if args.no_progress else None  # the bars: none, or on a terminal
    say = (lambda text: None) if args.no_progress else (lambda text: print(f"ditree-gym: {text}", file=sys.stderr))
    say(f"rollout: driving the {args.policy} policy for at most {args.steps} steps in {scenario.name}")
    t0 = time.perf_counter()
    if args.policy == "navigator":
        # The expert walking the breadth-first cell route (the dataset's navigator, without its noise).
        from tqdm.auto import tqdm

        from ditree_gym.datasets.episodes import navigate
        from ditree_gym.envs.ant_maze import DiTreeAntMazeEnv
        from ditree_gym.expert import ExpertPolicy

        env = DiTreeAntMazeEnv(scenario, terminate_on_collision=False)
        env.reset(seed=args.seed)
        policy = ExpertPolicy.load()
        with tqdm(total=args.steps, desc=f"drive {scenario.name}", unit="step", leave=False,
                  disable=None if progress is None else not progress) as bar:
            episode = navigate(scenario.maze, scenario.start_cell, scenario.goal_cell, policy, rng,
                               max_steps=args.steps, noise=False, random_yaw=False, env=env,
                               on_step=lambda: bar.update(1))
        actions = episode.actions
    else:
        actions = smooth_random_actions(rng, args.steps)
    drive_seconds = time.perf_counter() - t0
    # What is reported is the replay of those actions from the start in a fresh environment.
    say(f"rollout: {len(actions)} steps driven in {drive_seconds:.1f} s; replaying them, then the figure and "
        f"two videos of {len(actions) + 1} frames each")
    result = replay(scenario, actions, seed=args.seed)
    xy = result.xy
    with atomic_path(out / "rollout.npz") as tmp:
        np.savez_compressed(tmp, snapshots=result.snapshots, actions=result.actions)
    plot_trajectories(scenario, {args.policy: xy}, highlight=args.policy,
                      title=f"{scenario.name}: {len(result.actions)} steps, {result.status}", path=out / "trajectory.png")
    write_rollout_video(out / "rollout_top.mp4", scenario, result.snapshots, camera="top", progress=progress)
    write_rollout_video(out / "rollout_follow.mp4", scenario, result.snapshots, camera="follow", progress=progress)
    summary = {
        "scenario": scenario.name, "policy": args.policy, "seed": args.seed, "steps": len(result.actions),
        "status": result.status, "length": result.length,
        "geodesic_lower_bound": scenario.geodesic_lower_bound(), "drive_seconds": drive_seconds,
        "files": list(ROLLOUT_FILES[:-1]),  # all but summary.json, which holds this list
    }
    write_json(out / "summary.json", summary)
    print(json.dumps(summary, indent=2))
    return 0

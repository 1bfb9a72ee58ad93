"""Closed-loop quality of the sampler alone: query, execute two actions, query again, toward a goal.

    python -m ditree_gym.sampler.evaluate --episodes 100 --out runs/sampler_eval

No tree, no retries: the sampler is run as a receding-horizon policy with the goal as its target,
through the true MuJoCo dynamics (``AntDynamics``, collision disk and flips checked at every
physics sub-step). Two settings:

- ``open``: an empty 9 x 9-cell arena (walls only on its border, 20 units from the start), random
  start heading, goal 2 to 8 units away in a random direction; 400 steps (20 s) allowed;
- ``corridor``: procedurally drawn corridor mazes (never one of the 15 test maps), start and goal
  cells 2 to 4 cells apart along a breadth-first route with at most one turn (a straight corridor
  or an L), the goal given directly as the target; 600 steps allowed. A disk collision with a
  wall is a failure.

``--robot car`` evaluates the car's sampler (``assets/car_sampler``) the same way through its
bicycle model (:class:`~ditree_gym.robots.car.CarRobot`, both discs checked every step), in mazes of
1 m cells, with goals at cell centres and the car's 0.5 m goal region (:func:`car_tasks`):

- ``open``: a 9 x 9-cell arena, the car at rest at its centre with a random heading, the goal a
  random free cell 2 to 4 m away; 600 steps (12 s) allowed;
- ``corridor``: corridor mazes of 7 to 11 cells a side, start and goal cells 3 to 5 cells apart along
  a route with at most one turn, a random start heading; 800 steps (16 s) allowed.

Every setting runs at each refinement strength of ``--rs`` (default 0, 0.25, 0.5, 0.75, 1) on the
same episodes. Reported per (setting, RS): success rate, flip rate, collision rate, mean
straightness of the successes (executed path length over the straight distance between its first
and last state, so 1 is a straight line). Then the
sampler's latency per query at batch 1 and its throughput at batch 64 on one thread. Results go
to ``<out>/episodes.csv`` and ``<out>/summary.json`` (atomic writes).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ditree_gym._io import atomic_path, write_json
from ditree_gym.envs.dynamics import AntDynamics
from ditree_gym.envs.maze import MazeMap
from ditree_gym.envs.validity import StateValidity
from ditree_gym.metrics import path_length
from ditree_gym.sampler.features import local_maps
from ditree_gym.sampler.query import ProposalQuery
from ditree_gym.sampler.sampler import DEFAULT_NUMERICS, NUMERICS

RS_VALUES = (0.0, 0.25, 0.5, 0.75, 1.0)
OPEN_STEPS, CORRIDOR_STEPS = 400, 600


@dataclass
class Task:
    """One episode: ``maze``, start ``xy`` (2,) and ``yaw`` (rad), ``goal`` (2,), maze units, world."""

    setting: str
    maze: MazeMap
    xy: np.ndarray
    yaw: float
    goal: np.ndarray
    max_steps: int


def open_tasks(n: int, rng: np.random.Generator) -> list[Task]:
    walls = np.zeros((9, 9), dtype=np.uint8)
    walls[0, :] = walls[-1, :] = walls[:, 0] = walls[:, -1] = 1
    maze = MazeMap.parse(walls, name="open-arena")
    tasks = []
    for _ in range(n):
        d, a = rng.uniform(2.0, 8.0), rng.uniform(-np.pi, np.pi)
        tasks.append(Task("open", maze, np.zeros(2), float(rng.uniform(-np.pi, np.pi)),
                          np.array([d * np.cos(a), d * np.sin(a)]), OPEN_STEPS))
    return tasks


def _turns(route) -> int:
    steps = [(b[0] - a[0], b[1] - a[1]) for a, b in zip(route, route[1:])]
    return sum(s != t for s, t in zip(steps, steps[1:]))


def corridor_tasks(n: int, rng: np.random.Generator) -> list[Task]:
    from ditree_gym.datasets.mazegen import generate_maze

    tasks = []
    while len(tasks) < n:
        size = int(2 * rng.integers(3, 6) + 1)  # 7 to 11 cells a side: small, simple mazes
        maze = MazeMap.parse(generate_maze(rng, size, size, style="corridors", loop_fraction=float(rng.uniform(0, 0.2))))
        free = [tuple(int(v) for v in c) for c in maze.free_cells()]
        for _ in range(50):
            a, b = (free[int(i)] for i in rng.choice(len(free), 2, replace=False))
            route = maze.shortest_cell_path(a, b)
            if route is not None and 3 <= len(route) <= 5 and _turns(route) <= 1:
                tasks.append(Task("corridor", maze, maze.cell_to_xy(a), float(rng.uniform(-np.pi, np.pi)),
                                  maze.cell_to_xy(b), CORRIDOR_STEPS))
                break
    return tasks


def run_policy(proposer, tasks: list[Task], seed: int, progress: bool = False) -> list[dict]:
    """Run ``proposer`` (an ``ActionProposer``) as a receding-horizon policy on every task, batched."""
    dyn = AntDynamics()
    rng = np.random.default_rng(seed)
    layout = dyn.layout
    h = proposer.history
    n = len(tasks)
    validity = [StateValidity(t.maze, t.goal) for t in tasks]
    snaps = np.stack([dyn.initial_snapshot(t.xy, t.yaw) for t in tasks])
    hist_q = np.repeat(snaps[:, None, layout.qpos], h, axis=1)
    hist_v = np.repeat(snaps[:, None, layout.qvel], h, axis=1)
    prev = np.zeros((n, 8))
    paths = [[t.xy.copy()] for t in tasks]
    status = ["running"] * n
    steps = np.zeros(n, dtype=int)
    goals = np.stack([t.goal for t in tasks])
    horizon = proposer.action_horizon
    for _ in range(0, max(t.max_steps for t in tasks), horizon):
        live = [i for i in range(n) if status[i] == "running" and steps[i] < tasks[i].max_steps]
        if not live:
            break
        maps = np.concatenate([local_maps(tasks[i].maze, hist_q[i, -1:]) for i in live])
        query = ProposalQuery(hist_q[live], hist_v[live], prev[live], goals[live], maps)
        chunk = proposer.propose(query, rng)
        for row, i in enumerate(live):
            result = dyn.propagate(snaps[i], chunk[row, :horizon], validity[i], stop_at_goal=True)
            done = result.snapshots if result.valid else result.snapshots[: result.event_step]
            for s in done:
                paths[i].append(layout.xy(s))
            steps[i] += len(result)
            if len(done):
                snaps[i] = done[-1]
                k = len(done)
                hist_q[i] = np.concatenate([hist_q[i], done[:, layout.qpos]])[-h:]
                hist_v[i] = np.concatenate([hist_v[i], done[:, layout.qvel]])[-h:]
                prev[i] = result.actions[k - 1]
            if result.status != "running":
                status[i] = result.status
    rows = []
    for i, t in enumerate(tasks):
        xy = np.array(paths[i])
        # Tortuosity of what was walked: executed length over the straight distance between its
        # ends (>= 1). The goal distance would not do: the goal counts as reached 1.8 units early.
        chord = float(np.linalg.norm(xy[-1] - xy[0]))
        rows.append({"setting": t.setting, "episode": i, "status": status[i] if status[i] != "running" else "timeout",
                     "steps": int(steps[i]), "goal_distance": float(np.linalg.norm(t.goal - t.xy)), "length": path_length(xy),
                     "straightness": path_length(xy) / chord if chord > 0 else float("inf")})
    return rows


@dataclass
class RobotTask:
    """One episode of a robot's evaluation: its live ``robot`` (whose scenario holds the maze and the
    goal), its start ``state`` (S,) and ``max_steps``."""

    setting: str
    robot: object
    state: np.ndarray
    max_steps: int


def car_tasks(setting: str, n: int, rng: np.random.Generator) -> list[RobotTask]:
    """The car's ``open`` or ``corridor`` episodes (see the module docstring)."""
    from ditree_gym.datasets.mazegen import generate_maze
    from ditree_gym.envs.scenarios import make_scenario
    from ditree_gym.robots.car import CAR_SCALE, CarSpec

    spec, tasks = CarSpec(), []
    while len(tasks) < n:
        if setting == "open":
            walls = np.zeros((9, 9), dtype=np.uint8)
            walls[0, :] = walls[-1, :] = walls[:, 0] = walls[:, -1] = 1
            start = (4, 4)
            far = [tuple(int(v) for v in c) for c in np.argwhere(walls == 0)
                   if 2.0 <= float(np.hypot(*(c - np.array(start)))) <= 4.0]
            goal = far[int(rng.integers(len(far)))]
            steps = 600
        else:
            size = int(2 * rng.integers(3, 6) + 1)
            walls = generate_maze(rng, size, size, style="corridors", loop_fraction=float(rng.uniform(0, 0.2)))
            maze = MazeMap.parse(walls, scale=CAR_SCALE)
            free = [tuple(int(v) for v in c) for c in maze.free_cells()]
            start = goal = None
            for _ in range(50):
                a, b = (free[int(i)] for i in rng.choice(len(free), 2, replace=False))
                route = maze.shortest_cell_path(a, b)
                if route is not None and 4 <= len(route) <= 6 and _turns(route) <= 1:
                    start, goal = a, b
                    break
            if start is None:
                continue
            steps = 800
        robot = spec.build(make_scenario(walls, start, goal, scale=CAR_SCALE, name=f"eval-{setting}"))
        state = robot.start_state()
        state[2] = float(rng.uniform(-np.pi, np.pi))
        tasks.append(RobotTask(setting, robot, state, steps))
    return tasks


def run_robot_policy(proposer, tasks: list[RobotTask], seed: int) -> list[dict]:
    """Run ``proposer`` as a receding-horizon policy toward each task's goal through its robot's true
    dynamics (``Robot.propagate``), the queries of all live tasks in one batch."""
    rng = np.random.default_rng(seed)
    h, horizon, n = proposer.history, proposer.action_horizon, len(tasks)
    states = [t.state.copy() for t in tasks]
    hist = [np.repeat(t.robot.features(t.state[None]), h, axis=0) for t in tasks]
    prev = [np.zeros(t.robot.action_dim) for t in tasks]
    paths = [[t.robot.xy(t.state)] for t in tasks]
    status, steps = ["running"] * n, np.zeros(n, dtype=int)
    while True:
        live = [i for i in range(n) if status[i] == "running" and steps[i] < tasks[i].max_steps]
        if not live:
            break
        queries = [tasks[i].robot.proposal_query(hist[i][None], prev[i][None], tasks[i].robot.scenario.goal_xy[None])
                   for i in live]
        q0 = queries[0]
        query = type(q0)(**{f: np.concatenate([getattr(q, f) for q in queries]) for f in ("qpos", "qvel", "prev_action",
                                                                                          "target_xy", "local_map")},
                         action_dim=q0.action_dim, action_low=q0.action_low, action_high=q0.action_high)
        chunk = proposer.propose(query, rng)
        for row, i in enumerate(live):
            robot = tasks[i].robot
            prop = robot.propagate(states[i], chunk[row, :horizon], stop_at_goal=True)
            done = prop.snapshots if prop.status in ("running", "goal") else prop.snapshots[:-1]
            paths[i].extend(robot.xy(done))
            steps[i] += len(prop.actions)
            if len(done):
                states[i] = done[-1]
                hist[i] = np.concatenate([hist[i], robot.features(done)])[-h:]
                prev[i] = prop.actions[len(done) - 1]
            if prop.status != "running":
                status[i] = prop.status
    rows = []
    for i, t in enumerate(tasks):
        xy = np.array(paths[i])
        chord = float(np.linalg.norm(xy[-1] - xy[0]))
        rows.append({"setting": t.setting, "episode": i, "status": status[i] if status[i] != "running" else "timeout",
                     "steps": int(steps[i]), "goal_distance": float(np.linalg.norm(t.robot.scenario.goal_xy - xy[0])),
                     "length": path_length(xy), "straightness": path_length(xy) / chord if chord > 0 else float("inf")})
    return rows


def summarize(rows: list[dict]) -> dict:
    n = len(rows)
    ok = [r for r in rows if r["status"] == "goal"]
    return {"episodes": n, "success_rate": len(ok) / n,
            "flip_rate": sum(r["status"] == "flip" for r in rows) / n,
            "collision_rate": sum(r["status"] == "collision" for r in rows) / n,
            "timeout_rate": sum(r["status"] == "timeout" for r in rows) / n,
            "mean_straightness": float(np.mean([r["straightness"] for r in ok])) if ok else None,
            "mean_steps_to_goal": float(np.mean([r["steps"] for r in ok])) if ok else None}


def latency(sampler, repeats: int = 50, seed: int = 0, steps: int | None = None) -> dict:
    """Median milliseconds per call and queries per second at batch 1 and at batch 64, one thread."""
    from ditree_gym.numerics import single_threaded

    with single_threaded():
        rng = np.random.default_rng(seed)
        out = {}
        for batch in (1, 64):
            cond = rng.standard_normal((batch, sampler.net.config["cond_dim"])).astype(np.float32)
            size = sampler.net.config["map_size"]
            maps = (rng.random((batch, size, size)) < 0.2).astype(np.float32)
            for _ in range(5):
                sampler.sample(cond, maps, rng, steps=steps)
            times = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                sampler.sample(cond, maps, rng, steps=steps)
                times.append(time.perf_counter() - t0)
            out[f"batch{batch}_ms_per_call"] = 1e3 * float(np.median(times))
            out[f"batch{batch}_queries_per_s"] = batch / float(np.median(times))
        return out


def write_card(path: Path, summary: dict, sampler) -> None:
    """A markdown model card: architecture, training record, warm-start fits and the closed-loop figures."""
    meta, training = sampler.meta, sampler.meta.get("training", {})
    arch = meta.get("architecture", {})
    log = training.get("log") or [{}]
    car = sampler.robot == "car"
    head = [
        "# Model card: the car's flow-matching action sampler", "",
        "Shipped in `ditree_gym/assets/car_sampler/` (`flow.pt`: network + normaliser, loaded with",
        "`torch.load(weights_only=True)`; `flow.json`: this record, with `robot: car`). The warm start (RS < 1)",
        "is the tracker's pure-pursuit law rolled out on the bicycle model (`ditree_gym/sampler/car.py`).",
        "Regenerate with `make car-sampler`; measure with `make car-sampler-eval`.", "",
    ] if car else [
        "# Model card: the flow-matching action sampler", "",
        "Shipped in `ditree_gym/assets/sampler/` (`flow.pt`: network + normaliser, loaded with",
        "`torch.load(weights_only=True)`; `flow.json`: this record; `steering.npz`: the warm start's fits).",
        "Regenerate with `make sampler`; measure with `make sampler-eval`.", "",
    ]
    conditioning = (f"| conditioning | {meta.get('history')} state (v, D, delta), previous action, target in the heading frame "
                    "(direction, tanh(distance / 1 m)), 20 x 20 local map of 0.2 m cells through a 2-stage CNN |") if car else (
        f"| conditioning | {meta.get('history')} heading-frame proprioceptive states, previous action, target (direction, "
        "tanh(distance / 4)), 20 x 20 local map through a 2-stage CNN |")
    lines = head + [
        "| | |", "| --- | --- |",
        f"| network | residual MLP over the {arch.get('chunk')} x {arch.get('action_dim')} chunk, width {arch.get('width')}, "
        f"{arch.get('blocks')} FiLM blocks, {meta.get('parameters', 0):,} parameters |",
        conditioning,
        f"| training | {training.get('steps', '?')} steps of batch {training.get('batch', '?')} "
        f"({training.get('train_chunks', 0):,} chunks from `{training.get('dataset_id', '?')}`), "
        f"{training.get('wall_seconds', 0) / 60:.0f} min on {training.get('threads', '?')} threads"
        f"{' (stopped early by --minutes)' if training.get('stopped_early') else ''} |",
        f"| final losses | train {log[-1].get('train_loss', float('nan')):.4f}, validation (held-out mazes, EMA weights) "
        f"{log[-1].get('val_loss', float('nan')):.4f} |",
    ]
    if not car and sampler.steering is not None:
        r2 = sampler.steering.fit_r2
        lines.append("| warm start fits (held-out R^2) | " + ", ".join(f"{k} {v:.3f}" for k, v in r2.items()) + " |")
    lat = summary.get("latency_one_thread", {})
    lines.append(f"| latency, one thread, {summary.get('euler_steps')} Euler steps | batch 1: {lat.get('batch1_ms_per_call', float('nan')):.2f} ms "
                 f"per query; batch 64: {lat.get('batch64_queries_per_s', float('nan')):.0f} queries/s |")
    lines += ["", "## Closed loop (the sampler alone, receding horizon, goal as target)", "",
              "| setting | RS | episodes | reached | flips | collisions | timeouts | straightness of successes |",
              "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for setting, by_rs in summary["settings"].items():
        for rs, st in by_rs.items():
            straight = "-" if st["mean_straightness"] is None else f"{st['mean_straightness']:.3f}"
            lines.append(f"| {setting} | {rs} | {st['episodes']} | {st['success_rate']:.0%} | {st['flip_rate']:.0%} | "
                         f"{st['collision_rate']:.0%} | {st['timeout_rate']:.0%} | {straight} |")
    if car:
        lines += ["", "Flips do not exist for the car; a collision is either disc touching a wall."]
    lines += ["", "Settings: see the docstring of `ditree_gym/sampler/evaluate.py`. Straightness is the executed path",
              "length over the straight distance between its first and last state (1 = a straight line).", "",
              "Made by:", "", "```bash", summary["command"], "```", ""]
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robot", default="ant", choices=("ant", "car"), help="whose sampler (default: ant)")
    parser.add_argument("--sampler", default=None, help="sampler artifact folder (default: the robot's shipped one)")
    parser.add_argument("--episodes", type=int, default=100, help="episodes per setting")
    parser.add_argument("--rs", type=float, nargs="+", default=list(RS_VALUES))
    parser.add_argument("--settings", nargs="+", default=["open", "corridor"], choices=["open", "corridor"])
    parser.add_argument("--seed", type=int, default=2027)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--euler-steps", type=int, default=None,
                        help="Euler steps of a full generation (default: the sampler's own)")
    parser.add_argument("--numerics", default=DEFAULT_NUMERICS, choices=NUMERICS,
                        help="how the network is evaluated (default: %(default)s; see ditree_gym.numerics)")
    parser.add_argument("--out", default="runs/sampler_eval")
    parser.add_argument("--card", default=None, help="also write a markdown model card here")
    args = parser.parse_args(argv)
    if args.episodes < 1 or (args.euler_steps is not None and args.euler_steps < 1):
        parser.error("--episodes and --euler-steps must be at least 1")
    import torch

    from ditree_gym.sampler.proposer import FlowProposer
    from ditree_gym.sampler.sampler import FlowSampler, check_refinement

    for rs in args.rs:
        try:
            check_refinement(rs)
        except ValueError as err:
            parser.error(str(err))
    torch.set_num_threads(args.threads)
    folder = args.sampler
    if folder is None and args.robot != "ant":
        from ditree_gym.planners.proposer import sampler_folder

        folder = sampler_folder(args.robot)
    sampler = FlowSampler.load(folder, numerics=args.numerics)
    if sampler.robot != args.robot:
        parser.error(f"{folder or 'the shipped sampler'} is the {sampler.robot}'s sampler, not the {args.robot}'s")
    args.euler_steps = sampler.euler_steps if args.euler_steps is None else args.euler_steps
    make = {"open": open_tasks, "corridor": corridor_tasks}
    rows, summary = [], {"command": "python -m ditree_gym.sampler.evaluate " + " ".join(argv if argv is not None else sys.argv[1:]),
                         "settings": {}}
    for setting in args.settings:
        task_rng = np.random.default_rng([args.seed, len(setting)])
        tasks = car_tasks(setting, args.episodes, task_rng) if args.robot == "car" else make[setting](args.episodes, task_rng)
        run = run_robot_policy if args.robot == "car" else run_policy
        for rs in args.rs:
            t0 = time.perf_counter()
            result = run(FlowProposer(rs=rs, sampler=sampler, steps=args.euler_steps), tasks, seed=args.seed)
            for r in result:
                r["rs"] = rs
            rows += result
            stats = summarize(result) | {"wall_seconds": round(time.perf_counter() - t0, 1)}
            summary["settings"].setdefault(setting, {})[f"{rs:g}"] = stats
            print(f"{setting:8s} RS={rs:<5g} success {stats['success_rate']:.0%}  flips {stats['flip_rate']:.0%}  "
                  f"collisions {stats['collision_rate']:.0%}  straightness {stats['mean_straightness'] or float('nan'):.3f}  "
                  f"({stats['wall_seconds']} s)", flush=True)
    summary["euler_steps"] = args.euler_steps
    summary["numerics"] = args.numerics
    summary["latency_one_thread"] = latency(sampler, steps=args.euler_steps)
    print(json.dumps(summary["latency_one_thread"], indent=2))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    with atomic_path(out / "episodes.csv") as tmp:
        tmp.write_text(buf.getvalue())
    write_json(out / "summary.json", summary)
    if args.card:
        write_card(Path(args.card), summary, sampler)
    return 0


if __name__ == "__main__":
    sys.exit(main())

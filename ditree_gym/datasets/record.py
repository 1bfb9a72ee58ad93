"""Record the demonstration dataset: the expert navigating procedurally generated mazes, stored with Minari.

    python -m ditree_gym.datasets.record --transitions 1000000 --workers 2 --out runs/dataset
    python -m ditree_gym.datasets.record --robot car --transitions 600000 --out runs/car_dataset

``--robot`` says whose demonstrations: the Ant's (this module: the SB3 expert walking in MuJoCo) or
the car's (:mod:`ditree_gym.datasets.car`: the pure-pursuit tracker on the bicycle model); each
module gives ``record_chunk``, ``assemble``, ``write_card`` and its defaults, the loop below is shared.

Work is split into chunks, one random maze each, recorded by worker processes and written
atomically as ``<out>/chunks/chunk_XXXXX.npz``; a rerun skips the chunks already there, so an
interrupted generation resumes where it stopped. Chunk ``i`` is seeded by ``(seed, i)`` alone,
so the data does not depend on the number of workers or on interruptions. When every chunk is
there the chunks are assembled into a local Minari dataset (``minari.load_dataset(dataset_id)``)
and a dataset card is written beside it.

Per step the dataset holds the AntMaze observation (27-D proprioception, torso xy, goal xy), the
action, and in ``infos``: full ``qpos``/``qvel``, the current ``goal`` and navigator ``waypoint``
(world, maze units) and ``maze_id``. The maps are stored once, in ``mazes.npz`` beside the
Minari data (``maze_<id>``: (H, W) uint8, 1 = wall) so that local maps can be cut at training time.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from ditree_gym._io import atomic_path, write_json, write_text
from ditree_gym.params import SUCCESS_RADIUS

DEFAULT_DATASET_ID = "ditree/antmaze-procedural-v0"
#: Steps per episode, as in D4RL's and Minari's AntMaze datasets (goals are re-drawn when reached).
EPISODE_STEPS = 1000
#: Episodes recorded in one maze (one chunk): enough to cover a maze, small enough that a chunk
#: takes about half a minute and an interruption loses little.
EPISODES_PER_CHUNK = 10


def record_chunk(seed: int, index: int, out_dir: str, episode_steps: int = EPISODE_STEPS,
                 episodes: int = EPISODES_PER_CHUNK, expert_path: str | None = None) -> str:
    """Record chunk ``index``: a new random maze and ``episodes`` navigation episodes in it."""
    import torch

    torch.set_num_threads(1)  # one process per core
    from ditree_gym.datasets.episodes import maze_env, navigate, random_free_cell
    from ditree_gym.datasets.mazegen import generate_maze, sample_maze_spec
    from ditree_gym.envs.maze import MazeMap
    from ditree_gym.expert import ExpertPolicy

    path = Path(out_dir) / f"chunk_{index:05d}.npz"
    rng = np.random.default_rng(np.random.SeedSequence([seed, index]))
    spec = sample_maze_spec(rng)
    walls = generate_maze(rng, **spec)
    maze = MazeMap.parse(walls)
    policy = ExpertPolicy.load(expert_path)
    first = random_free_cell(maze, rng)
    env = maze_env(maze, first, random_free_cell(maze, rng, first))
    arrays: dict[str, list] = {k: [] for k in ("qpos", "qvel", "actions", "targets", "goals", "invalid")}
    lengths, statuses, reached = [], [], []
    for _ in range(episodes):
        start = random_free_cell(maze, rng)
        ep = navigate(maze, start, lambda r: random_free_cell(maze, r), policy, rng, max_steps=episode_steps, env=env)
        for k in arrays:
            arrays[k].append(getattr(ep, k))
        lengths.append(len(ep))
        statuses.append(ep.status)
        reached.append(ep.goals_reached)
    with atomic_path(path) as tmp:
        np.savez_compressed(
            tmp, walls=walls, spec=json.dumps(spec), lengths=np.array(lengths), statuses=np.array(statuses),
            goals_reached=np.array(reached), **{k: np.concatenate(v) for k, v in arrays.items()},
        )
    return str(path)


def load_chunk(path) -> tuple[np.ndarray, dict, list[dict]]:
    """A chunk file -> (walls, spec, episodes as dicts of arrays with the shapes of :class:`Episode`)."""
    with np.load(path) as z:
        lengths = z["lengths"]
        episodes, s, a = [], 0, 0  # state and action offsets: each episode has T+1 states, T actions
        for i, n in enumerate(lengths):
            episodes.append({
                "qpos": z["qpos"][s:s + n + 1], "qvel": z["qvel"][s:s + n + 1], "actions": z["actions"][a:a + n],
                "targets": z["targets"][a:a + n], "goals": z["goals"][a:a + n], "invalid": z["invalid"][a:a + n],
                "status": str(z["statuses"][i]),
                "goals_reached": int(z["goals_reached"][i]),
            })
            s, a = s + n + 1, a + n
        return z["walls"], json.loads(str(z["spec"])), episodes


def _episode_buffer(ep: dict, maze_id: int, episode_id: int, seed: int):
    from minari.data_collector import EpisodeBuffer

    qpos, qvel, goals = ep["qpos"], ep["qvel"], ep["goals"]
    goal_at_state = np.concatenate([goals, goals[-1:]])  # the goal of the last state is the last step's
    target_at_state = np.concatenate([ep["targets"], ep["targets"][-1:]])
    reached = np.linalg.norm(qpos[1:, :2] - goals, axis=1) <= SUCCESS_RADIUS
    n = len(ep["actions"])
    terminations = np.zeros(n, dtype=bool)
    truncations = np.zeros(n, dtype=bool)
    if ep["status"] in ("collision", "flip"):
        terminations[-1] = True
    else:
        truncations[-1] = True
    return EpisodeBuffer(
        id=episode_id, seed=seed,
        observations={
            "observation": np.concatenate([qpos[:, 2:], qvel], axis=1),
            "achieved_goal": qpos[:, :2].copy(),
            "desired_goal": goal_at_state,
        },
        actions=ep["actions"].astype(np.float32),
        rewards=reached.astype(np.float64).tolist(),
        terminations=terminations.tolist(),
        truncations=truncations.tolist(),
        infos={"qpos": qpos, "qvel": qvel, "waypoint": target_at_state, "maze_id": np.full(n + 1, maze_id, dtype=np.int64),
               # True where the step leading to this state broke the planners' validity test.
               "invalid": np.concatenate([[False], ep["invalid"]])},
    )


def expert_fingerprint(expert_path: str | None = None) -> str:
    """sha256 of the expert's weights, so that a dataset names the policy that drove it."""
    import hashlib

    from ditree_gym.expert.policy import _resolve

    _, weights = _resolve(expert_path)
    return hashlib.sha256(Path(weights).read_bytes()).hexdigest()[:16]


def write_minari(dataset_id: str, buffers: list, observation_space, action_space, mazes: dict, **metadata) -> Path:
    """Create the local Minari dataset ``dataset_id`` from episode ``buffers`` (replacing one of that id),
    with the maps ``mazes`` (``maze_<id>`` -> (H, W) uint8) in ``mazes.npz`` beside its data, written
    atomically; ``metadata``: Minari's ``algorithm_name``, ``code_permalink``, ``description``.
    Returns the dataset's folder. Each robot's recorder (this module, :mod:`ditree_gym.datasets.car`) uses it."""
    import minari

    if dataset_id in minari.list_local_datasets():
        minari.delete_dataset(dataset_id)
    with warnings.catch_warnings():
        # Each maze is its own environment, so the dataset names none (Minari warns about that).
        warnings.filterwarnings("ignore", message=".*(eval_env|env_spec)`? is (set to )?None")
        dataset = minari.create_dataset_from_buffers(
            dataset_id=dataset_id, buffer=buffers, observation_space=observation_space, action_space=action_space,
            author="ditree-gym", author_email="ditree-gym@users.noreply.example", data_format="hdf5", **metadata)
    root = Path(dataset.spec.data_path).parent
    with atomic_path(root / "mazes.npz") as tmp:
        np.savez_compressed(tmp, **mazes)
    return root


def assemble(chunk_paths: list[Path], dataset_id: str, seed: int, command: str, card_path: Path | None,
             expert_id: str = "") -> dict:
    """Build the Minari dataset from chunk files (replacing an older one of that id) and write its card."""
    import gymnasium as gym

    observation_space = gym.spaces.Dict({
        "observation": gym.spaces.Box(-np.inf, np.inf, (27,), np.float64),
        "achieved_goal": gym.spaces.Box(-np.inf, np.inf, (2,), np.float64),
        "desired_goal": gym.spaces.Box(-np.inf, np.inf, (2,), np.float64),
    })
    action_space = gym.spaces.Box(-1.0, 1.0, (8,), np.float32)
    buffers, mazes, specs = [], {}, []
    stats = {"episodes": 0, "transitions": 0, "goals_reached": 0, "episodes_reaching_a_goal": 0, "invalid_steps": 0,
             "flips": 0}
    for maze_id, path in enumerate(chunk_paths):
        walls, spec, episodes = load_chunk(path)
        mazes[f"maze_{maze_id}"] = walls
        specs.append(spec)
        for ep in episodes:
            buffers.append(_episode_buffer(ep, maze_id, len(buffers), seed))
            stats["episodes"] += 1
            stats["transitions"] += len(ep["actions"])
            stats["goals_reached"] += ep["goals_reached"]
            stats["episodes_reaching_a_goal"] += ep["goals_reached"] > 0
            stats["invalid_steps"] += int(ep["invalid"].sum())
            stats["flips"] += ep["status"] == "flip"
    root = write_minari(dataset_id, buffers, observation_space, action_space, mazes,
                        algorithm_name="BFS waypoints + SB3 PPO goal-reaching expert (ditree_gym.datasets.navigator)",
                        code_permalink="ditree_gym/datasets/record.py",
                        description=f"Ant navigating {len(chunk_paths)} procedurally generated mazes (none of the "
                                    f"benchmark's). {command}")
    stats.update(mazes=len(chunk_paths), dataset_id=dataset_id, path=str(root), command=command, expert=expert_id,
                 styles={s: sum(sp["style"] == s for sp in specs) for s in {sp["style"] for sp in specs}})
    if card_path is not None:
        write_card(card_path, stats)
    return stats


def write_card(path: Path, stats: dict) -> None:
    eps = max(1, stats["episodes"])
    text = f"""# Dataset card: `{stats['dataset_id']}`

The Ant of the DiTree AntMaze environments navigating procedurally generated mazes (never one of
the 15 test maps), recorded to train the flow-matching sampler. A stable-baselines3 goal-reaching
expert walks breadth-first routes over free cells (jittered waypoints, occasional detours, action
noise N(0, 0.1)) in the full MuJoCo maze, walls physical as in D4RL; each episode lasts up to
{EPISODE_STEPS} steps of 0.05 s with a new random goal whenever one is reached, and ends early at a
flip. Steps that break the planners' validity test (collision disk of radius 1.2 against a
wall, or a flip) are labelled `infos["invalid"]`.

| | |
| --- | --- |
| episodes | {stats['episodes']:,} |
| transitions | {stats['transitions']:,} |
| mazes | {stats['mazes']:,} ({', '.join(f'{v} {k}' for k, v in sorted(stats['styles'].items()))}) |
| episodes that reached at least one goal | {stats['episodes_reaching_a_goal']:,} ({100 * stats['episodes_reaching_a_goal'] / eps:.1f}%) |
| goals reached | {stats['goals_reached']:,} ({stats['goals_reached'] / eps:.2f} per episode; a random goal is often farther than one episode walks) |
| steps labelled invalid (disk against a wall, or a flip) | {stats['invalid_steps']:,} ({100 * stats['invalid_steps'] / max(1, stats['transitions']):.2f}%) |
| episodes ended by a flip | {stats['flips']} ({100 * stats['flips'] / eps:.1f}%) |
| recording wall time | {stats.get('wall_seconds', float('nan')):.0f} s with {stats.get('workers', '?')} worker processes (summed over resumed runs) |
| expert weights (sha256, 16 hex) | `{stats.get('expert', '')}` |

Per step: `observations` = AntMaze's Dict (27-D proprioception, torso xy, goal xy), `actions` (8
torques), `rewards` (1 within {SUCCESS_RADIUS:g} units of the goal), and `infos` with `qpos` (15),
`qvel` (14), `waypoint` (2), `maze_id`, `invalid`. The maps are in `mazes.npz` beside the data
(`maze_<id>`, 1 = wall, row 0 at the top, 4 units per cell).

Made by:

```bash
{stats['command']}
```

Load with `minari.load_dataset("{stats['dataset_id']}")`. The data is regenerated by that command
(deterministic given the seed), never committed.
"""
    write_text(path, text)


def _recorder(robot: str):
    """The module recording ``robot``'s demonstrations (this one for the Ant)."""
    if robot == "ant":
        return sys.modules[__name__]
    if robot == "car":
        from ditree_gym.datasets import car

        return car
    raise ValueError(f"no demonstrations are recorded for robot {robot!r}; known: ant, car")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robot", default="ant", choices=("ant", "car"), help="whose demonstrations (default: ant)")
    parser.add_argument("--transitions", type=int, default=1_000_000, help="at least this many transitions")
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="runs/dataset", help="folder for chunks and the summary")
    parser.add_argument("--dataset-id", default=None, help="Minari id (default: the robot's, "
                        f"{DEFAULT_DATASET_ID} for the Ant)")
    parser.add_argument("--episode-steps", type=int, default=None, help="steps per episode (default: the robot's)")
    parser.add_argument("--episodes-per-chunk", type=int, default=None, help="episodes per maze (default: the robot's)")
    parser.add_argument("--expert", default=None, help="the Ant's expert artifact folder (default: the shipped one)")
    parser.add_argument("--card", default=None, help="write the dataset card here (markdown)")
    args = parser.parse_args(argv)
    rec = _recorder(args.robot)
    if args.expert is not None and args.robot != "ant":
        parser.error(f"--expert names the Ant's expert; the {args.robot}'s demonstrations are driven by a control law")
    args.dataset_id = rec.DEFAULT_DATASET_ID if args.dataset_id is None else args.dataset_id
    args.episode_steps = rec.EPISODE_STEPS if args.episode_steps is None else args.episode_steps
    args.episodes_per_chunk = rec.EPISODES_PER_CHUNK if args.episodes_per_chunk is None else args.episodes_per_chunk
    for name in ("transitions", "workers", "episode_steps", "episodes_per_chunk"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be at least 1")
    from tqdm import tqdm

    chunk_dir = Path(args.out) / "chunks"
    chunk_dir.mkdir(parents=True, exist_ok=True)
    n_chunks = -(-args.transitions // (args.episode_steps * args.episodes_per_chunk))
    started = time.perf_counter()
    def chunk(i: int) -> Path:
        return chunk_dir / f"chunk_{i:05d}.npz"

    # Episodes that end early hold fewer transitions: keep adding chunks until the target is met.
    first = 0
    with ProcessPoolExecutor(max_workers=args.workers) as pool, tqdm(total=n_chunks, desc="chunks", unit="maze") as bar:
        while True:
            todo = [i for i in range(first, n_chunks) if not chunk(i).is_file()]
            bar.total = n_chunks
            bar.update(n_chunks - first - len(todo))  # chunks recorded by an earlier run
            futures = [pool.submit(rec.record_chunk, args.seed, i, str(chunk_dir), args.episode_steps,
                                   args.episodes_per_chunk, args.expert) for i in todo]
            for future in as_completed(futures):
                future.result()
                bar.update(1)
            total = sum(int(np.load(chunk(i))["lengths"].sum()) for i in range(n_chunks))
            bar.set_postfix(transitions=total)
            if total >= args.transitions:
                break
            first = n_chunks
            n_chunks += -(-(args.transitions - total) // (args.episode_steps * args.episodes_per_chunk))
    wall = time.perf_counter() - started
    summary_path = Path(args.out) / "summary.json"
    if summary_path.is_file():  # a resumed run adds its recording time to the earlier runs'
        wall += float(json.loads(summary_path.read_text()).get("wall_seconds", 0.0))
    command = "python -m ditree_gym.datasets.record " + " ".join(argv if argv is not None else sys.argv[1:])
    paths = [chunk(i) for i in range(n_chunks)]
    expert = expert_fingerprint(args.expert) if args.robot == "ant" else "pure pursuit (ditree_gym.robots.car.CarTracker)"
    stats = rec.assemble(paths, args.dataset_id, args.seed, command, None, expert)
    stats.update(wall_seconds=wall, workers=args.workers, robot=args.robot)
    if args.card:
        rec.write_card(Path(args.card), stats)
    write_json(summary_path, stats)
    print(json.dumps(stats, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

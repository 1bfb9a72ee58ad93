"""The car's demonstrations: the pure-pursuit tracker driving geodesic routes in generated mazes, stored with Minari.

    python -m ditree_gym.datasets.record --robot car --transitions 600000 --out runs/car_dataset

The recording loop (chunks, resume, assembly) is :mod:`ditree_gym.datasets.record`'s; this module
says what one chunk of the car holds and how it becomes a Minari dataset. A chunk is one random
maze of :mod:`ditree_gym.datasets.mazegen` at the car's 1 m cells and ``episodes`` episodes in it.
An episode starts at rest at a random point of a free cell (jittered 0.25 m about its centre) with a
random heading, and chains *segments*: a geodesic route to a random goal cell
(:func:`~ditree_gym.envs.geodesic.geodesic_path` at the car's ``collision_radius``), driven by
:class:`NoisyCarTracker`, then the next goal from where the car is (moving), until
:data:`EPISODE_STEPS` steps or a collision. Every step is :func:`~ditree_gym.robots.car.car_step`
through ``CarRobot.propagate``: the true dynamics, so the actions replay exactly.

Why noise: the tracker alone is one deterministic law per route; the sampler must learn a
*distribution* of chunks that reach a target. Each episode draws a cruise speed, a look-ahead and an
action-noise scale (:data:`NOISE_FRACTION` of each control's range at most), so the data spans
slow and fast driving, tight and wide turns, and corrections.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ditree_gym._io import atomic_path, write_text
from ditree_gym.envs.validity import VALID
from ditree_gym.robots.car import CAR_SCALE, CarSpec, CarTracker

DEFAULT_DATASET_ID = "ditree/carmaze-procedural-v0"
#: Steps per episode: 20 s at 50 Hz, about 20 m at the median cruise speed (several goals).
EPISODE_STEPS = 1000
#: Episodes per maze (one chunk): a chunk takes a few seconds.
EPISODES_PER_CHUNK = 10
#: Per episode, the cruise speed is drawn uniformly from this range, m/s (top speed is 3.7 m/s).
CRUISE_SPEEDS = (0.5, 2.5)
#: Per episode, the pure-pursuit look-ahead, m (the tracker's default is 0.3).
LOOKAHEADS = (0.25, 0.5)
#: Per episode, the action noise's standard deviation is this fraction of each control's range
#: times a uniform draw in [0, 1]: up to 2 1/s on dD/dt and 0.4 rad/s on ddelta/dt.
NOISE_FRACTION = 0.1
#: Carrot held this far (m) beyond the collision radius off the walls (one attempt, no retries:
#: a collision ends the episode and is labelled).
WALL_MARGIN = 0.12
#: Jitter of an episode's start about its cell's centre, m (uniform in a square).
START_JITTER = 0.25


def noisy_tracker(rng: np.random.Generator) -> "NoisyCarTracker":
    """A :class:`NoisyCarTracker` with this episode's draws (cruise speed, look-ahead, noise scale)."""
    spec = CarSpec()
    sigma = NOISE_FRACTION * rng.uniform() * (spec.action_high - spec.action_low)
    return NoisyCarTracker(sigma, lookahead=float(rng.uniform(*LOOKAHEADS)), wall_margins=(WALL_MARGIN,),
                           cruise_speed=float(rng.uniform(*CRUISE_SPEEDS)))


class NoisyCarTracker(CarTracker):
    """:class:`~ditree_gym.robots.car.CarTracker` plus Gaussian action noise ``sigma`` (2,) (1/s, rad/s),
    drawn from the episode's generator at every step, clipped to the action bounds."""

    def __init__(self, sigma: np.ndarray, **kwargs):
        super().__init__(**kwargs)
        self.sigma = np.asarray(sigma, dtype=np.float64)

    def control(self, state, carrot, robot, rng):
        return robot.clip(super().control(state, carrot, robot, rng) + self.sigma * rng.standard_normal(2))


def _random_start(robot, maze, rng) -> np.ndarray:
    """A valid state at rest in a random free cell (jittered, random heading)."""
    from ditree_gym.datasets.episodes import random_free_cell

    for _ in range(100):
        r, c = random_free_cell(maze, rng)
        xy = np.asarray(maze.cell_to_xy(np.array([r, c])), dtype=np.float64).reshape(2) + rng.uniform(-START_JITTER, START_JITTER, 2)
        state = np.array([xy[0], xy[1], rng.uniform(-np.pi, np.pi), 0.0, 0.0, 0.0])
        if robot.codes(state) == VALID:
            return state
    raise RuntimeError("no valid start state found in 100 draws")


def record_episode(walls: np.ndarray, rng: np.random.Generator, steps: int = EPISODE_STEPS) -> dict:
    """One episode in the maze ``walls`` (see the module docstring) -> a dict of arrays: ``states``
    (T+1, 6), ``actions`` (T, 2), ``goals`` (T, 2) the segment's goal xy (m, world), ``invalid``
    (T,) whether the step collided; ``status`` (``"collision"``, else ``"time"``: the step limit, or
    a route the tracker stopped short of), ``goals_reached``, ``segments``."""
    from ditree_gym.datasets.episodes import random_free_cell
    from ditree_gym.envs.geodesic import geodesic_path
    from ditree_gym.envs.maze import MazeError
    from ditree_gym.envs.scenarios import make_scenario

    spec = CarSpec()
    tracker = noisy_tracker(rng)
    states, actions, goals, invalid = [], [], [], []
    status, reached, segments = "time", 0, 0
    robot = state = None
    while sum(len(a) for a in actions) < steps:
        here = None if state is None else tuple(int(v) for v in np.asarray(robot.maze.xy_to_cell(state[:2])).reshape(2))
        goal_cell = random_free_cell(robot.maze if robot is not None else _maze(walls), rng, other_than=here)
        start_cell = here if here is not None else random_free_cell(_maze(walls), rng, other_than=goal_cell)
        if start_cell == goal_cell:
            continue
        try:
            robot = spec.build(make_scenario(walls, start_cell, goal_cell, scale=CAR_SCALE, name="dataset"))
        except MazeError:  # an unreachable pair (not in a connected maze, but cheap to guard): draw again
            continue
        if state is None:
            state = _random_start(robot, robot.maze, rng)
            states.append(state)
        try:
            _, route = geodesic_path(walls, state[:2], robot.scenario.goal_xy, robot.collision_radius, CAR_SCALE)
        except ValueError:  # the car's centre closer to a wall than the route's radius: stop here
            break
        if len(route) == 0:
            break
        left = steps - sum(len(a) for a in actions)
        prop = tracker.track(state, route, robot, left, rng)
        segments += 1
        if len(prop.actions) == 0:
            break
        states.append(prop.snapshots)
        actions.append(prop.actions)
        goals.append(np.tile(robot.scenario.goal_xy, (len(prop.actions), 1)))
        bad = np.zeros(len(prop.actions), dtype=bool)
        if prop.status == "collision":
            bad[-1] = True
        invalid.append(bad)
        state = prop.snapshots[-1]
        if prop.status == "collision":
            status = "collision"
            break
        if prop.status == "goal":
            reached += 1
        elif prop.status == "running" and len(prop.actions) < left:
            break  # stopped short of the route's end without an event: the tracker gave up
    states_arr = np.vstack([np.atleast_2d(s) for s in states]) if states else np.zeros((0, 6))
    acts = np.vstack(actions) if actions else np.zeros((0, 2))
    return {"states": states_arr, "actions": acts, "goals": np.vstack(goals) if goals else np.zeros((0, 2)),
            "invalid": np.concatenate(invalid) if invalid else np.zeros(0, dtype=bool), "status": status,
            "goals_reached": reached, "segments": segments}


_MAZES: dict = {}


def _maze(walls: np.ndarray):
    from ditree_gym.envs.maze import MazeMap

    key = walls.tobytes() + bytes(walls.shape)
    if key not in _MAZES:
        _MAZES.clear()
        _MAZES[key] = MazeMap.parse(walls, scale=CAR_SCALE)
    return _MAZES[key]


def record_chunk(seed: int, index: int, out_dir: str, episode_steps: int = EPISODE_STEPS,
                 episodes: int = EPISODES_PER_CHUNK, expert_path: str | None = None) -> str:
    """Record chunk ``index`` (a maze and ``episodes`` episodes), seeded by ``(seed, index)`` alone;
    written atomically to ``<out_dir>/chunk_XXXXX.npz``. ``expert_path`` is unused (the car's expert
    is a control law, not weights)."""
    del expert_path
    from ditree_gym.datasets.mazegen import generate_maze, sample_maze_spec

    path = Path(out_dir) / f"chunk_{index:05d}.npz"
    rng = np.random.default_rng(np.random.SeedSequence([seed, index]))
    spec = sample_maze_spec(rng)
    walls = generate_maze(rng, **spec)
    eps = [record_episode(walls, rng, episode_steps) for _ in range(episodes)]
    eps = [e for e in eps if len(e["actions"])]
    with atomic_path(path) as tmp:
        np.savez_compressed(
            tmp, walls=walls, spec=json.dumps(spec), lengths=np.array([len(e["actions"]) for e in eps], dtype=np.int64),
            statuses=np.array([e["status"] for e in eps]), goals_reached=np.array([e["goals_reached"] for e in eps]),
            segments=np.array([e["segments"] for e in eps]),
            states=np.concatenate([e["states"] for e in eps]) if eps else np.zeros((0, 6)),
            actions=np.concatenate([e["actions"] for e in eps]) if eps else np.zeros((0, 2)),
            goals=np.concatenate([e["goals"] for e in eps]) if eps else np.zeros((0, 2)),
            invalid=np.concatenate([e["invalid"] for e in eps]) if eps else np.zeros(0, dtype=bool),
        )
    return str(path)


def load_chunk(path) -> tuple[np.ndarray, dict, list[dict]]:
    """A chunk file -> (walls, spec, episodes as dicts of arrays, as :func:`record_episode` returns)."""
    with np.load(path) as z:
        out, s, a = [], 0, 0
        for i, n in enumerate(z["lengths"]):
            out.append({"states": z["states"][s:s + n + 1], "actions": z["actions"][a:a + n],
                        "goals": z["goals"][a:a + n], "invalid": z["invalid"][a:a + n], "status": str(z["statuses"][i]),
                        "goals_reached": int(z["goals_reached"][i]), "segments": int(z["segments"][i])})
            s, a = s + n + 1, a + n
        return z["walls"], json.loads(str(z["spec"])), out


def _episode_buffer(ep: dict, maze_id: int, episode_id: int, seed: int):
    from minari.data_collector import EpisodeBuffer

    states, goals, n = ep["states"], ep["goals"], len(ep["actions"])
    goal_at_state = np.concatenate([goals, goals[-1:]])
    reached = np.linalg.norm(states[1:, :2] - goals, axis=1) <= CarSpec().success_radius
    terminations = np.zeros(n, dtype=bool)
    truncations = np.zeros(n, dtype=bool)
    (terminations if ep["status"] == "collision" else truncations)[-1] = True
    return EpisodeBuffer(
        id=episode_id, seed=seed,
        observations={"observation": states.copy(), "achieved_goal": states[:, :2].copy(), "desired_goal": goal_at_state},
        actions=ep["actions"].astype(np.float64), rewards=reached.astype(np.float64).tolist(),
        terminations=terminations.tolist(), truncations=truncations.tolist(),
        infos={"maze_id": np.full(n + 1, maze_id, dtype=np.int64),
               "invalid": np.concatenate([[False], ep["invalid"]])},
    )


def assemble(chunk_paths: list[Path], dataset_id: str, seed: int, command: str, card_path: Path | None,
             expert_id: str = "") -> dict:
    """Build the car's Minari dataset from chunk files (replacing one of that id) and write its card."""
    import gymnasium as gym

    from ditree_gym.datasets.record import write_minari

    spec = CarSpec()
    observation_space = gym.spaces.Dict({
        "observation": gym.spaces.Box(-np.inf, np.inf, (6,), np.float64),
        "achieved_goal": gym.spaces.Box(-np.inf, np.inf, (2,), np.float64),
        "desired_goal": gym.spaces.Box(-np.inf, np.inf, (2,), np.float64),
    })
    action_space = gym.spaces.Box(spec.action_low, spec.action_high, (2,), np.float64)
    buffers, mazes, specs = [], {}, []
    stats = {"episodes": 0, "transitions": 0, "segments": 0, "goals_reached": 0, "collisions": 0,
             "episodes_reaching_a_goal": 0, "speed_max": 0.0}
    speeds = []
    for maze_id, path in enumerate(chunk_paths):
        walls, mspec, episodes = load_chunk(path)
        mazes[f"maze_{maze_id}"] = walls
        specs.append(mspec)
        for ep in episodes:
            buffers.append(_episode_buffer(ep, maze_id, len(buffers), seed))
            stats["episodes"] += 1
            stats["transitions"] += len(ep["actions"])
            stats["segments"] += ep["segments"]
            stats["goals_reached"] += ep["goals_reached"]
            stats["collisions"] += ep["status"] == "collision"
            stats["episodes_reaching_a_goal"] += ep["goals_reached"] > 0
            speeds.append(ep["states"][:, 3])
    v = np.concatenate(speeds) if speeds else np.zeros(1)
    stats.update(speed_median=float(np.median(v)), speed_p90=float(np.quantile(v, 0.9)), speed_max=float(v.max()))
    root = write_minari(dataset_id, buffers, observation_space, action_space, mazes,
                        algorithm_name="geodesic routes + noisy pure pursuit (ditree_gym.datasets.car)",
                        code_permalink="ditree_gym/datasets/car.py",
                        description=f"DiTree's car driving {len(chunk_paths)} procedurally generated mazes (none of "
                                    f"the benchmark's). {command}")
    stats.update(mazes=len(chunk_paths), dataset_id=dataset_id, path=str(root), command=command, expert=expert_id,
                 styles={s: sum(sp["style"] == s for sp in specs) for s in {sp["style"] for sp in specs}})
    if card_path is not None:
        write_card(card_path, stats)
    return stats


def write_card(path: Path, stats: dict) -> None:
    seg = max(1, stats["segments"])
    eps = max(1, stats["episodes"])
    text = f"""# Dataset card: `{stats['dataset_id']}`

DiTree's car (dynamic bicycle model, `ditree_gym.robots.car`) driving procedurally generated mazes
of 1 m cells (never one of the 15 test maps), recorded to train the car's flow-matching sampler.
Each episode starts at rest at a random point and heading in a free cell and drives geodesic routes
to random goal cells one after the other with the pure-pursuit tracker, perturbed per episode
(cruise speed {CRUISE_SPEEDS[0]}-{CRUISE_SPEEDS[1]} m/s, look-ahead {LOOKAHEADS[0]}-{LOOKAHEADS[1]} m,
Gaussian action noise up to {NOISE_FRACTION:g} of each control's range), for up to {EPISODE_STEPS}
steps of 0.02 s; a collision (either disc against a wall, checked every step) ends the episode and
its step is labelled `infos["invalid"]`.

| | |
| --- | --- |
| episodes | {stats['episodes']:,} |
| transitions | {stats['transitions']:,} |
| mazes | {stats['mazes']:,} ({', '.join(f'{v} {k}' for k, v in sorted(stats['styles'].items()))}) |
| route segments driven | {stats['segments']:,} |
| segments that reached their goal | {stats['goals_reached']:,} ({100 * stats['goals_reached'] / seg:.1f}%; the others were cut by the episode's end or a collision) |
| episodes ended by a collision | {stats['collisions']:,} ({100 * stats['collisions'] / eps:.1f}%) |
| speed, m/s: median / 90th percentile / max | {stats['speed_median']:.2f} / {stats['speed_p90']:.2f} / {stats['speed_max']:.2f} |
| recording wall time | {stats.get('wall_seconds', float('nan')):.0f} s with {stats.get('workers', '?')} worker processes (summed over resumed runs) |

Per step: `observations` = the car env's Dict (`observation`: the state x, y, psi, v, D, delta;
`achieved_goal`: x, y; `desired_goal`: the segment's goal, m, world), `actions` (dD/dt, ddelta/dt),
`rewards` (1 within 0.5 m of the goal), `infos` with `maze_id` and `invalid`. The maps are in
`mazes.npz` beside the data (`maze_<id>`, 1 = wall, row 0 at the top, 1 m per cell).

Made by:

```bash
{stats['command']}
```

Load with `minari.load_dataset("{stats['dataset_id']}")`. Regenerated by that command
(deterministic given the seed), never committed.
"""
    write_text(path, text)

"""What the car's flow sampler sees and how it learns: its conditioning, warm start and training examples.

The network, its normaliser and the sampling loop are the Ant's (``model.py``, ``sampler.py``);
only what goes in and comes out differs, and the checkpoint's ``flow.json`` says which robot it is
(``"robot": "car"``), so :class:`~ditree_gym.sampler.sampler.FlowSampler` picks this module's
:class:`CarConditioning` for it. DiTree's car settings, kept: history 1, prediction horizon 64,
action horizon 8, one Euler step, a 20 x 20 local map of 0.2 m cells (:data:`~ditree_gym.robots.car.CAR_MAP_RESOLUTION`).

**Conditioning** (:func:`car_condition`, ``CAR_COND`` numbers per query), in the heading frame of
the newest state (x forward along psi, y left), so nothing depends on where the car is or which way
it points: per history state its speed ``v`` (m/s), throttle ``D`` and steering angle ``delta``
(rad); then the previous action (dD/dt 1/s, ddelta/dt rad/s) and the target's direction (unit
vector, 2) and distance squashed as ``tanh(d / CAR_TARGET_SCALE)``. Every operation is elementwise
IEEE with :mod:`ditree_gym.numerics`' sin, cos and tanh: the same bits on every machine.

**Warm start** (RS < 1, :func:`car_warm_start`): the tracker's pure-pursuit law
(:func:`~ditree_gym.robots.car.pursuit_controls`) aimed at the target and rolled out on the true
bicycle model (the car needs no fitted proxy: its model is cheap and exact), plus the paper's noise
``sigma_t = sigma_0 (1 - t / H)`` in units of each control's standard deviation in the data.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ditree_gym import numerics as nx
from ditree_gym.robots.car import CAR_SCALE, CarSpec, car_local_maps, car_step, pursuit_controls

#: States the model sees: DiTree's car configuration (observation history 1). The car's state is
#: its whole dynamic state, so one is enough (the Ant needs three for the phase of its gait).
CAR_HISTORY: int = 1
#: Actions per proposal (DiTree's prediction horizon): 1.28 s, about 1.3 m at the data's median speed.
CAR_CHUNK: int = 64
#: Actions executed per proposal before the next query (DiTree's car action horizon).
CAR_ACTION_HORIZON: int = 8
#: Euler steps of a full generation (DiTree's car: one).
CAR_EULER_STEPS: int = 1
#: Target distance squashing, m: one maze cell.
CAR_TARGET_SCALE: float = 1.0
#: Hindsight targets in training: the centre this many steps after the chunk starts. 16 steps
#: (0.32 s) is the shortest offset with a clear direction at low speed; 192 (3.8 s, several cells
#: at the median speed) reaches around corners, so a far target behind a wall is learnt as a route.
CAR_HINDSIGHT_MIN: int = 16
CAR_HINDSIGHT_MAX: int = 192
#: Warm-start noise scale sigma_0 in units of each control's standard deviation in the data (the Ant's value).
CAR_WARM_START_SIGMA0: float = 0.5
#: Cruise speed of the warm start's pursuit law, m/s (the tracker's).
CAR_WARM_START_SPEED: float = 1.0

STATE_FEATURES = 3
ACTION_DIM = 2


def car_condition_size(history: int = CAR_HISTORY) -> int:
    return history * STATE_FEATURES + ACTION_DIM + 3


def car_condition(qpos: np.ndarray, qvel: np.ndarray, prev_action: np.ndarray, target_xy: np.ndarray) -> np.ndarray:
    """Conditioning vector of each query -> (B, :func:`car_condition_size`\\(H)) float32.

    ``qpos`` (B, H, 3): x, y (m), psi (rad), world, oldest first; ``qvel`` (B, H, 3): v (m/s), D, delta
    (rad); ``prev_action`` (B, 2); ``target_xy`` (B, 2), m, world (the car's :meth:`~ditree_gym.robots.car.CarRobot.query` layout).
    """
    qpos = np.asarray(qpos, dtype=np.float64)
    qvel = np.asarray(qvel, dtype=np.float64)
    if qpos.ndim != 3 or qpos.shape[2] != 3 or qvel.shape != qpos.shape:
        raise ValueError(f"car qpos and qvel must both be (B, H, 3), got {qpos.shape} and {qvel.shape}")
    b, h = qpos.shape[:2]
    prev = np.asarray(prev_action, dtype=np.float64)
    target = np.asarray(target_xy, dtype=np.float64)
    if prev.shape != (b, ACTION_DIM) or target.shape != (b, 2):
        raise ValueError(f"prev_action must be ({b}, 2) and target_xy ({b}, 2), got {prev.shape} and {target.shape}")
    now = qpos[:, -1]
    sin, cos = nx.sin_cos(now[:, 2])
    dx, dy = target[:, 0] - now[:, 0], target[:, 1] - now[:, 1]
    fwd, left = cos * dx + sin * dy, cos * dy - sin * dx
    dist = np.sqrt(fwd * fwd + left * left)
    safe = np.where(dist > 1e-9, dist, 1.0)
    direction = np.stack([np.where(dist > 1e-9, fwd / safe, 0.0), np.where(dist > 1e-9, left / safe, 0.0)], axis=1)
    squash = nx.tanh(dist / CAR_TARGET_SCALE)[:, None]
    return np.concatenate([qvel.reshape(b, h * STATE_FEATURES), prev, direction, squash], axis=1).astype(np.float32)


def car_warm_start(qpos: np.ndarray, qvel: np.ndarray, target_xy: np.ndarray, rng: np.random.Generator,
                   action_std: np.ndarray, horizon: int = CAR_CHUNK, sigma0: float = CAR_WARM_START_SIGMA0,
                   spec: CarSpec | None = None) -> np.ndarray:
    """Warm-start chunks (B, horizon, 2) from the newest states ``qpos`` (B, 3), ``qvel`` (B, 3) toward
    ``target_xy`` (B, 2), m, world: pure pursuit on the bicycle model plus noise of scale ``sigma_0
    (1 - t / horizon) action_std`` (``action_std`` (2,), the data's), clipped to the action bounds."""
    spec = CarSpec() if spec is None else spec
    s = np.concatenate([np.asarray(qpos, dtype=np.float64), np.asarray(qvel, dtype=np.float64)], axis=1)
    target = np.asarray(target_xy, dtype=np.float64)
    noise = rng.standard_normal((len(s), horizon, ACTION_DIM))
    out = np.empty((len(s), horizon, ACTION_DIM))
    low, high = spec.action_low, spec.action_high
    for t in range(horizon):
        u = pursuit_controls(s, target, spec, cruise_speed=CAR_WARM_START_SPEED)
        u = np.minimum(np.maximum(u + (sigma0 * (1.0 - t / horizon)) * action_std * noise[:, t], low), high)
        out[:, t] = u
        s = car_step(s, u, spec)
    return out


class CarConditioning:
    """The car's side of :class:`~ditree_gym.sampler.sampler.FlowSampler` and
    :class:`~ditree_gym.sampler.proposer.FlowProposer`: its features, warm start and output bounds."""

    robot = "car"
    history = CAR_HISTORY
    action_dim = ACTION_DIM
    chunk = CAR_CHUNK
    action_horizon = CAR_ACTION_HORIZON
    euler_steps = CAR_EULER_STEPS
    cond_dim = car_condition_size(CAR_HISTORY)

    def __init__(self, spec: CarSpec | None = None):
        self.spec = CarSpec() if spec is None else spec
        self.action_low, self.action_high = self.spec.action_low, self.spec.action_high

    def features(self, query, portable: bool = True) -> np.ndarray:
        del portable  # always portable: there is no libm path to keep
        return car_condition(query.qpos, query.qvel, query.prev_action, query.target_xy)

    def warm_start(self, sampler, query, rng, horizon: int, portable: bool = True) -> np.ndarray:
        del portable
        std = sampler.normalizer.action_std.detach().double().numpy()
        return car_warm_start(query.qpos[:, -1], query.qvel[:, -1], query.target_xy, rng, std, horizon, spec=self.spec)

    def has_warm_start(self, sampler) -> bool:
        return True


# ----- training examples ------------------------------------------------------------------------

@dataclass
class CarDemonstrations:
    """All car episodes concatenated: ``states`` (N, 6), ``actions`` (N, 2) (``actions[j]`` leads from
    state ``j`` to ``j + 1``; zeros after an episode's last state), ``maps`` (N, 20, 20) uint8,
    ``episode_start`` / ``episode_end`` (N,), ``maze_id`` (N,), ``starts``: states where a chunk of
    :data:`CAR_CHUNK` valid steps begins."""

    states: np.ndarray
    actions: np.ndarray
    maps: np.ndarray
    episode_start: np.ndarray
    episode_end: np.ndarray
    maze_id: np.ndarray
    starts: np.ndarray

    def split(self, holdout_every: int = 10) -> tuple[np.ndarray, np.ndarray]:
        """Chunk starts for training and validation: every ``holdout_every``-th maze held out."""
        held = self.maze_id[self.starts] % holdout_every == 0
        return self.starts[~held], self.starts[held]

    def batch(self, idx: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """Examples at states ``idx`` (B,): ``cond`` (B, C), ``maps`` (B, 20, 20), ``actions`` (B, 64, 2), float32."""
        idx = np.asarray(idx)
        prev = np.where((idx > self.episode_start[idx])[:, None], self.actions[np.maximum(idx - 1, 0)], 0.0)
        k = rng.integers(CAR_HINDSIGHT_MIN, CAR_HINDSIGHT_MAX + 1, size=len(idx))
        target = self.states[np.minimum(idx + k, self.episode_end[idx]), :2]
        s = self.states[idx][:, None]
        cond = car_condition(s[..., 0:3], s[..., 3:6], prev, target)
        chunk = self.actions[idx[:, None] + np.arange(CAR_CHUNK)[None]]
        return {"cond": cond, "maps": self.maps[idx].astype(np.float32), "actions": chunk.astype(np.float32)}


def load_car_demonstrations(dataset_id: str, max_episodes: int | None = None, progress: bool = True) -> CarDemonstrations:
    """Read the car's Minari dataset (:mod:`ditree_gym.datasets.car`) and cut every state's local map."""
    import minari

    from ditree_gym.envs.maze import MazeMap
    from ditree_gym.sampler.data import DatasetError, valid_chunk_starts

    try:
        dataset = minari.load_dataset(dataset_id)
    except Exception as err:  # minari raises several types for a missing dataset
        raise DatasetError(f"cannot load the Minari dataset {dataset_id!r} ({err}); record it with "
                           f"`python -m ditree_gym.datasets.record --robot car`") from None
    maps_file = Path(dataset.spec.data_path).parent / "mazes.npz"
    if not maps_file.is_file():
        raise DatasetError(f"{maps_file} is missing: the dataset's mazes are stored there by the recorder")
    with np.load(maps_file) as z:
        mazes = {int(k.split("_")[1]): MazeMap.parse(z[k], scale=CAR_SCALE) for k in z.files}
    cols: dict[str, list] = {k: [] for k in ("states", "actions", "maps", "episode_start", "episode_end", "maze_id", "starts")}
    offset = 0
    episodes = dataset.iterate_episodes()
    if progress:
        from tqdm import tqdm

        episodes = tqdm(episodes, total=dataset.total_episodes if max_episodes is None else max_episodes,
                        desc="demonstrations", unit="episode")
    for n, ep in enumerate(episodes):
        if max_episodes is not None and n >= max_episodes:
            break
        states = np.asarray(ep.observations["observation"], dtype=np.float64)
        if states.ndim != 2 or states.shape[1] != 6 or "invalid" not in ep.infos or "maze_id" not in ep.infos:
            raise DatasetError(f"dataset {dataset_id!r} is not a car recording (observation (T+1, 6), infos invalid/maze_id)")
        steps, count = len(ep.actions), len(states)
        actions = np.zeros((count, ACTION_DIM))
        actions[:steps] = ep.actions
        ok = valid_chunk_starts(ep.infos["invalid"], steps, CAR_CHUNK)
        maze_id = int(ep.infos["maze_id"][0])
        cols["states"].append(states)
        cols["actions"].append(actions)
        cols["maps"].append(car_local_maps(mazes[maze_id], states).astype(np.uint8))
        cols["episode_start"].append(np.full(count, offset))
        cols["episode_end"].append(np.full(count, offset + count - 1))
        cols["maze_id"].append(np.full(count, maze_id))
        cols["starts"].append(ok + offset)
        offset += count
    if offset == 0:
        raise DatasetError(f"dataset {dataset_id!r} has no episodes")
    return CarDemonstrations(**{k: np.concatenate(v) for k, v in cols.items()})

"""Training examples from the Minari demonstration dataset.

An example is a chunk of ``CHUNK`` consecutive actions starting at step ``i`` of an episode, with
what the model is conditioned on at ``i``: the last ``HISTORY`` states, the previous action, the
local map and a *hindsight* target, the torso xy some ``k`` steps later in the same episode
(``k`` uniform in [HINDSIGHT_MIN, HINDSIGHT_MAX], cut at the episode's end). The target is drawn
afresh every time an example is used, so the model sees many targets per chunk.

Chunks containing a step labelled ``invalid`` (collision disk against a wall, or a flip) are left
out: the planner would cut such an edge, so the sampler should not learn to propose it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ditree_gym.envs.maze import MazeMap
from ditree_gym.sampler.features import condition_features, local_maps
from ditree_gym.sampler.params import CHUNK, HINDSIGHT_MAX, HINDSIGHT_MIN, HISTORY


class DatasetError(RuntimeError):
    """The demonstration dataset is missing or not what the sampler expects."""


@dataclass
class Demonstrations:
    """All episodes concatenated. States: ``qpos`` (N, 15), ``qvel`` (N, 14), ``maps`` (N, 20, 20)
    uint8 (the local map of each state); actions: ``actions`` (N, 8) where ``actions[j]`` leads from
    state ``j`` to ``j + 1`` (the last state of an episode has a zero placeholder);
    ``episode_start`` / ``episode_end`` (N,): index of the first / last state of each state's
    episode; ``maze_id`` (N,); ``starts``: indices of the states where a valid chunk begins."""

    qpos: np.ndarray
    qvel: np.ndarray
    actions: np.ndarray
    maps: np.ndarray
    episode_start: np.ndarray
    episode_end: np.ndarray
    maze_id: np.ndarray
    starts: np.ndarray

    def split(self, holdout_every: int = 10) -> tuple[np.ndarray, np.ndarray]:
        """Chunk starts for training and validation: every ``holdout_every``-th maze is held out,
        so the validation loss measures mazes the model has never seen."""
        held = self.maze_id[self.starts] % holdout_every == 0
        return self.starts[~held], self.starts[held]

    def batch(self, idx: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """Examples starting at states ``idx`` (B,): ``cond`` (B, C) float32, ``maps`` (B, 20, 20)
        float32, ``actions`` (B, CHUNK, 8) float32, with freshly drawn hindsight targets."""
        idx = np.asarray(idx)
        hist = idx[:, None] + np.arange(-HISTORY + 1, 1)[None]
        hist = np.maximum(hist, self.episode_start[idx][:, None])  # repeat the first state at an episode's start
        prev = np.where((idx > self.episode_start[idx])[:, None], self.actions[np.maximum(idx - 1, 0)], 0.0)
        k = rng.integers(HINDSIGHT_MIN, HINDSIGHT_MAX + 1, size=len(idx))
        target = self.qpos[np.minimum(idx + k, self.episode_end[idx]), :2]
        cond = condition_features(self.qpos[hist], self.qvel[hist], prev, target)
        chunk = self.actions[idx[:, None] + np.arange(CHUNK)[None]]
        return {"cond": cond, "maps": self.maps[idx].astype(np.float32), "actions": chunk.astype(np.float32)}


def valid_chunk_starts(invalid: np.ndarray, steps: int, chunk: int) -> np.ndarray:
    """States of an episode of ``steps`` actions where ``chunk`` consecutive valid steps begin: ``invalid``
    (steps + 1,) marks the step *into* each state (Minari's per-state infos), so step t is bad when
    ``invalid[t + 1]`` is. Returns the indices (ascending)."""
    bad = np.concatenate([np.asarray(invalid[1:steps + 1]).astype(np.int64), [0]])
    states = steps + 1
    bad_in_chunk = np.convolve(bad, np.ones(chunk, dtype=np.int64))[chunk - 1:chunk - 1 + states]  # bad[t:t+chunk].sum()
    return np.flatnonzero((np.arange(states) + chunk <= steps) & (bad_in_chunk == 0))


def load_demonstrations(dataset_id: str, max_episodes: int | None = None, progress: bool = True) -> Demonstrations:
    """Read the Minari dataset ``dataset_id`` (recorded by ``ditree_gym.datasets.record``) and cut
    every state's local map from the maze it was recorded in."""
    import minari

    try:
        dataset = minari.load_dataset(dataset_id)
    except Exception as err:  # minari raises several types for a missing dataset
        raise DatasetError(f"cannot load the Minari dataset {dataset_id!r} ({err}); record it with `make dataset`") from None
    maps_file = Path(dataset.spec.data_path).parent / "mazes.npz"
    if not maps_file.is_file():
        raise DatasetError(f"{maps_file} is missing: the dataset's mazes are stored there by ditree_gym.datasets.record")
    with np.load(maps_file) as z:
        mazes = {int(k.split("_")[1]): MazeMap.parse(z[k]) for k in z.files}
    columns: dict[str, list] = {k: [] for k in ("qpos", "qvel", "actions", "maps", "episode_start", "episode_end",
                                                "maze_id", "starts")}
    offset = 0
    episodes = dataset.iterate_episodes()
    if progress:
        from tqdm import tqdm

        episodes = tqdm(episodes, total=dataset.total_episodes if max_episodes is None else max_episodes,
                        desc="demonstrations", unit="episode")
    for n, ep in enumerate(episodes):
        if max_episodes is not None and n >= max_episodes:
            break
        info = ep.infos
        if "qpos" not in info or "invalid" not in info or "maze_id" not in info:
            raise DatasetError(f"dataset {dataset_id!r} lacks infos qpos/qvel/invalid/maze_id: not a ditree-gym recording")
        qpos, qvel = info["qpos"], info["qvel"]
        states = len(qpos)
        steps = len(ep.actions)
        maze_id = int(info["maze_id"][0])
        actions = np.zeros((states, 8))
        actions[:steps] = ep.actions
        start_ok = valid_chunk_starts(info["invalid"], steps, CHUNK)
        columns["qpos"].append(qpos)
        columns["qvel"].append(qvel)
        columns["actions"].append(actions)
        columns["maps"].append(local_maps(mazes[maze_id], qpos).astype(np.uint8))
        columns["episode_start"].append(np.full(states, offset))
        columns["episode_end"].append(np.full(states, offset + states - 1))
        columns["maze_id"].append(np.full(states, maze_id))
        columns["starts"].append(start_ok + offset)
        offset += states
    if offset == 0:
        raise DatasetError(f"dataset {dataset_id!r} has no episodes")
    return Demonstrations(**{k: np.concatenate(v) for k, v in columns.items()})

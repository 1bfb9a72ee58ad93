"""Evaluate a goal-reaching Ant expert on open floor.

``python -m ditree_gym.expert.evaluate --episodes 100 --seed 123`` runs the shipped expert from
fresh starts (model ``qpos0`` plus reset noise, random yaw) towards goals ``--dmin``-``--dmax``
units away in uniform random directions. An episode succeeds when the torso centre comes within
``--radius`` units (0.5, tighter than the maze's 1.8-unit success radius) before ``--max-steps``
(1200 steps = 60 s simulated) and without a flip. The goal never changes during an episode.

Speed is the goal-directed speed: (initial distance - final distance) / elapsed simulated time,
units/s, averaged over episodes; for reached episodes it is also given as initial distance / time
to reach.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Callable

import mujoco
import numpy as np

from ditree_gym.expert.goal_env import (
    GOAL_REACH_RADIUS,
    expert_observation,
    is_flipped,
    load_ant_model,
    reset_ant,
    sample_goal,
    step_ant,
)
from ditree_gym.params import FRAME_SKIP


def run_episodes(
    policy_fn: Callable[[np.ndarray], np.ndarray],
    episodes: int,
    seed: int,
    dmin: float = 1.0,
    dmax: float = 8.0,
    radius: float = GOAL_REACH_RADIUS,
    max_steps: int = 1200,
    batch: int = 50,
) -> dict:
    """Roll out ``episodes`` goal-reaching episodes, ``batch`` at a time (one policy call per step).

    Args:
        policy_fn: maps observations (B, 29) (:func:`expert_observation`) to actions (B, 8) in [-1, 1].
        seed: seeds one generator that draws every start and goal, so a seed fixes the episode set.
        dmin, dmax: goal distance range from the start torso position (units).
        radius: success radius around the goal (units). max_steps: control steps (dt = 0.05 s).

    Returns:
        dict with ``reached_pct``, ``flip_pct``, ``timeout_pct``, ``speed_mean`` (units/s, progress
        over elapsed time, all episodes), ``reach_speed_mean`` (units/s, initial distance / time to
        reach, reached episodes), ``reach_time_mean`` (s), and per-episode arrays.
    """
    model = load_ant_model()
    dt = model.opt.timestep * FRAME_SKIP
    rng = np.random.default_rng(seed)
    d0s, dends, steps_used, reached, flipped = [], [], [], [], []
    for start in range(0, episodes, batch):
        n = min(batch, episodes - start)
        datas = [mujoco.MjData(model) for _ in range(n)]
        goals = np.zeros((n, 2))
        for i, d in enumerate(datas):
            reset_ant(model, d, rng)
            goals[i] = sample_goal(rng, d.qpos[:2], dmin, dmax)
        d0 = np.linalg.norm(goals - np.array([d.qpos[:2] for d in datas]), axis=1)
        active = np.ones(n, bool)
        done_steps = np.full(n, max_steps)
        rch = np.zeros(n, bool)
        flp = np.zeros(n, bool)
        dend = d0.copy()
        for t in range(max_steps):
            idx = np.flatnonzero(active)
            if idx.size == 0:
                break
            qpos = np.array([datas[i].qpos for i in idx])
            qvel = np.array([datas[i].qvel for i in idx])
            act = np.asarray(policy_fn(expert_observation(qpos, qvel, goals[idx])))
            for k, i in enumerate(idx):
                step_ant(model, datas[i], act[k])
                dist = float(np.linalg.norm(goals[i] - datas[i].qpos[:2]))
                dend[i] = dist
                if is_flipped(datas[i].qpos):
                    flp[i], active[i], done_steps[i] = True, False, t + 1
                elif dist < radius:
                    rch[i], active[i], done_steps[i] = True, False, t + 1
        d0s.append(d0), dends.append(dend), steps_used.append(done_steps), reached.append(rch), flipped.append(flp)
    d0, dend, st = np.concatenate(d0s), np.concatenate(dends), np.concatenate(steps_used)
    rch, flp = np.concatenate(reached), np.concatenate(flipped)
    secs = st * dt
    speed = (d0 - dend) / secs
    return {
        "episodes": int(episodes),
        "seed": int(seed),
        "goal_dist_range": [dmin, dmax],
        "radius": radius,
        "max_steps": max_steps,
        "reached_pct": 100.0 * rch.mean(),
        "flip_pct": 100.0 * flp.mean(),
        "timeout_pct": 100.0 * (~rch & ~flp).mean(),
        "speed_mean": float(speed.mean()),
        "reach_speed_mean": float((d0[rch] / secs[rch]).mean()) if rch.any() else 0.0,
        "reach_time_mean": float(secs[rch].mean()) if rch.any() else float("nan"),
        "per_episode": {
            "d0": d0.tolist(),
            "seconds": secs.tolist(),
            "reached": rch.tolist(),
            "flipped": flp.tolist(),
        },
    }


def summary(res: dict) -> str:
    """One line of the headline numbers of :func:`run_episodes`."""
    return (
        f"reached {res['reached_pct']:.1f}%  flipped {res['flip_pct']:.1f}%  timeout {res['timeout_pct']:.1f}%  "
        f"speed {res['speed_mean']:.3f} u/s  reach-speed {res['reach_speed_mean']:.3f} u/s  "
        f"reach-time {res['reach_time_mean']:.1f} s  ({res['episodes']} episodes, seed {res['seed']})"
    )


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=123)
    p.add_argument("--dmin", type=float, default=1.0)
    p.add_argument("--dmax", type=float, default=8.0)
    p.add_argument("--radius", type=float, default=GOAL_REACH_RADIUS)
    p.add_argument("--max-steps", type=int, default=1200)
    p.add_argument("--policy", default=None, help="expert.json or policy.pt of an artifact (default: shipped)")
    p.add_argument("--json-out", default=None, help="write the full result here")
    a = p.parse_args(argv)
    from ditree_gym.expert.policy import ExpertPolicy

    pol = ExpertPolicy.load(a.policy)
    t0 = time.time()
    res = run_episodes(lambda o: pol.predict(o)[0], a.episodes, a.seed, a.dmin, a.dmax, a.radius, a.max_steps)
    print(summary(res), f"[{time.time() - t0:.0f} s wall]")
    if a.json_out:
        with open(a.json_out, "w") as f:
            json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()

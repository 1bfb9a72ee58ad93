"""Train the goal-reaching Ant expert with stable-baselines3 PPO.

``python -m ditree_gym.expert.train --seed 0 --steps 3000000 --out runs/expert``

* ``--n-envs`` :class:`~ditree_gym.expert.goal_env.AntGoalEnv` copies in subprocesses, VecNormalize on
  observations (and rewards, for PPO's value targets; only the observation statistics are shipped).
* Every ``--eval-every`` steps a flip-aware evaluation (:func:`ditree_gym.expert.evaluate.run_episodes`,
  its own fixed seed, never the final evaluation's) scores the deterministic policy; the best
  score -- reached fraction minus three times the flip fraction, ties by speed -- is kept in
  ``OUT/best/`` both as an SB3 zip (+ VecNormalize pickle) and as the safe artifact format.
  Flips appear late in long PPO runs, so the best checkpoint, not the last, is the one to ship.
* Phase 2 fine-tunes a phase-1 run against flips: ``--init-from OUT1/best --flip-penalty 200
  --speed-cap 1.3 --lr 1e-4`` (see ``FINETUNE_*`` in :mod:`ditree_gym.expert.goal_env`); the policy
  and its VecNormalize statistics continue from the phase-1 checkpoint.
* ``CheckpointCallback`` writes ``OUT/checkpoints/`` as training goes; ``--ship DIR`` copies the
  best artifact there at the end.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import time

import numpy as np
import torch
from torch import nn

from ditree_gym.expert.evaluate import run_episodes, summary
from ditree_gym.expert.goal_env import ACT_DIM, FLIP_PENALTY, OBS_DIM, AntGoalEnv
from ditree_gym.expert.policy import save_artifact

#: PPO settings. 8 envs x 512 steps = 4096 transitions (~20 episodes' worth of 200-step goal
#: segments) per update; minibatch 256 x 10 epochs is the usual MuJoCo PPO budget; gamma 0.99 is a
#: 5 s horizon at 20 Hz, about one goal; target_kl guards against the late-training collapses
#: (and flips) seen in long Ant PPO runs.
PPO_KW = dict(
    n_steps=512,
    batch_size=256,
    n_epochs=10,
    learning_rate=3e-4,
    gamma=0.99,
    gae_lambda=0.95,
    clip_range=0.2,
    ent_coef=0.0,
    vf_coef=0.5,
    max_grad_norm=0.5,
    target_kl=0.05,
)
#: Two 256-unit ReLU layers each for actor and critic; initial std exp(-0.5) = 0.6 explores without
#: saturating most actions at the [-1, 1] bounds.
ARCH = dict(obs_dim=OBS_DIM, act_dim=ACT_DIM, pi=[256, 256], vf=[256, 256], activation="ReLU", log_std_init=-0.5)
#: VecNormalize observation clip (SB3 default).
CLIP_OBS = 10.0


def _policy_fn(model, vecnorm):
    def fn(obs):
        x = vecnorm.normalize_obs(obs.astype(np.float32))
        act, _ = model.predict(x, deterministic=True)
        return np.clip(act, -1.0, 1.0)

    return fn


def export_checkpoint(model_zip: str, vecnorm_pkl: str, out_dir: str, training: dict) -> None:
    """Write the safe artifact (``policy.pt`` + ``expert.json``) of an SB3 checkpoint into ``out_dir``.

    Args:
        model_zip, vecnorm_pkl: a CheckpointCallback pair written by this module's own training
            (SB3 zip and VecNormalize pickle: only load files you produced yourself).
        training: training record stored in the json.
    """
    import pickle

    from stable_baselines3 import PPO

    model = PPO.load(model_zip, device="cpu")
    with open(vecnorm_pkl, "rb") as f:
        vn = pickle.load(f)
    save_artifact(model.policy, vn.obs_rms, vn.clip_obs, vn.epsilon, ARCH, training, out_dir)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", type=int, default=3_000_000)
    p.add_argument("--out", default="runs/expert")
    p.add_argument("--n-envs", type=int, default=8)
    p.add_argument("--vec", choices=["subproc", "dummy"], default="subproc")
    p.add_argument("--eval-every", type=int, default=150_000)
    p.add_argument("--eval-episodes", type=int, default=30)
    p.add_argument("--checkpoint-every", type=int, default=300_000)
    p.add_argument("--max-minutes", type=float, default=45.0, help="stop training after this wall time")
    p.add_argument("--ship", default=None, help="copy the best artifact into this folder at the end")
    p.add_argument("--init-from", default=None, help="folder with model.zip + vecnormalize.pkl to fine-tune")
    p.add_argument("--flip-penalty", type=float, default=FLIP_PENALTY,
                   help="phase 1: FLIP_PENALTY (default); phase 2: FINETUNE_FLIP_PENALTY")
    p.add_argument("--speed-cap", type=float, default=None,
                   help="cap of the progress reward, units/s; phase 1: none; phase 2: FINETUNE_SPEED_CAP")
    p.add_argument("--lr", type=float, default=PPO_KW["learning_rate"])
    p.add_argument("--export", nargs=3, metavar=("MODEL_ZIP", "VECNORM_PKL", "RECORD_JSON"), default=None,
                   help="only export a checkpoint (with a training record json) to --ship, no training")
    a = p.parse_args(argv)
    if a.export:
        with open(a.export[2]) as f:
            record = json.load(f)
        export_checkpoint(a.export[0], a.export[1], a.ship, record)
        print(f"[train] exported {a.export[0]} to {a.ship}")
        return

    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

    # Two shared CPU cores: one torch thread leaves the other core to the simulator processes.
    torch.set_num_threads(1)
    os.makedirs(a.out, exist_ok=True)
    best_dir = os.path.join(a.out, "best")
    t_start = time.time()

    vec_cls = SubprocVecEnv if a.vec == "subproc" else DummyVecEnv
    env_kwargs = dict(flip_penalty=a.flip_penalty, speed_cap=a.speed_cap)
    venv = make_vec_env(AntGoalEnv, n_envs=a.n_envs, seed=a.seed, vec_env_cls=vec_cls, env_kwargs=env_kwargs)
    ppo_kw = dict(PPO_KW, learning_rate=a.lr)
    if a.init_from:
        venv = VecNormalize.load(os.path.join(a.init_from, "vecnormalize.pkl"), venv)
        venv.training = True
        model = PPO.load(os.path.join(a.init_from, "model.zip"), env=venv, device="cpu", seed=a.seed,
                         custom_objects={"learning_rate": a.lr, "lr_schedule": lambda _: a.lr})
        model.verbose = 1
    else:
        venv = VecNormalize(venv, norm_obs=True, norm_reward=True, clip_obs=CLIP_OBS, gamma=PPO_KW["gamma"])
        model = PPO(
            "MlpPolicy",
            venv,
            seed=a.seed,
            verbose=1,
            device="cpu",
            policy_kwargs=dict(
                net_arch=dict(pi=ARCH["pi"], vf=ARCH["vf"]),
                activation_fn=getattr(nn, ARCH["activation"]),
                log_std_init=ARCH["log_std_init"],
            ),
            **ppo_kw,
        )

    init_record = None
    if a.init_from:
        with open(os.path.join(a.init_from, "expert.json")) as f:
            init_record = json.load(f)["training"]
    history: list[dict] = []
    best = {"score": -np.inf}

    def training_record(steps_done: int) -> dict:
        return {
            "seed": a.seed,
            "algo": "PPO (stable-baselines3)",
            "ppo": ppo_kw,
            "env_kwargs": env_kwargs,
            "init_from": a.init_from,
            "init_training_record": init_record,
            "n_envs": a.n_envs,
            "steps_requested": a.steps,
            "steps_done": int(steps_done),
            "wall_seconds": round(time.time() - t_start, 1),
            "command": "python -m ditree_gym.expert.train " + " ".join(argv if argv is not None else os.sys.argv[1:]),
        }

    class FlipAwareEval(BaseCallback):
        """Evaluates every ``eval_every`` steps and keeps the best checkpoint by (reached - 3 flips, speed)."""

        def __init__(self):
            super().__init__()
            self.next_eval = a.eval_every

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next_eval:
                self.next_eval += a.eval_every
                self.evaluate()
            if time.time() - t_start > 60 * a.max_minutes:
                print(f"[train] wall-time limit {a.max_minutes} min reached at {self.num_timesteps} steps", flush=True)
                return False
            return True

        def evaluate(self) -> None:
            t0 = time.time()
            res = run_episodes(_policy_fn(self.model, venv), a.eval_episodes, seed=10_000 + a.seed, batch=a.eval_episodes)
            score = res["reached_pct"] - 3.0 * res["flip_pct"] + 1e-3 * res["reach_speed_mean"]
            rec = {"steps": int(self.num_timesteps), "wall_s": round(time.time() - t_start, 1), "score": score}
            rec.update({k: res[k] for k in ("reached_pct", "flip_pct", "speed_mean", "reach_speed_mean", "reach_time_mean")})
            history.append(rec)
            tag = ""
            if score > best["score"]:
                best.update(rec)
                tag = "  NEW BEST"
                os.makedirs(best_dir, exist_ok=True)
                self.model.save(os.path.join(best_dir, "model.zip"))
                venv.save(os.path.join(best_dir, "vecnormalize.pkl"))
                tr = training_record(self.num_timesteps)
                tr["selection_eval"] = rec
                save_artifact(self.model.policy, venv.obs_rms, venv.clip_obs, venv.epsilon, ARCH, tr, best_dir)
            fps = self.num_timesteps / (time.time() - t_start)
            print(f"[eval] step {self.num_timesteps:>9d}  {summary(res)}  score {score:.2f}  "
                  f"({time.time() - t0:.0f} s eval, {fps:.0f} steps/s overall){tag}", flush=True)
            with open(os.path.join(a.out, "eval_history.json"), "w") as f:
                json.dump({"history": history, "best": best}, f, indent=1)

    ckpt = CheckpointCallback(
        save_freq=max(1, a.checkpoint_every // a.n_envs),
        save_path=os.path.join(a.out, "checkpoints"),
        name_prefix="ppo_ant_goal",
        save_vecnormalize=True,
    )
    evalcb = FlipAwareEval()
    model.learn(total_timesteps=a.steps, callback=CallbackList([ckpt, evalcb]), progress_bar=False,
                reset_num_timesteps=True)
    evalcb.evaluate()  # the final policy competes too
    model.save(os.path.join(a.out, "final_model.zip"))
    venv.save(os.path.join(a.out, "final_vecnormalize.pkl"))
    wall = time.time() - t_start
    print(f"[train] done: {model.num_timesteps} steps in {wall / 60:.1f} min; best at step {best.get('steps')}: {best}", flush=True)

    # Record the whole run (wall time, steps done) in the best artifact's json.
    meta_path = os.path.join(best_dir, "expert.json")
    with open(meta_path) as f:
        meta = json.load(f)
    meta["training"].update({"total_steps_run": int(model.num_timesteps), "total_wall_seconds": round(wall, 1),
                             "eval_history": history})
    with open(meta_path, "w") as f:
        json.dump(meta, f, indent=1)
    if a.ship:
        os.makedirs(a.ship, exist_ok=True)
        for name in ("policy.pt", "expert.json"):
            shutil.copy(os.path.join(best_dir, name), os.path.join(a.ship, name))
        print(f"[train] shipped best artifact to {a.ship}", flush=True)
    venv.close()


if __name__ == "__main__":
    main()

"""Load and run the shipped goal-reaching Ant expert.

The artifact is two files in one folder (default ``ditree_gym/assets/expert/``):

* ``policy.pt``: the ``state_dict`` of a stable-baselines3 ``ActorCriticPolicy`` (tensors only, so
  ``torch.load(path, weights_only=True)`` reads it; no pickled objects);
* ``expert.json``: the network architecture, the VecNormalize observation statistics
  (mean / var / clip / epsilon), the observation layout and the training record.

``ExpertPolicy`` rebuilds the policy from the json, loads the weights strictly, and applies the
same observation normalisation as VecNormalize did during training.
"""

from __future__ import annotations

import json
import os
from typing import Any

import numpy as np
import torch
from torch import nn

from ditree_gym.expert.goal_env import ACT_DIM, OBS_DIM, OBS_LAYOUT, expert_observation
from ditree_gym.numerics import check_numerics

#: Folder of the shipped artifact.
ASSET_DIR: str = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "assets", "expert")
WEIGHTS_NAME: str = "policy.pt"
META_NAME: str = "expert.json"
FORMAT_VERSION: int = 1

_ACTIVATIONS = {"ReLU": nn.ReLU, "Tanh": nn.Tanh, "ELU": nn.ELU}


class ExpertLoadError(RuntimeError):
    """The expert artifact is missing, unreadable, or does not match its description."""


def _build_sb3_policy(arch: dict) -> Any:
    import gymnasium as gym
    from stable_baselines3.common.policies import ActorCriticPolicy

    obs_space = gym.spaces.Box(-np.inf, np.inf, (arch["obs_dim"],), np.float32)
    act_space = gym.spaces.Box(-1.0, 1.0, (arch["act_dim"],), np.float32)
    return ActorCriticPolicy(
        obs_space,
        act_space,
        lr_schedule=lambda _: 0.0,
        net_arch={"pi": list(arch["pi"]), "vf": list(arch["vf"])},
        activation_fn=_ACTIVATIONS[arch["activation"]],
        log_std_init=float(arch.get("log_std_init", 0.0)),
    )


def save_artifact(sb3_policy, obs_rms, clip_obs: float, epsilon: float, arch: dict, training: dict, out_dir: str) -> None:
    """Write ``policy.pt`` and ``expert.json`` into ``out_dir``.

    Args:
        sb3_policy: the trained SB3 ``ActorCriticPolicy``.
        obs_rms: VecNormalize's ``obs_rms`` (``mean`` and ``var``, (29,) each, observation units).
        clip_obs, epsilon: VecNormalize's ``clip_obs`` and ``epsilon``.
        arch: ``obs_dim``, ``act_dim``, ``pi``, ``vf``, ``activation``, ``log_std_init``.
        training: free-form training record (seed, steps, wall time, ...), stored as is.
    """
    os.makedirs(out_dir, exist_ok=True)
    sd = {k: v.detach().cpu().clone().contiguous() for k, v in sb3_policy.state_dict().items()}
    torch.save(sd, os.path.join(out_dir, WEIGHTS_NAME))
    meta = {
        "format_version": FORMAT_VERSION,
        "architecture": dict(arch, library="stable_baselines3.common.policies.ActorCriticPolicy"),
        "obs_normalization": {
            "mean": np.asarray(obs_rms.mean, dtype=np.float64).tolist(),
            "var": np.asarray(obs_rms.var, dtype=np.float64).tolist(),
            "clip": float(clip_obs),
            "epsilon": float(epsilon),
            "formula": "clip((obs - mean) / sqrt(var + epsilon), -clip, clip)",
        },
        "observation_layout": [{"name": n, "start": a, "stop": b} for n, a, b in OBS_LAYOUT],
        "observation_builder": "ditree_gym.expert.goal_env.expert_observation",
        "action": {"dim": ACT_DIM, "low": -1.0, "high": 1.0, "meaning": "data.ctrl of gymnasium ant.xml, frame skip 5"},
        "training": training,
    }
    with open(os.path.join(out_dir, META_NAME), "w") as f:
        json.dump(meta, f, indent=1)


def _resolve(path: str | None) -> tuple[str, str]:
    if path is None:
        path = ASSET_DIR
    if os.path.isdir(path):
        return os.path.join(path, META_NAME), os.path.join(path, WEIGHTS_NAME)
    folder = os.path.dirname(os.path.abspath(path))
    if path.endswith(".json"):
        return path, os.path.join(folder, WEIGHTS_NAME)
    return os.path.join(folder, META_NAME), path


class ExpertPolicy:
    """Deterministic (by default) goal-reaching Ant policy with built-in observation normalisation."""

    def __init__(self, sb3_policy, mean: np.ndarray, var: np.ndarray, clip: float, epsilon: float, meta: dict,
                 numerics: str = "torch"):
        check_numerics(numerics)
        self.policy = sb3_policy.eval()
        self.mean = np.asarray(mean, dtype=np.float64)
        self.std = np.sqrt(np.asarray(var, dtype=np.float64) + epsilon)
        self.clip = float(clip)
        self.meta = meta
        self.numerics = numerics
        self._portable = None

    @classmethod
    def load(cls, path: str | None = None, numerics: str = "torch") -> "ExpertPolicy":
        """Load an artifact.

        Args:
            path: the artifact folder, its ``expert.json`` or its ``policy.pt`` (the other file is
                taken from the same folder); None means the shipped ``ditree_gym/assets/expert``.
            numerics: ``"torch"`` (the SB3 policy itself, whose float32 kernels follow the CPU; what
                every committed H-Graph and shortcut result was tracked with) or ``"portable"``
                (its mean action in :mod:`ditree_gym.numerics`: the same bits on every machine).

        Raises:
            ExpertLoadError: a file is missing, unreadable, or the weights / statistics do not match
                the architecture in the json.
        """
        meta_path, weights_path = _resolve(path)
        for p in (meta_path, weights_path):
            if not os.path.isfile(p):
                raise ExpertLoadError(f"expert artifact file not found: {p}")
        try:
            with open(meta_path) as f:
                meta = json.load(f)
            arch = meta["architecture"]
            norm = meta["obs_normalization"]
            mean, var = np.asarray(norm["mean"], float), np.asarray(norm["var"], float)
            clip, eps = float(norm["clip"]), float(norm["epsilon"])
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise ExpertLoadError(f"corrupt expert description {meta_path}: {e!r}") from e
        if meta.get("format_version") != FORMAT_VERSION:
            raise ExpertLoadError(f"{meta_path}: format_version {meta.get('format_version')} != {FORMAT_VERSION}")
        if arch.get("obs_dim") != OBS_DIM or arch.get("act_dim") != ACT_DIM:
            raise ExpertLoadError(f"{meta_path}: expects obs {arch.get('obs_dim')} / act {arch.get('act_dim')}, "
                                  f"this code builds obs {OBS_DIM} / act {ACT_DIM}")
        if mean.shape != (OBS_DIM,) or var.shape != (OBS_DIM,) or not np.all(np.isfinite(mean)) or np.any(~(var >= 0)):
            raise ExpertLoadError(f"{meta_path}: bad observation statistics (shapes {mean.shape}, {var.shape})")
        if arch.get("activation") not in _ACTIVATIONS:
            raise ExpertLoadError(f"{meta_path}: unknown activation {arch.get('activation')!r}")
        try:
            sd = torch.load(weights_path, map_location="cpu", weights_only=True)
        except Exception as e:  # torch raises several types for truncated / non-torch files
            raise ExpertLoadError(f"corrupt expert weights {weights_path}: {e!r}") from e
        if not isinstance(sd, dict) or not all(isinstance(v, torch.Tensor) for v in sd.values()):
            raise ExpertLoadError(f"{weights_path}: not a state_dict of tensors")
        pol = _build_sb3_policy(arch)
        try:
            pol.load_state_dict(sd, strict=True)
        except RuntimeError as e:
            raise ExpertLoadError(f"{weights_path} does not match the architecture in {meta_path}: {e}") from e
        return cls(pol, mean, var, clip, eps, meta, numerics=numerics)

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """VecNormalize's transform of (..., 29) raw observations (:func:`expert_observation`)."""
        return np.clip((np.asarray(obs, dtype=np.float64) - self.mean) / self.std, -self.clip, self.clip)

    def predict(self, observation: np.ndarray, state=None, episode_start=None, deterministic: bool = True):
        """stable-baselines3-style ``predict``.

        Args:
            observation: (29,) or (N, 29) raw (unnormalised) observation from :func:`expert_observation`.
            state, episode_start: ignored (the policy has no memory); accepted for SB3 compatibility.
            deterministic: mean action if True, else a sample of the Gaussian policy.

        Returns:
            (actions, None): actions (8,) or (N, 8) float32 in [-1, 1] (clipped as SB3 does for a Box).
        """
        obs = np.asarray(observation, dtype=np.float32)
        single = obs.ndim == 1
        if obs.shape[-1] != OBS_DIM or obs.ndim > 2:
            raise ValueError(f"observation must be (29,) or (N, 29), got {obs.shape}")
        if self.numerics == "portable" and deterministic:
            act = self._portable_mean(self.normalize(np.atleast_2d(obs)))
        else:
            x = torch.as_tensor(self.normalize(np.atleast_2d(obs)), dtype=torch.float32)
            with torch.no_grad():
                act = self.policy._predict(x, deterministic=deterministic).cpu().numpy()
        act = np.clip(act, -1.0, 1.0).astype(np.float32)
        return (act[0] if single else act), None

    def act(self, qpos: np.ndarray, qvel: np.ndarray, goal_xy: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Action towards ``goal_xy``; shapes as in :func:`expert_observation` -> (8,) or (N, 8) in [-1, 1]."""
        obs = expert_observation(qpos, qvel, goal_xy, portable=self.numerics == "portable")
        return self.predict(obs, deterministic=deterministic)[0]

    def _portable_mean(self, x: np.ndarray) -> np.ndarray:
        """The policy's mean action for normalised observations (N, 29), in portable arithmetic:
        SB3's ``action_net(policy_net(x))`` with exact products and elementwise activations."""
        if self._portable is None:
            from ditree_gym import numerics as nx

            sd = {k: v.detach().double().numpy() for k, v in self.policy.state_dict().items()}
            n = len([k for k in sd if k.startswith("mlp_extractor.policy_net.") and k.endswith(".weight")])
            layers = [nx.ExactLinear(sd[f"mlp_extractor.policy_net.{2 * i}.weight"], sd[f"mlp_extractor.policy_net.{2 * i}.bias"])
                      for i in range(n)]
            act = {"ReLU": lambda v: np.maximum(v, 0.0), "Tanh": nx.tanh,
                   "ELU": lambda v: np.where(v > 0, v, nx.exp(np.minimum(v, 0.0)) - 1.0)}[self.meta["architecture"]["activation"]]
            self._portable = (layers, act, nx.ExactLinear(sd["action_net.weight"], sd["action_net.bias"]))
        layers, act, head = self._portable
        # SB3 feeds float32 observations: round as it does, then carry on in float64.
        h = np.asarray(x, dtype=np.float32).astype(np.float64)
        for layer in layers:
            h = act(layer(h))
        return head(h)

"""The RRT warm start: linear steering through a linear proxy of the Ant, both fitted by least squares.

The paper's warm start is ``u_t = g(x_t, x_target) + eta_t`` with ``eta_t ~ N(0, sigma_t^2 I)``,
``sigma_t = sigma_0 (1 - t / H)``, and a linear proxy ``x_{t+1} = A x_t + B u_t`` propagating the
state while the sequence is built. For a torque-driven Ant "a control pointing at the target"
only exists through a map from desired motion to torques, so both maps are *fitted* on the
demonstrations (``docs/design.md``):

- the proxy state ``x`` (20) is expressed in the heading frame of the state the sequence starts
  from: torso displacement (2, units), the 8 joint angles (rad), planar torso velocity (2, units/s),
  the 8 joint rates (rad/s). ``A``, ``B`` and an offset ``c`` are fitted on consecutive
  demonstration states, with the displacement integrating its own past (``p' = p + ...``) so the
  map is exact in that part;
- the steering map ``g`` is affine in the non-positional part of ``x`` and in the unit direction
  from ``p`` to the target: fitted by regressing each demonstrated action on the state and the
  direction to a hindsight target (as the flow model's training targets are drawn).

Both are crude on purpose: the warm start is the classical prior the flow model edits, and RS
says how much it does (``RS = 0`` executes it as it is).
"""

from __future__ import annotations

import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ditree_gym import numerics as nx
from ditree_gym._io import atomic_path
from ditree_gym.envs.validity import torso_yaw
from ditree_gym.sampler.params import CHUNK, HINDSIGHT_MAX, HINDSIGHT_MIN, STEERING_RIDGE, WARM_START_SIGMA0

PROXY_STATE = 20  # displacement 2, joints 8, planar velocity 2, joint rates 8
_REST = slice(2, PROXY_STATE)  # everything but the displacement


def proxy_state(qpos: np.ndarray, qvel: np.ndarray, origin_qpos: np.ndarray, portable: bool = False) -> np.ndarray:
    """Proxy states of ``qpos`` (N, 15), ``qvel`` (N, 14) in the heading frame of ``origin_qpos`` (N, 15) -> (N, 20).
    ``portable``: the heading's cosine and sine from the quaternion without trigonometry (:func:`numerics.heading`)."""
    if portable:
        cos, sin = (v[:, None] for v in nx.heading(origin_qpos[:, 3:7]))
    else:
        yaw = torso_yaw(origin_qpos[:, 3:7])
        cos, sin = np.cos(yaw)[:, None], np.sin(yaw)[:, None]

    def rot(v):
        return np.concatenate([cos * v[:, :1] + sin * v[:, 1:2], -sin * v[:, :1] + cos * v[:, 1:2]], axis=1)

    return np.concatenate([rot(qpos[:, :2] - origin_qpos[:, :2]), qpos[:, 7:15], rot(qvel[:, :2]), qvel[:, 6:14]], axis=1)


def _ridge(x: np.ndarray, y: np.ndarray, ridge: float) -> np.ndarray:
    """Least squares ``y ~ [x, 1] @ W`` with a small ridge on the non-bias weights -> W (F + 1, Y)."""
    xb = np.concatenate([x, np.ones((len(x), 1))], axis=1)
    gram = xb.T @ xb
    penalty = ridge * np.trace(gram) / len(gram) * np.eye(len(gram))
    penalty[-1, -1] = 0.0
    return np.linalg.solve(gram + penalty, xb.T @ y)


def _r2(pred: np.ndarray, y: np.ndarray) -> float:
    return float(1.0 - ((pred - y) ** 2).sum() / ((y - y.mean(0)) ** 2).sum())


@dataclass
class LinearSteering:
    """``A`` (20, 20), ``B`` (20, 8), ``c`` (20,): proxy ``x' = A x + B u + c``; ``W`` (21, 8):
    steering ``g(x, target) = [x_rest, direction, 1] @ W``; ``action_std`` (8,): scale of the noise
    eta per joint; ``fit_r2``: coefficients of determination on held-out data (dict)."""

    A: np.ndarray
    B: np.ndarray
    c: np.ndarray
    W: np.ndarray
    action_std: np.ndarray
    fit_r2: dict

    def steer(self, x: np.ndarray, target_rel: np.ndarray, portable: bool = False) -> np.ndarray:
        """Steering torques ``g`` (N, 8) for proxy states ``x`` (N, 20) and targets (N, 2) in the same frame.
        ``portable``: the product as :func:`numerics.exact_matmul` (same bits on every machine)."""
        d = target_rel - x[:, :2]
        n = np.sqrt(d[:, :1] * d[:, :1] + d[:, 1:2] * d[:, 1:2])
        direction = np.divide(d, n, out=np.zeros_like(d), where=n > 1e-9)
        features = np.concatenate([x[:, _REST], direction, np.ones((len(x), 1))], axis=1)
        return nx.exact_matmul(features, self._exact()["W"]) if portable else features @ self.W

    def _exact(self) -> dict:
        """The fitted matrices quantised for :func:`numerics.exact_matmul` (made once)."""
        q = self.__dict__.get("_quantized")
        if q is None:
            q = self.__dict__["_quantized"] = {"W": nx.QuantizedWeights(self.W),
                                               "AB": nx.QuantizedWeights(np.concatenate([self.A.T, self.B.T]))}
        return q

    def warm_start(self, qpos: np.ndarray, qvel: np.ndarray, target_xy: np.ndarray, rng: np.random.Generator,
                   horizon: int = CHUNK, sigma0: float = WARM_START_SIGMA0, portable: bool = False) -> np.ndarray:
        """Warm-start chunks (B, horizon, 8) in [-1, 1] from states ``qpos`` (B, 15), ``qvel`` (B, 14)
        toward ``target_xy`` (B, 2), maze units, world; the noise comes from ``rng``. ``portable``:
        headings without trigonometry and exact products (:mod:`ditree_gym.numerics`)."""
        qpos = np.asarray(qpos, dtype=np.float64)
        qvel = np.asarray(qvel, dtype=np.float64)
        x = proxy_state(qpos, qvel, qpos, portable=portable)
        if portable:
            cos, sin = nx.heading(qpos[:, 3:7])
        else:
            yaw = torso_yaw(qpos[:, 3:7])
            cos, sin = np.cos(yaw), np.sin(yaw)
        rel = np.asarray(target_xy, dtype=np.float64) - qpos[:, :2]
        target = np.stack([cos * rel[:, 0] + sin * rel[:, 1], -sin * rel[:, 0] + cos * rel[:, 1]], axis=1)
        out = np.empty((len(x), horizon, 8))
        noise = rng.standard_normal((len(x), horizon, 8))
        for t in range(horizon):
            sigma = sigma0 * (1.0 - t / horizon)
            u = np.clip(self.steer(x, target, portable=portable) + sigma * self.action_std * noise[:, t], -1.0, 1.0)
            out[:, t] = u
            if portable:
                x = nx.exact_matmul(np.concatenate([x, u], axis=1), self._exact()["AB"]) + self.c
            else:
                x = x @ self.A.T + u @ self.B.T + self.c
        return out

    # ----- files ---------------------------------------------------------------------------------
    def save(self, path) -> Path:
        path = Path(path)
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as f:
                np.savez(f, A=self.A, B=self.B, c=self.c, W=self.W, action_std=self.action_std,
                         r2_keys=np.array(list(self.fit_r2)), r2_values=np.array(list(self.fit_r2.values())))
        return path

    @classmethod
    def load(cls, path) -> "LinearSteering":
        """Read a file written by :meth:`save`; a ValueError naming ``path`` when it is missing or damaged."""
        try:
            with np.load(path, allow_pickle=False) as z:
                fields = {k: z[k] for k in ("A", "B", "c", "W", "action_std")}
                r2 = dict(zip(z["r2_keys"].tolist(), z["r2_values"].tolist()))
        # A truncated or overwritten zip fails in the zip reader (BadZipFile, EOFError, zlib.error),
        # a file that is not a zip at all as a refused pickle (ValueError), a bare .npy array as a
        # context manager it is not (TypeError).
        except (OSError, KeyError, ValueError, TypeError, EOFError, zipfile.BadZipFile, zlib.error) as err:
            raise ValueError(f"{path} is not a steering file ({type(err).__name__}: {err})") from None
        shapes = {"A": (PROXY_STATE, PROXY_STATE), "B": (PROXY_STATE, 8), "c": (PROXY_STATE,),
                  "W": (PROXY_STATE - 2 + 3, 8), "action_std": (8,)}
        for k, shape in shapes.items():
            if fields[k].shape != shape:
                raise ValueError(f"{path}: {k} has shape {fields[k].shape}, expected {shape}")
            if not (np.issubdtype(fields[k].dtype, np.number) and np.all(np.isfinite(fields[k]))):
                raise ValueError(f"{path}: {k} is not an array of finite numbers")
        return cls(fit_r2=r2, **fields)


def fit_steering(demos, samples: int = 300_000, seed: int = 0, ridge: float = STEERING_RIDGE) -> LinearSteering:
    """Fit the proxy and the steering map on ``demos`` (:class:`~ditree_gym.sampler.data.Demonstrations`);
    R^2 is measured on the held-out mazes of ``demos.split()``."""
    rng = np.random.default_rng(seed)
    train, held = demos.split()

    def pairs(starts, n):
        i = rng.choice(starts, min(n, len(starts)), replace=False)  # chunk starts: step i is valid and not an episode end
        x0 = proxy_state(demos.qpos[i], demos.qvel[i], demos.qpos[i])
        x1 = proxy_state(demos.qpos[i + 1], demos.qvel[i + 1], demos.qpos[i])
        k = rng.integers(HINDSIGHT_MIN, HINDSIGHT_MAX + 1, len(i))
        far = demos.qpos[np.minimum(i + k, demos.episode_end[i])]
        target = proxy_state(far, demos.qvel[i], demos.qpos[i])[:, :2]
        n_ = np.linalg.norm(target, axis=1, keepdims=True)
        direction = np.divide(target, n_, out=np.zeros_like(target), where=n_ > 1e-9)
        return x0, x1, demos.actions[i], direction

    x0, x1, u, d = pairs(train, samples)
    hx0, hx1, hu, hd = pairs(held, samples // 5)
    # Proxy: the rest of the state is affine in (rest, u); the displacement adds an affine step to itself.
    step = x1.copy()
    step[:, :2] -= x0[:, :2]  # the displacement's increment
    w = _ridge(np.concatenate([x0[:, _REST], u], 1), step, ridge)  # (18 + 8 + 1, 20)
    A = np.zeros((PROXY_STATE, PROXY_STATE))
    A[:, _REST] = w[:PROXY_STATE - 2].T
    A[:2, :2] += np.eye(2)
    B = w[PROXY_STATE - 2:-1].T
    c = w[-1]
    # Steering: demonstrated action from (rest of the state, direction to the hindsight target).
    g_in, hg_in = np.concatenate([x0[:, _REST], d], 1), np.concatenate([hx0[:, _REST], hd], 1)
    W = _ridge(g_in, u, ridge)
    hpred_next = hx0 @ A.T + hu @ B.T + c
    r2 = {"proxy_next_state": _r2(hpred_next, hx1), "proxy_rest_of_state": _r2(hpred_next[:, _REST], hx1[:, _REST]),
          "steering_action": _r2(np.concatenate([hg_in, np.ones((len(hg_in), 1))], 1) @ W, hu)}
    return LinearSteering(A, B, c, W, demos.actions[train].std(0), r2)


def main(argv=None) -> int:
    import argparse
    import json

    from ditree_gym.datasets.record import DEFAULT_DATASET_ID
    from ditree_gym.sampler.data import load_demonstrations

    parser = argparse.ArgumentParser(description="Fit the warm start's steering map and proxy model on the demonstrations.")
    parser.add_argument("--dataset-id", default=DEFAULT_DATASET_ID)
    parser.add_argument("--export", required=True, help="sampler artifact folder to write steering.npz into")
    parser.add_argument("--samples", type=int, default=300_000)
    parser.add_argument("--max-episodes", type=int, default=None)
    args = parser.parse_args(argv)
    demos = load_demonstrations(args.dataset_id, max_episodes=args.max_episodes)
    steering = fit_steering(demos, samples=args.samples)
    path = steering.save(Path(args.export) / "steering.npz")
    print(json.dumps({"path": str(path), "held_out_r2": steering.fit_r2}, indent=2))
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())

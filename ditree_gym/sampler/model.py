"""The flow-matching network and its normaliser: two separate modules, saved together.

:class:`FlowNet` gives the velocity field ``v(u_t, t | c, m)`` of conditional flow matching over
a whole action chunk ``u`` (CHUNK x 8, normalised), given the conditioning vector ``c`` (see
``features.py``), the local map ``m`` (20 x 20) and the flow time ``t`` in [0, 1] (0 = noise,
1 = data). The network predicts the clean chunk ``u_1`` and the velocity of the straight path
follows as ``(u_1 - u_t) / (1 - t)``: predicting the chunk, which depends mostly on the
condition, is far easier for an MLP than predicting ``u_1 - eps``, whose noise part it would
have to recover from ``u_t`` at a time-dependent scale (measured on a toy problem: loss stuck at
0.9 against near 0).

The network is a residual MLP over the flattened chunk, each block modulated (FiLM) by an
embedding of ``(c, m, t)``. On this 2-core CPU the shipped MLP (2.7M weights) trains at about
4,000 samples/s alone (2,600 over the real run, which shared the machine), against about 400 for
a 1-D temporal UNet of 2.4M (measured before the choice, ``docs/design.md``); and the planner only ever executes the
first two actions of a chunk, which an MLP sees directly.

:class:`Normalizer` holds per-dimension means and standard deviations of the conditioning
features and of the actions, measured on the training data. It is part of the checkpoint, so a
model can never be run with another model's statistics.
"""

from __future__ import annotations

import math

import torch
from torch import nn


class Normalizer(nn.Module):
    """Affine normalisation ``(x - mean) / std`` of conditioning features and of actions."""

    def __init__(self, cond_dim: int, action_dim: int):
        super().__init__()
        self.register_buffer("cond_mean", torch.zeros(cond_dim))
        self.register_buffer("cond_std", torch.ones(cond_dim))
        self.register_buffer("action_mean", torch.zeros(action_dim))
        self.register_buffer("action_std", torch.ones(action_dim))

    @torch.no_grad()
    def fit(self, cond: torch.Tensor, actions: torch.Tensor, min_std: float = 1e-2) -> "Normalizer":
        """Set the statistics from ``cond`` (N, C) and ``actions`` (N, ..., A). ``min_std`` keeps
        constant features (the newest state's own displacement, always 0) from dividing by zero."""
        a = actions.reshape(-1, actions.shape[-1]).double()
        c = cond.double()
        self.cond_mean.copy_(c.mean(0))
        self.cond_std.copy_(c.std(0).clamp_min(min_std))
        self.action_mean.copy_(a.mean(0))
        self.action_std.copy_(a.std(0).clamp_min(min_std))
        return self

    def cond(self, c: torch.Tensor) -> torch.Tensor:
        return (c - self.cond_mean) / self.cond_std

    def actions(self, u: torch.Tensor) -> torch.Tensor:
        return (u - self.action_mean) / self.action_std

    def unactions(self, z: torch.Tensor) -> torch.Tensor:
        return z * self.action_std + self.action_mean


def time_embedding(t: torch.Tensor, dim: int) -> torch.Tensor:
    """Sinusoidal features of flow times ``t`` (B,) in [0, 1] -> (B, dim)."""
    half = dim // 2
    freqs = torch.exp(torch.arange(half, dtype=t.dtype, device=t.device) * (-math.log(1000.0) / max(1, half - 1)))
    angles = 100.0 * t[:, None] * freqs[None]  # periods from ~0.06 to ~60 flow-time units
    return torch.cat([torch.sin(angles), torch.cos(angles)], dim=1)


class MapEncoder(nn.Module):
    """20 x 20 occupancy -> ``out`` features: two conv + pool stages (10 x 10, then 5 x 5) and a linear layer."""

    def __init__(self, size: int, out: int):
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv2d(1, 16, 3, padding=1), nn.SiLU(), nn.MaxPool2d(2),
            nn.Conv2d(16, 32, 3, padding=1), nn.SiLU(), nn.MaxPool2d(2),
            nn.Flatten(), nn.Linear(32 * (size // 4) ** 2, out), nn.SiLU(),
        )

    def forward(self, m: torch.Tensor) -> torch.Tensor:
        return self.net(m[:, None])


class _Block(nn.Module):
    def __init__(self, width: int, embed: int):
        super().__init__()
        self.norm = nn.LayerNorm(width, elementwise_affine=False)
        self.film = nn.Linear(embed, 2 * width)
        self.fc1 = nn.Linear(width, width)
        self.fc2 = nn.Linear(width, width)
        nn.init.zeros_(self.fc2.weight)  # each block starts as the identity
        nn.init.zeros_(self.fc2.bias)

    def forward(self, h: torch.Tensor, e: torch.Tensor) -> torch.Tensor:
        scale, shift = self.film(e).chunk(2, dim=1)
        y = self.norm(h) * (1 + scale) + shift
        return h + self.fc2(torch.nn.functional.silu(self.fc1(torch.nn.functional.silu(y))))


class FlowNet(nn.Module):
    """Velocity field over action chunks.

    ``forward(u (B, chunk, 8) normalised, t (B,), cond (B, C) normalised, maps (B, 20, 20)) -> (B, chunk, 8)``.
    """

    def __init__(self, cond_dim: int, chunk: int = 64, action_dim: int = 8, map_size: int = 20, width: int = 512,
                 blocks: int = 4, embed: int = 256, map_features: int = 128, time_features: int = 64):
        super().__init__()
        self.config = dict(cond_dim=cond_dim, chunk=chunk, action_dim=action_dim, map_size=map_size, width=width,
                           blocks=blocks, embed=embed, map_features=map_features, time_features=time_features)
        self.chunk, self.action_dim, self.time_features = chunk, action_dim, time_features
        self.map_encoder = MapEncoder(map_size, map_features)
        self.cond_encoder = nn.Sequential(nn.Linear(cond_dim, embed), nn.SiLU(), nn.Linear(embed, embed), nn.SiLU())
        self.embed = nn.Sequential(nn.Linear(embed + map_features + time_features, embed), nn.SiLU(),
                                   nn.Linear(embed, embed))
        self.inp = nn.Linear(chunk * action_dim, width)
        self.blocks = nn.ModuleList(_Block(width, embed) for _ in range(blocks))
        self.out_norm = nn.LayerNorm(width)
        self.out = nn.Linear(width, chunk * action_dim)

    def context(self, cond: torch.Tensor, maps: torch.Tensor) -> torch.Tensor:
        """The part of the embedding that does not depend on flow time: computed once per query."""
        return torch.cat([self.cond_encoder(cond), self.map_encoder(maps)], dim=1)

    def denoise(self, u: torch.Tensor, t: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        """The predicted clean chunk ``u_1`` (B, chunk, 8) from ``u_t`` at flow times ``t`` (B,)."""
        e = self.embed(torch.cat([context, time_embedding(t, self.time_features)], dim=1))
        h = self.inp(u.reshape(len(u), -1))
        for block in self.blocks:
            h = block(h, e)
        return self.out(self.out_norm(h)).reshape(len(u), self.chunk, self.action_dim)

    def velocity(self, u: torch.Tensor, t: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        """``du/dt`` of the straight path toward the predicted chunk (t < 1)."""
        return (self.denoise(u, t, context) - u) / (1 - t).clamp_min(1e-3)[:, None, None]

    def forward(self, u: torch.Tensor, t: torch.Tensor, cond: torch.Tensor, maps: torch.Tensor) -> torch.Tensor:
        """The predicted clean chunk (see :meth:`denoise`)."""
        return self.denoise(u, t, self.context(cond, maps))

"""The learned sampler as the planner's action proposer (``ditree_gym.planners.proposer.ActionProposer``)."""

from __future__ import annotations

import functools

import numpy as np

from ditree_gym import numerics as nx
from ditree_gym.sampler.sampler import FlowSampler, check_refinement


@functools.lru_cache(maxsize=4)
def shipped_sampler(folder: str | None = None) -> FlowSampler:
    """The sampler shipped in ``folder`` (default: the Ant's, ``assets/sampler``), loaded once per process."""
    return FlowSampler.load(folder)


class FlowProposer:
    """DiTree's edge proposer: flow-matching chunks, edited from the linear-steering warm start.

    ``rs``: refinement strength lambda in [0, 1]. At ``rs = 1`` every chunk is generated from noise
    (plain DiTree); below 1 each query first builds the warm start from the current state toward
    the target (``steering.py``) and the flow edits it (``sampler.py``); ``rs = 0`` executes the
    warm start itself. ``sampler``: a :class:`FlowSampler` (default: the Ant's shipped one; the
    car's is ``shipped_sampler(<assets>/car_sampler)``); ``steps``: Euler steps of a full generation
    (None: the sampler's own, 2 for the Ant, 1 for the car); the action horizon is the sampler's
    (2 for the Ant, 8 for the car); ``numerics``: ``"portable"``, ``"portable-f32"`` or ``"torch"``
    (default: the sampler's own, see :data:`~ditree_gym.sampler.sampler.NUMERICS`). Below 1 a sampler without a warm start raises ValueError, one
    whose ``steering.npz`` is damaged :class:`~ditree_gym.sampler.sampler.SamplerLoadError`.
    """

    name = "flow"

    def __init__(self, rs: float = 1.0, sampler: FlowSampler | None = None, steps: int | None = None,
                 numerics: str | None = None):
        self.rs = check_refinement(rs)
        sampler = sampler if sampler is not None else shipped_sampler()
        self.sampler = sampler if numerics is None else sampler.with_numerics(numerics)
        self.numerics = self.sampler.numerics
        # Features and warm start in portable arithmetic for either portable numerics of the network.
        self.portable = self.numerics != "torch"
        # Only RS < 1 reads steering.npz (lazily, here, so a damaged one raises SamplerLoadError
        # naming it before any planning); RS = 1 never touches it.
        self.conditioning = self.sampler.conditioning
        if self.rs < 1.0 and not self.conditioning.has_warm_start(self.sampler):
            raise ValueError(f"RS = {self.rs} needs the warm start's steering.npz, which this sampler artifact lacks")
        self.steps = int(self.sampler.euler_steps if steps is None else steps)
        self.action_horizon = self.sampler.action_horizon
        self.history = self.sampler.history
        if self.numerics == "portable":
            # The compiled kernel's code loads now (about 0.7 CPU-s, once per process), as the checkpoint
            # did: a plan's budget then counts planning, not the process's start-up.
            nx.prepare_kernel()
        self.chunk = self.sampler.chunk

    def propose(self, query, rng: np.random.Generator) -> np.ndarray:
        """(B, chunk, A) actions (the Ant's torques, the car's control rates) for a
        :class:`~ditree_gym.sampler.query.ProposalQuery`."""
        cond = self.conditioning.features(query, portable=self.portable)
        warm = None
        if self.rs < 1.0:
            warm = self.conditioning.warm_start(self.sampler, query, rng, self.chunk, portable=self.portable)
        return self.sampler.sample(cond, query.local_map, rng, warm_start=warm, rs=self.rs, steps=self.steps)

    def __repr__(self) -> str:
        return f"FlowProposer(rs={self.rs}, steps={self.steps}, numerics={self.numerics!r})"

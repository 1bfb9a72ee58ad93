"""The learned part of DiTree: a conditional flow-matching sampler of Ant action chunks.

- ``features``: what the model is conditioned on (heading-frame proprioception, target, local map);
- ``model``: the network (:class:`FlowNet`) and its :class:`Normalizer`;
- ``sampler``: the sampling loop (:class:`FlowSampler`), from noise or editing a warm start (RS);
- ``steering``: the warm start, linear steering through a least-squares proxy of the Ant;
- ``proposer``: :class:`FlowProposer`, the sampler as the RRT's action proposer;
- ``query``: :class:`ProposalQuery`, what the planner asks a proposer (numpy only);
- ``data``, ``train``, ``evaluate``: training examples from the Minari dataset, training, and the
  closed-loop evaluation.

Names are handed on when first used, so that ``ditree_gym.sampler.query`` (which the planners import)
loads no torch.
"""

__all__ = ["FlowProposer", "FlowSampler", "LinearSteering", "ProposalQuery", "SamplerLoadError", "check_refinement",
           "shipped_sampler"]


def __getattr__(name: str):
    if name in ("FlowProposer", "shipped_sampler"):
        from ditree_gym.sampler import proposer as module
    elif name in ("FlowSampler", "SamplerLoadError", "check_refinement"):
        from ditree_gym.sampler import sampler as module
    elif name == "LinearSteering":
        from ditree_gym.sampler import steering as module
    elif name == "ProposalQuery":
        from ditree_gym.sampler import query as module
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(module, name)

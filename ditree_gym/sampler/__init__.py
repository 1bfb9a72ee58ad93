"""The learned part of DiTree: a conditional flow-matching sampler of Ant action chunks.

- ``features``: what the model is conditioned on (heading-frame proprioception, target, local map);
- ``model``: the network (:class:`FlowNet`) and its :class:`Normalizer`;
- ``sampler``: the sampling loop (:class:`FlowSampler`), from noise or editing a warm start (RS);
- ``steering``: the warm start, linear steering through a least-squares proxy of the Ant;
- ``proposer``: :class:`FlowProposer`, the sampler as the RRT's action proposer;
- ``data``, ``train``, ``evaluate``: training examples from the Minari dataset, training, and the
  closed-loop evaluation.
"""

from ditree_gym.sampler.proposer import FlowProposer, shipped_sampler
from ditree_gym.sampler.sampler import FlowSampler, SamplerLoadError, check_refinement
from ditree_gym.sampler.steering import LinearSteering

__all__ = ["FlowProposer", "FlowSampler", "LinearSteering", "SamplerLoadError", "check_refinement", "shipped_sampler"]

"""Planners: what grows a tree and returns a result, and the files results live in.

* :mod:`~ditree_gym.planners.proposer`: the action-proposer protocol (:class:`ActionProposer`; its
  query, :class:`~ditree_gym.sampler.query.ProposalQuery`, lives with the sampler), the classical
  :class:`UniformControlProposer`, proposer factories;
* :mod:`~ditree_gym.planners.rrt`: :class:`KinodynamicRRT` (DiTree's planner) and :class:`Budget`;
* :mod:`~ditree_gym.planners.ompl`: :class:`~ditree_gym.planners.ompl.OMPLPlanner`, OMPL's control planners on the same problem;
* :mod:`~ditree_gym.planners.results`: :class:`PlanResult`, :class:`PoolResult` and their files;
* :mod:`~ditree_gym.planners.presets`: the TOML presets of the top-level ``planners/`` folder.

The agents that run these planners in the paper's configurations (``make_agent``) are one floor up,
in :mod:`ditree_gym.agents`.
"""

from ditree_gym.budget import Budget
from ditree_gym.planners.presets import PresetError, list_presets, load_preset
from ditree_gym.planners.proposer import (ActionProposer, ProposalQuery, ProposerUnavailable, UniformControlProposer,
                                          proposer_factory, register_proposer)
from ditree_gym.planners.results import PlanResult, PoolResult, ResultLoadError
from ditree_gym.planners.rrt import KinodynamicRRT, ReplayMismatch, plan_rrt

__all__ = [
    "ActionProposer", "Budget", "KinodynamicRRT", "PlanResult", "PoolResult", "PresetError", "ProposalQuery",
    "ProposerUnavailable", "ReplayMismatch", "ResultLoadError", "UniformControlProposer", "list_presets", "load_preset",
    "plan_rrt", "proposer_factory", "register_proposer",
]

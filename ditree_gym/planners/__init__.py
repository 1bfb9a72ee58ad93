"""Planners and their agents.

* :mod:`~ditree_gym.planners.proposer`: the action-proposer protocol (:class:`ProposalQuery`,
  :class:`ActionProposer`), the classical :class:`UniformControlProposer`, proposer factories;
* :mod:`~ditree_gym.planners.rrt`: :class:`KinodynamicRRT` (DiTree's planner) and :class:`Budget`;
* :mod:`~ditree_gym.planners.agents`: the paper's agents (:func:`make_agent`, :class:`Baseline`,
  :class:`SeedOnly`, :class:`DGBOnly`, :class:`Factorial`, :class:`RSSweep`, :class:`ClassicalRRT`;
  :func:`make_agent` also builds the H-Graph agents of the ``hgraph-*`` presets, see :mod:`ditree_gym.hybrid.agent`);
* :mod:`~ditree_gym.planners.results`: :class:`PlanResult`, :class:`PoolResult` and their files;
* :mod:`~ditree_gym.planners.presets`: the TOML presets of the top-level ``planners/`` folder.
"""

from ditree_gym.planners.agents import (
    AGENTS,
    Agent,
    Baseline,
    Candidate,
    ClassicalRRT,
    DGBOnly,
    Factorial,
    ResultClash,
    RSSweep,
    SeedOnly,
    agent_names,
    hgraph_names,
    make_agent,
    plan_candidate,
    resolve_problem,
)
from ditree_gym.planners.presets import PresetError, list_presets, load_preset
from ditree_gym.planners.proposer import (
    ActionProposer,
    ProposalQuery,
    ProposerUnavailable,
    UniformControlProposer,
    proposer_factory,
    register_proposer,
)
from ditree_gym.planners.results import PlanResult, PoolResult, ResultLoadError
from ditree_gym.planners.rrt import Budget, KinodynamicRRT, ReplayMismatch, plan_rrt

__all__ = [
    "ResultClash",
    "plan_candidate",
    "AGENTS", "ActionProposer", "Agent", "Baseline", "Budget", "Candidate", "ClassicalRRT", "DGBOnly", "Factorial",
    "KinodynamicRRT", "PlanResult", "PoolResult", "PresetError", "ProposalQuery", "ProposerUnavailable", "RSSweep",
    "ReplayMismatch", "ResultLoadError", "SeedOnly", "UniformControlProposer", "agent_names", "hgraph_names", "list_presets",
    "load_preset", "make_agent", "plan_rrt", "proposer_factory", "register_proposer", "resolve_problem",
]

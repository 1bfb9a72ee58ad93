"""Agents: the paper's planner configurations behind one interface, built by name from presets.

    from ditree_gym.agents import make_agent
    agent = make_agent("factorial", proposer="uniform")      # planners/factorial.toml
    pool = agent.plan("Shapes2", budget=120, out="runs/factorial")

* :mod:`~ditree_gym.agents.base`: :class:`Agent`, :class:`RunSpec` (one run: seed, DGB, RS), planning one run and resuming it;
* :mod:`~ditree_gym.agents.ditree`: :class:`Baseline`, :class:`Guided`, :class:`ClassicalRRT`, :class:`SeedOnly`,
  :class:`DGBOnly`, :class:`Factorial`, :class:`RSSweep`, :class:`GuidedSeeds`;
* :mod:`~ditree_gym.agents.ompl`: OMPL's control planners (:class:`OMPLRRT`, :class:`OMPLKPIECE`, :class:`OMPLEST`,
  :class:`OMPLSyclopRRT`, :class:`OMPLSyclopEST`);
* :mod:`~ditree_gym.agents.mpc`: :class:`PolicyMPCAgent`, the learned policy alone in closed loop (no tree);
* :mod:`~ditree_gym.agents.hgraph`: :class:`HGraphAgent`, a pool fused by H-Graph hybridization;
* :mod:`~ditree_gym.agents.registry`: :func:`make_agent`, :func:`agent_names`, :data:`AGENTS`.
"""

from ditree_gym.agents.base import (PAPER_DGBS, PAPER_RS, PAPER_SEEDS, Agent, ResultClash, RunConfig, RunSpec,
                                    plan_or_resume, plan_run, register_planner, resolve_problem, saved_result)
from ditree_gym.agents.ditree import Baseline, ClassicalRRT, DGBOnly, Factorial, Guided, GuidedSeeds, RSSweep, SeedOnly
from ditree_gym.agents.hgraph import HGraphAgent, make_hgraph_agent
from ditree_gym.agents.mpc import PolicyMPCAgent
from ditree_gym.agents.ompl import OMPLEST, OMPLKPIECE, OMPLRRT, OMPLPeer, OMPLSyclopEST, OMPLSyclopRRT
from ditree_gym.agents.registry import AGENTS, HGRAPH_PREFIX, agent_names, hgraph_names, make_agent

__all__ = [
    "AGENTS", "HGRAPH_PREFIX", "OMPLEST", "OMPLKPIECE", "OMPLRRT", "OMPLSyclopEST", "OMPLSyclopRRT", "PAPER_DGBS",
    "PAPER_RS", "PAPER_SEEDS", "Agent", "Baseline", "ClassicalRRT", "DGBOnly", "Factorial", "Guided", "GuidedSeeds",
    "HGraphAgent", "OMPLPeer", "PolicyMPCAgent", "RSSweep",
    "ResultClash", "RunConfig", "RunSpec", "SeedOnly", "agent_names", "hgraph_names", "make_agent", "make_hgraph_agent",
    "plan_or_resume", "plan_run", "register_planner", "resolve_problem", "saved_result",
]

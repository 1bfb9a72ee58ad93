"""The registry of agents: every name the command line, the presets and :func:`make_agent` know.

:data:`AGENTS` maps a registry name to its agent class (the DiTree agents of
:mod:`ditree_gym.agents.ditree`, the OMPL agents of :mod:`ditree_gym.agents.ompl`); presets
``planners/hgraph-<name>.toml`` are H-Graph agents (:mod:`ditree_gym.agents.hgraph`)::

    agent = make_agent("factorial", proposer="uniform")      # parameters from planners/factorial.toml
    agent = make_agent("hgraph-rs", proposer="uniform")      # the RS sweep, fused by H-Graph
    agent_names()                                            # every name make_agent accepts
"""

from __future__ import annotations

from ditree_gym.agents.base import Agent, RunConfig, RunSpec, agent_from_preset, saved_result
from ditree_gym.agents.ditree import DITREE_AGENTS
from ditree_gym.agents.hgraph import make_hgraph_agent
from ditree_gym.agents.mpc import MPC_AGENTS
from ditree_gym.agents.ompl import OMPL_AGENTS
from ditree_gym.budget import Budget
from ditree_gym.envs.scenarios import Scenario
from ditree_gym.planners.presets import list_presets
from ditree_gym.planners.results import describe_mismatch, identity_mismatch, identity_of
from ditree_gym.runner import Job

#: Agent classes by registry name (the name of their preset, ``planners/<name>.toml``).
AGENTS: dict[str, type[Agent]] = {**DITREE_AGENTS, **OMPL_AGENTS, **MPC_AGENTS}

#: Presets ``planners/hgraph-<name>.toml`` are H-Graph agents (:mod:`ditree_gym.agents.hgraph`).
HGRAPH_PREFIX = "hgraph-"


def hgraph_names(preset_folder=None) -> list[str]:
    """The H-Graph agents: every ``hgraph-*`` preset (a pool agent followed by H-Graph hybridization)."""
    return [n for n in list_presets(preset_folder) if n.startswith(HGRAPH_PREFIX)]


def agent_names(preset_folder=None) -> list[str]:
    """Every name :func:`make_agent` accepts: the agent classes of :data:`AGENTS`, then the H-Graph presets."""
    return list(AGENTS) + [n for n in hgraph_names(preset_folder) if n not in AGENTS]


def make_agent(name: str, *, preset_folder=None, **overrides) -> Agent:
    """The agent ``name`` with the parameters of its preset ``planners/<name>.toml``, then ``overrides``.

    Overrides are constructor arguments (``proposer``, ``seed``, ``budget``, ``iterations``, ...).
    ``hgraph-*`` names (``hgraph-factorial``, ``hgraph-rs``) build an
    :class:`~ditree_gym.agents.hgraph.HGraphAgent` with
    :func:`~ditree_gym.agents.hgraph.make_hgraph_agent`: overrides then go to its pool agent, except
    ``hgraph`` (a dict of :class:`~ditree_gym.hybrid.HybridConfig` fields) and ``tracker``.
    """
    if not isinstance(name, str):
        raise TypeError(f"agent name must be a string, one of {', '.join(agent_names(preset_folder))}; got {name!r}")
    if name in AGENTS:
        return agent_from_preset(AGENTS[name], name, preset_folder, **overrides)
    if name.startswith(HGRAPH_PREFIX) and name in hgraph_names(preset_folder):
        return make_hgraph_agent(name, preset_folder=preset_folder, **overrides)
    raise KeyError(f"unknown agent {name!r}; known: {', '.join(agent_names(preset_folder))}")


#: The runner's name (``module:function``) of :func:`plan_job`, the job function of every plan job.
PLAN_JOB = "ditree_gym.agents.registry:plan_job"


def plan_job(*, config: RunConfig, budget: dict, identity: dict | None = None, compact: bool = True):
    """A runner job function (:data:`PLAN_JOB`): plan the run ``config`` (a
    :class:`~ditree_gym.agents.base.RunConfig`, the value the driver built) under ``budget``
    (:meth:`~ditree_gym.budget.Budget.as_dict`, the one budget the command line made, clock
    included) and return it as a :class:`~ditree_gym.runner.Product`
    (:meth:`~ditree_gym.planners.results.PlanResult.product`), writing nothing: the driver writes it
    where the job's key says. ``identity``: the run's identity as the driver stated it; the planner
    built here must state the same one before any work (a setting lost on the way is an error,
    never a run of something else).
    """
    budget = Budget.of(budget)
    planner = config.build()
    if identity is not None:
        differ = identity_mismatch(planner.params(budget), identity)
        if differ:
            raise RuntimeError(f"the worker's planner of {config.scenario.name}/{config.run.label} is not the run the "
                               f"driver asked for ({describe_mismatch(differ)})")
    return planner.plan(budget).product(compact=compact)


def plan_job_of(agent: Agent, scenario: Scenario, cand: RunSpec, budget: Budget, key: str, *,
                compact: bool = True) -> Job:
    """The runner job planning ``agent``'s run ``cand`` on ``scenario`` under ``budget`` into ``<out>/<key>``.

    It carries the run's :class:`~ditree_gym.agents.base.RunConfig`; its identity is the run's
    :data:`~ditree_gym.planners.results.IDENTITY_KEYS` (problem, proposer and checkpoint, seed, DGB,
    RS, budget with its clock, ...) under ``params``, as its sidecar records them, stated here
    before any work; reuse it with :func:`reuse_plan`.
    """
    config = agent.run_config(scenario, cand)
    identity = identity_of(config.build().params(budget))
    return Job(key, PLAN_JOB, {"config": config, "budget": budget.as_dict(), "identity": identity, "compact": compact},
               {"params": identity})


def reuse_plan(stem, job: Job) -> dict | None:
    """The runner's ``reuse=`` for plan jobs: the saved run's summary when it is the job's run, else None.

    The resume rule of agents (:func:`~ditree_gym.agents.base.saved_result`), without a replay (what
    to plan, not the numbers: a sealed sidecar is trusted for that, and the tables replay what they
    show): a damaged result is named and planned again, another run's refused (:class:`ResultClash`).
    """
    done = saved_result(stem, job.identity["params"], replay=False)
    return None if done is None else done.summary()

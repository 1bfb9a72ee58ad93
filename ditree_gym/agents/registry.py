"""The registry of agents: every name the command line, the presets and :func:`make_agent` know.

:data:`AGENTS` maps a registry name to its agent class (the DiTree agents of
:mod:`ditree_gym.agents.ditree`, the OMPL agents of :mod:`ditree_gym.agents.ompl`); presets
``planners/hgraph-<name>.toml`` are H-Graph agents (:mod:`ditree_gym.agents.hgraph`)::

    agent = make_agent("factorial", proposer="uniform")      # parameters from planners/factorial.toml
    agent = make_agent("hgraph-rs", proposer="uniform")      # the RS sweep, fused by H-Graph
    agent_names()                                            # every name make_agent accepts
"""

from __future__ import annotations

from ditree_gym.agents.base import Agent, RunSpec, agent_from_preset, saved_result
from ditree_gym.agents.ditree import DITREE_AGENTS
from ditree_gym.agents.hgraph import make_hgraph_agent
from ditree_gym.agents.mpc import MPC_AGENTS
from ditree_gym.agents.ompl import OMPL_AGENTS
from ditree_gym.envs.scenarios import Scenario, get_scenario
from ditree_gym.planners.params import DEFAULT_PLANNER_REVISION, EDGE_STEPS
from ditree_gym.planners.presets import list_presets
from ditree_gym.planners.results import identity_of
from ditree_gym.planners.rrt import Budget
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


def plan_job(*, scenario: str, seed: int, dgb: float, rs: float | None, budget: dict, agent: str, proposer: str,
             edge_steps: int = EDGE_STEPS, batch: int | None = None, revision: int = DEFAULT_PLANNER_REVISION,
             physics_threads: int = 1, compact: bool = True):
    """A runner job function (:data:`PLAN_JOB`, kwargs from :meth:`Agent.job_kwargs`): plan one run and
    return it as a :class:`~ditree_gym.runner.Product` (:meth:`~ditree_gym.planners.results.PlanResult.product`),
    writing nothing: the driver writes it where the job's key says.

    ``budget``: :meth:`~ditree_gym.planners.rrt.Budget.as_dict`, the one budget the command line made,
    clock included. ``agent``: a registry name (its class builds the planner: an OMPL peer its OMPL
    planner; another name plans a :class:`~ditree_gym.planners.rrt.KinodynamicRRT` recording it).
    """
    cls = AGENTS.get(agent, Agent)
    planner = cls.job_planner(get_scenario(scenario), RunSpec(seed, dgb, rs), agent=agent, proposer=proposer,
                              edge_steps=edge_steps, batch=batch, revision=revision, physics_threads=physics_threads)
    return planner.plan(Budget(**budget)).product(compact=compact)


def plan_job_of(agent: Agent, scenario: Scenario, cand: RunSpec, budget: Budget, key: str, *,
                compact: bool = True) -> Job:
    """The runner job planning ``agent``'s run ``cand`` on ``scenario`` under ``budget`` into ``<out>/<key>``.

    Its identity is the run's :data:`~ditree_gym.planners.results.IDENTITY_KEYS` (problem, proposer
    and checkpoint, seed, DGB, RS, budget with its clock, ...) under ``params``, as its sidecar
    records them; reuse it with :func:`reuse_plan`.
    """
    return Job(key, PLAN_JOB, agent.job_kwargs(scenario.name, cand, budget, compact=compact),
               {"params": identity_of(agent.run_params(scenario, cand, budget))})


def reuse_plan(stem, job: Job) -> dict | None:
    """The runner's ``reuse=`` for plan jobs: the saved run's summary when it is the job's run, else None.

    The resume rule of agents (:func:`~ditree_gym.agents.base.saved_result`), without a replay and
    without verifying older sidecars' numbers (what to plan, not the numbers: the tables verify
    those): a damaged result is named and planned again, another run's refused (:class:`ResultClash`).
    """
    done = saved_result(stem, job.identity["params"], replay=False, verify=False)
    return None if done is None else done.summary()

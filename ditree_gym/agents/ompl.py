"""OMPL's control planners as agents: ``ompl-rrt``, ``ompl-kpiece``, ``ompl-est``, ``ompl-syclop-rrt`` and ``ompl-syclop-est``.

Each agent makes one run of an ``ompl.control`` planner through
:class:`~ditree_gym.planners.ompl.OMPLPlanner`; how the Ant's problem is posed to OMPL (state
space, controls, propagation, goal, replay check, budgets and seeds, why SST and PDST are not
reachable, and what of Syclop ompl 2.0.1 can run) is written in :mod:`ditree_gym.planners.ompl`. ``ompl`` itself is imported only when one
of them plans::

    agent = make_agent("ompl-kpiece")                 # planners/ompl-kpiece.toml
    result = agent.plan("Narrow", budget=120, out="runs/ompl")
    result.success, result.status, result.length
"""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

from ditree_gym.agents.base import Agent, RunSpec, plan_or_resume
from ditree_gym.envs.scenarios import Scenario
from ditree_gym.planners.ompl import (DECOMPOSITIONS, MAX_DURATION_STEPS, OMPL_GOAL_BIAS, OMPLPlanner, check_goal_bias,
                                      check_ompl_seed, planner_class_name)
from ditree_gym.planners.proposer import UNIFORM
from ditree_gym.planners.results import PlanResult
from ditree_gym.planners.rrt import Budget


class OMPLPeer(Agent):
    """Base of the OMPL agents: one run of an ``ompl.control`` planner (``planner``), a :class:`PlanResult`.

    Arguments: ``seed`` (1 to 2**32 - 1), ``dgb`` (the goal bias; RRT only, see :func:`check_goal_bias`),
    ``budget`` (seconds) and/or ``iterations`` (planner iterations), ``progress``. ``proposer`` may
    only be ``"uniform"`` (or None): OMPL samples its controls itself, uniformly in [-1, 1]^8.
    """

    planner: ClassVar[str]
    default_proposer = UNIFORM

    def __init__(self, seed: int = 42, dgb: float = OMPL_GOAL_BIAS, *, proposer=None, budget: float | None = None,
                 iterations: int | None = None, progress: bool | None = None):
        if proposer not in (None, UNIFORM):
            raise ValueError(f"agent {self.name!r}: OMPL samples its own controls (uniform in [-1, 1]^8); proposer "
                             f"must be {UNIFORM!r} or left out, got {proposer!r}")
        self.ompl_planner = planner_class_name(self.planner)
        self.seed, self.dgb = check_ompl_seed(seed), check_goal_bias(self.ompl_planner, dgb)
        super().__init__(proposer=UNIFORM, budget=budget, iterations=iterations, edge_steps=MAX_DURATION_STEPS, batch=1,
                         progress=progress)
        self.proposer_name = f"ompl-{self.ompl_planner}"

    def candidates(self) -> list[RunSpec]:
        return [RunSpec(self.seed, self.dgb, None)]

    def reference(self) -> str | None:
        return self.candidates()[0].label

    def make_planner(self, scenario: Scenario, cand: RunSpec) -> OMPLPlanner:
        return self.job_planner(scenario, cand, agent=self.name, proposer=self.proposer_name)

    @classmethod
    def job_planner(cls, scenario: Scenario, cand: RunSpec, *, agent: str, proposer: str, edge_steps: int = 0,
                    batch: int = 1, revision: int = 1, physics_threads: int = 1) -> OMPLPlanner:
        """The OMPL planner of run ``cand`` (``proposer``, ``edge_steps``, ``batch``, ``revision`` and
        ``physics_threads`` are the DiTree planner's: unused, OMPL has its own)."""
        del proposer, edge_steps, batch, revision, physics_threads
        return OMPLPlanner(scenario, planner_class_name(cls.planner), seed=check_ompl_seed(cand.seed),
                           goal_bias=check_goal_bias(planner_class_name(cls.planner), cand.dgb),
                           record={"agent": agent})

    def run_params(self, scenario: Scenario, cand: RunSpec, budget: Budget) -> dict:
        return self.make_planner(scenario, cand).params(budget)

    def _plan_run(self, scenario: Scenario, cand: RunSpec, budget: Budget, folder: Path | None) -> PlanResult:
        stem = None if folder is None else folder / cand.label
        return plan_or_resume(self.make_planner(scenario, cand), budget, stem, scenario)


class OMPLRRT(OMPLPeer):
    """OMPL's control RRT (``ompl.control.RRT``): one random control from the state nearest (in xy) to a random sample."""

    name = "ompl-rrt"
    planner = "rrt"


class OMPLKPIECE(OMPLPeer):
    """OMPL's KPIECE1 (``ompl.control.KPIECE1``): grows from the exterior cells of a coverage grid over the xy projection."""

    name = "ompl-kpiece"
    planner = "kpiece"


class OMPLEST(OMPLPeer):
    """OMPL's control EST (``ompl.control.EST``): expands states from sparsely covered cells of the xy projection grid."""

    name = "ompl-est"
    planner = "est"


class OMPLSyclopPeer(OMPLPeer):
    """Base of the Syclop agents: ``decomposition`` (``"auto"``, ``"cells"`` or ``"single"``, see
    :func:`~ditree_gym.planners.ompl.resolve_decomposition`; ompl 2.0.1 runs ``"single"`` only) besides
    :class:`OMPLPeer`'s arguments. ``dgb`` is recorded as OMPL's 0.05 and used by no Syclop planner."""

    def __init__(self, seed: int = 42, dgb: float = OMPL_GOAL_BIAS, *, decomposition: str = "auto", proposer=None,
                 budget: float | None = None, iterations: int | None = None, progress: bool | None = None):
        if decomposition not in DECOMPOSITIONS:
            raise ValueError(f"agent {self.name!r}: decomposition must be one of {', '.join(DECOMPOSITIONS)}, "
                             f"got {decomposition!r}")
        self.decomposition = decomposition
        super().__init__(seed, dgb, proposer=proposer, budget=budget, iterations=iterations, progress=progress)

    def make_planner(self, scenario: Scenario, cand: RunSpec) -> OMPLPlanner:
        planner = super().make_planner(scenario, cand)
        planner.decomposition = self.decomposition
        return planner


class OMPLSyclopRRT(OMPLSyclopPeer):
    """OMPL's SyclopRRT (``ompl.control.SyclopRRT``): RRT extensions toward targets in the regions of a lead
    through the workspace decomposition."""

    name = "ompl-syclop-rrt"
    planner = "syclop-rrt"


class OMPLSyclopEST(OMPLSyclopPeer):
    """OMPL's SyclopEST (``ompl.control.SyclopEST``): EST extensions of tree states in the regions of a lead."""

    name = "ompl-syclop-est"
    planner = "syclop-est"


#: The OMPL agents, by registry name (:data:`ditree_gym.agents.registry.AGENTS` takes them in).
OMPL_AGENTS: dict[str, type[Agent]] = {cls.name: cls for cls in (OMPLRRT, OMPLKPIECE, OMPLEST, OMPLSyclopRRT,
                                                                  OMPLSyclopEST)}

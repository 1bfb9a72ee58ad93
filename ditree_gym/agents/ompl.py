"""OMPL's control planners as agents: ``ompl-rrt``, ``ompl-kpiece``, ``ompl-est``, ``ompl-syclop-rrt`` and ``ompl-syclop-est``.

Each agent makes one run of an ``ompl.control`` planner through
:class:`~ditree_gym.planners.ompl.OMPLPlanner`; how the Ant's problem is posed to OMPL (state
space, controls, propagation, goal, replay check, budgets and seeds, why SST and PDST are not
reachable, and what of Syclop ompl 2.0.1 and 1.7.0 can run) is written in :mod:`ditree_gym.planners.ompl`.
``ompl`` itself is imported only when one of them plans::

    agent = make_agent("ompl-kpiece")                 # planners/ompl-kpiece.toml
    result = agent.plan("Narrow", budget=120, out="runs/ompl")
    result.success, result.status, result.length
"""

from __future__ import annotations

from typing import ClassVar

from ditree_gym.agents.base import Agent, RunConfig, RunSpec, register_planner
from ditree_gym.planners.ompl import (DECOMPOSITIONS, MAX_DURATION_STEPS, OMPL_GOAL_BIAS, OMPLPlanner, check_goal_bias,
                                      check_ompl_seed, planner_class_name)
from ditree_gym.planners.proposer import UNIFORM


class OMPLPeer(Agent):
    """Base of the OMPL agents: one run of an ``ompl.control`` planner (``planner``), a :class:`PlanResult`.

    Arguments: ``seed`` (1 to 2**32 - 1), ``dgb`` (the goal bias; RRT only, see :func:`check_goal_bias`),
    ``budget`` (seconds) and/or ``iterations`` (planner iterations), ``progress``. ``proposer`` may
    only be ``"uniform"`` (or None): OMPL samples its controls itself, uniformly in [-1, 1]^8.
    """

    planner: ClassVar[str]
    default_proposer = UNIFORM

    def __init__(self, seed: int = 42, dgb: float = OMPL_GOAL_BIAS, *, proposer=None, budget: float | None = None,
                 iterations: int | None = None, robot=None, progress: bool | None = None):
        if proposer not in (None, UNIFORM):
            raise ValueError(f"agent {self.name!r}: OMPL samples its own controls (uniform in [-1, 1]^8); proposer "
                             f"must be {UNIFORM!r} or left out, got {proposer!r}")
        self.ompl_planner = planner_class_name(self.planner)
        self.seed, self.dgb = check_ompl_seed(seed), check_goal_bias(self.ompl_planner, dgb)
        super().__init__(proposer=UNIFORM, budget=budget, iterations=iterations, edge_steps=MAX_DURATION_STEPS, batch=1,
                         robot=robot, progress=progress)
        self.proposer_name = f"ompl-{self.ompl_planner}"

    def candidates(self) -> list[RunSpec]:
        return [RunSpec(self.seed, self.dgb, None)]

    def reference(self) -> str | None:
        return self.candidates()[0].label

    planner_kind = "ompl"

    def settings(self) -> dict:
        return {"ompl_planner": self.ompl_planner}


def build_ompl(config: RunConfig) -> OMPLPlanner:
    """The :class:`OMPLPlanner` of ``config`` (registered as planner kind ``"ompl"``): its OMPL planner
    and, for Syclop, its ``decomposition`` come from the config's settings."""
    kind = config.setting("ompl_planner")
    extra = {} if config.setting("decomposition") is None else {"decomposition": config.setting("decomposition")}
    return OMPLPlanner(config.robot_of(), kind, seed=check_ompl_seed(config.run.seed),
                       goal_bias=check_goal_bias(kind, config.run.dgb), record={"agent": config.agent}, **extra)


register_planner("ompl", build_ompl)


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
    :func:`~ditree_gym.planners.ompl.resolve_decomposition`; ompl 2.0.1 runs ``"single"`` only, 1.7.0 both) besides
    :class:`OMPLPeer`'s arguments. ``dgb`` is recorded as OMPL's 0.05 and used by no Syclop planner."""

    def __init__(self, seed: int = 42, dgb: float = OMPL_GOAL_BIAS, *, decomposition: str = "auto", proposer=None,
                 budget: float | None = None, iterations: int | None = None, robot=None, progress: bool | None = None):
        if decomposition not in DECOMPOSITIONS:
            raise ValueError(f"agent {self.name!r}: decomposition must be one of {', '.join(DECOMPOSITIONS)}, "
                             f"got {decomposition!r}")
        self.decomposition = decomposition
        super().__init__(seed, dgb, proposer=proposer, budget=budget, iterations=iterations, robot=robot,
                         progress=progress)

    def settings(self) -> dict:
        return dict(super().settings(), decomposition=self.decomposition)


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

"""The paper's configurations of DiTree, and the classical RRT peer, as agents (:class:`~ditree_gym.agents.base.Agent`).

Single runs: :class:`Baseline` (seed 42, DGB 0.85, RS 1), :class:`Guided` (the baseline with
workspace guidance, beyond the paper) and :class:`ClassicalRRT` (uniform controls, no RS), each a
:class:`~ditree_gym.planners.results.PlanResult`. Pools, each a
:class:`~ditree_gym.planners.results.PoolResult` of every run: :class:`SeedOnly`, :class:`DGBOnly`,
:class:`Factorial` and :class:`RSSweep`, and :class:`GuidedSeeds` (the guided planner's five seeds). :data:`DITREE_AGENTS` holds them by registry name (the
registry, :mod:`ditree_gym.agents.registry`, takes them in); :data:`POOL_AGENTS` the pools, which
H-Graph agents fuse.
"""

from __future__ import annotations

from collections.abc import Iterable

from ditree_gym.agents.base import PAPER_DGBS, PAPER_RS, PAPER_SEEDS, Agent, RunSpec
from ditree_gym.checks import check_unit_interval
from ditree_gym.planners.proposer import UNIFORM


def _as_tuple(label: str, values) -> tuple:
    if isinstance(values, (str, bytes)) or not isinstance(values, Iterable):
        raise ValueError(f"{label} must be a list of values, got {values!r}")
    values = tuple(values)
    if not values:
        raise ValueError(f"{label} must not be empty")
    return values


class Baseline(Agent):
    """One DiTree run at the paper's default: seed 42, DGB 0.85, RS 1 (generation from noise, no warm start)."""

    name = "baseline"

    def __init__(self, seed: int = 42, dgb: float = 0.85, rs: float = 1.0, **kwargs):
        self.seed, self.dgb, self.rs = seed, dgb, rs
        super().__init__(**kwargs)

    def candidates(self) -> list[RunSpec]:
        return [RunSpec(self.seed, self.dgb, self.rs)]

    def reference(self) -> str | None:
        return self.candidates()[0].label


def _guided_revision(name: str, revision) -> int:
    """Guidance grows one edge at a time: planner revision 2, the only one a guided agent takes."""
    if revision != 2:
        raise ValueError(f"the {name} agent grows one edge at a time: planner revision 2, got {revision!r}")
    return revision


class Guided(Baseline):
    """One guided DiTree run (beyond the paper): the same sampler and RRT, revision 2, with targets
    along a workspace lead and the greedy node of least cost-to-go (``KinodynamicRRT(guided=True)``,
    :mod:`~ditree_gym.planners.guidance`); seed 42, DGB 0.85, RS 1 as the baseline. Its sampler
    integrates the flow in ``GUIDED_EULER_STEPS`` (1) Euler steps, the sampler's own being 2
    (``planners/params.py`` says why), which its runs' proposer identity records."""

    name = "guided"
    guided = True

    def __init__(self, seed: int = 42, dgb: float = 0.85, rs: float = 1.0, *, revision: int = 2, **kwargs):
        super().__init__(seed, dgb, rs, revision=_guided_revision(self.name, revision), **kwargs)


class ClassicalRRT(Agent):
    """The classical peer: kinodynamic RRT with uniformly sampled piecewise-constant controls (no RS)."""

    name = "rrt"
    default_proposer = UNIFORM

    def __init__(self, seed: int = 42, dgb: float = 0.05, **kwargs):
        self.seed, self.dgb = seed, dgb
        super().__init__(**kwargs)

    def candidates(self) -> list[RunSpec]:
        return [RunSpec(self.seed, self.dgb, None)]

    def reference(self) -> str | None:
        return self.candidates()[0].label


class SeedOnly(Agent):
    """Pool: the paper's five seeds at DGB 0.85 (RS 1)."""

    name = "seed-only"
    pool = True

    def __init__(self, seeds=PAPER_SEEDS, dgb: float = 0.85, rs: float = 1.0, **kwargs):
        self.seeds, self.dgb, self.rs = _as_tuple("seeds", seeds), dgb, rs
        super().__init__(**kwargs)

    def candidates(self) -> list[RunSpec]:
        return [RunSpec(s, self.dgb, self.rs) for s in self.seeds]


class GuidedSeeds(SeedOnly):
    """Pool (beyond the paper): the guided agent's planner at the paper's five seeds, DGB 0.85, RS 1
    (revision 2); ``hgraph-guided`` fuses it, to ask whether guided candidates still leave H-Graph
    anything to gain."""

    name = "guided-seeds"
    guided = True

    def __init__(self, seeds=PAPER_SEEDS, dgb: float = 0.85, rs: float = 1.0, *, revision: int = 2, **kwargs):
        super().__init__(seeds, dgb, rs, revision=_guided_revision(self.name, revision), **kwargs)


class DGBOnly(Agent):
    """Pool: the paper's three DGB values at seed 42 (RS 1)."""

    name = "dgb-only"
    pool = True

    def __init__(self, seed: int = 42, dgbs=PAPER_DGBS, rs: float = 1.0, **kwargs):
        self.seed, self.dgbs, self.rs = seed, _as_tuple("dgbs", dgbs), rs
        super().__init__(**kwargs)

    def candidates(self) -> list[RunSpec]:
        return [RunSpec(self.seed, d, self.rs) for d in self.dgbs]


class Factorial(Agent):
    """Pool: every seed x DGB combination (the paper's 15), seed-major order, RS 1."""

    name = "factorial"
    pool = True

    def __init__(self, seeds=PAPER_SEEDS, dgbs=PAPER_DGBS, rs: float = 1.0, **kwargs):
        self.seeds, self.dgbs, self.rs = _as_tuple("seeds", seeds), _as_tuple("dgbs", dgbs), rs
        super().__init__(**kwargs)

    def candidates(self) -> list[RunSpec]:
        return [RunSpec(s, d, self.rs) for s in self.seeds for d in self.dgbs]


class RSSweep(Agent):
    """Pool: seed 42, DGB 0.85, RS in {0, 0.25, 0.5, 0.75, 1}; the study's reference is RS ``baseline_rs`` (0.5)."""

    name = "rs-sweep"
    pool = True

    def __init__(self, seed: int = 42, dgb: float = 0.85, rs_values=PAPER_RS, baseline_rs: float = 0.5, **kwargs):
        self.seed, self.dgb, self.rs_values = seed, dgb, _as_tuple("rs_values", rs_values)
        self.baseline_rs = check_unit_interval("baseline_rs", baseline_rs)
        super().__init__(**kwargs)
        if self.baseline_rs not in [c.rs for c in self.candidates()]:
            raise ValueError(f"baseline_rs {baseline_rs!r} is not one of rs_values {list(self.rs_values)}")

    def candidates(self) -> list[RunSpec]:
        return [RunSpec(self.seed, self.dgb, r) for r in self.rs_values]

    def reference(self) -> str | None:
        return RunSpec(self.seed, self.dgb, self.baseline_rs).label


#: The agents of this module, by registry name.
DITREE_AGENTS: dict[str, type[Agent]] = {cls.name: cls for cls in (Baseline, SeedOnly, DGBOnly, Factorial, RSSweep, ClassicalRRT,
                                                                    Guided, GuidedSeeds)}
#: The pool agents among them (what an H-Graph agent can fuse), by registry name.
POOL_AGENTS: dict[str, type[Agent]] = {name: cls for name, cls in DITREE_AGENTS.items() if cls.pool}

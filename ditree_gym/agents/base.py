"""The base of every agent: :class:`Agent`, the runs it is made of (:class:`RunSpec`), and planning one run.

An agent is a list of *runs* (:class:`RunSpec`: seed, DGB, RS) planned with the same proposer
factory and budget; the shared work (resolving the problem, planning each run, saving and resuming,
progress bars, Ctrl-C, acting) lives in :class:`Agent`, and each subclass only says which runs it
makes (:mod:`ditree_gym.agents.ditree`, :mod:`ditree_gym.agents.ompl`, :mod:`ditree_gym.agents.hgraph`)::

    agent = make_agent("factorial", proposer="uniform")      # parameters from planners/factorial.toml
    pool = agent.plan("Shapes2", budget=120, out="runs/factorial")
    pool.best.length, pool.statistics()

Single-run agents return a :class:`~ditree_gym.planners.results.PlanResult`; pool agents a
:class:`~ditree_gym.planners.results.PoolResult` with every run. After planning, an agent acts like a
stable-baselines3 model: :meth:`Agent.predict` returns the planned actions in order (a pool's
shortest successful candidate), so ``stable_baselines3.common.evaluation.evaluate_policy(agent, env)``
replays the plan.

Each run becomes a :class:`RunConfig`, one frozen value that builds its planner (through the
planner kind's builder, :func:`register_planner`), states its identity before any work and is
what a study job carries to its worker. The unit of work of agents and studies alike is
:func:`plan_run` (one run, or its saved result: :func:`saved_result`, the store's one reuse rule
for a run, and :func:`plan_or_resume`). :func:`agent_from_preset` builds an agent class with the parameters of its preset (the registry, :mod:`ditree_gym.agents.registry`,
knows which class a name is).
"""
from __future__ import annotations

import warnings
from abc import ABC, abstractmethod
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import gymnasium as gym
import numpy as np

from ditree_gym._io import FolderLock, check_out_folder, read_json_object, remove_temp_files, write_json
from ditree_gym.budget import Budget
from ditree_gym.checks import check_positive_int, check_seed, check_unit_interval
from ditree_gym.envs.scenarios import Scenario, get_scenario
from ditree_gym.params import COLLISION_RADIUS, FLIP_UP_Z, SUCCESS_RADIUS
from ditree_gym.planners.params import DEFAULT_PLANNER_REVISION, GUIDED_EULER_STEPS
from ditree_gym.planners.presets import PresetError, load_preset
from ditree_gym.planners.proposer import (DEFAULT_PROPOSER, FLOW, FLOW_F32, FLOW_TORCH, ProposerFactory, build_proposer,
                                          check_proposer,
                                          proposer_factory, with_action_horizon, with_euler_steps)
from ditree_gym.planners.results import (OtherFormat, PlanResult, PoolResult, ResultLoadError, candidate_label,
                                         describe_mismatch, identity_of)
from ditree_gym.planners.rrt import KinodynamicRRT, check_batch, check_revision
from ditree_gym.robots.base import RobotSpec, robot_spec
from ditree_gym.store import ProductClash, Saved, Stem, reuse

#: The paper's values (Experimental Design).
PAPER_SEEDS = (42, 142, 242, 342, 442)
PAPER_DGBS = (0.15, 0.5, 0.85)
PAPER_RS = (0.0, 0.25, 0.5, 0.75, 1.0)


class ResultClash(ProductClash):
    """An output folder holding results of other runs under the names this run would write."""


@dataclass(frozen=True)
class RunSpec:
    """The configuration of one planner run of an agent: ``seed``, ``dgb`` in [0, 1], ``rs`` in [0, 1]
    (None: no RS, the classical peer). Its :attr:`label` names the run's saved files."""

    seed: int
    dgb: float
    rs: float | None

    def __post_init__(self):
        object.__setattr__(self, "seed", check_seed(self.seed))
        object.__setattr__(self, "dgb", check_unit_interval("DGB", self.dgb))
        if self.rs is not None:
            object.__setattr__(self, "rs", check_unit_interval("RS", self.rs))

    @property
    def label(self) -> str:
        """``seed<seed>-dgb<dgb>-rs<rs>``: the stem of the run's files (see :func:`~ditree_gym.planners.results.candidate_label`)."""
        return candidate_label({"seed": self.seed, "dgb": self.dgb, "rs": self.rs})


def resolve_problem(problem) -> Scenario:
    """A :class:`Scenario` from a scenario, a scenario name or a ``DiTreeAntMaze`` / ``DiTreeCarMaze``
    gym environment (the car's: its scenario at 1 m cells)."""
    if isinstance(problem, Scenario):
        return problem
    if isinstance(problem, str):
        return get_scenario(problem)
    if isinstance(problem, gym.Env):
        from ditree_gym.envs.ant_maze import DiTreeAntMazeEnv
        from ditree_gym.envs.car_maze import DiTreeCarMazeEnv

        base = problem.unwrapped
        if isinstance(base, DiTreeCarMazeEnv):
            return base.scenario  # the planners' car is the env's own (problem_robot)
        if not isinstance(base, DiTreeAntMazeEnv):
            raise TypeError(f"can only plan in a DiTreeAntMaze or DiTreeCarMaze environment, got {type(base).__name__}")
        v = base.validity
        if (v.collision_radius, v.success_radius, v.flip_up_z, base.position_noise) != (COLLISION_RADIUS, SUCCESS_RADIUS, FLIP_UP_Z, 0.0):
            raise ValueError("planners use the benchmark's collision radius, success radius and flip test with exact "
                             "start and goal; this environment was made with other values (collision_radius, "
                             "success_radius, flip_up_z or position_noise)")
        return base.scenario
    raise TypeError(f"expected a scenario, a scenario name or a DiTreeAntMaze / DiTreeCarMaze environment, "
                    f"got {type(problem).__name__}")


def problem_robot(problem) -> "RobotSpec | None":
    """The robot an environment is of (the Ant's env: the Ant; the car's: its :class:`~ditree_gym.robots.car.CarSpec`),
    None for a scenario or a name (which any robot plans)."""
    if not isinstance(problem, gym.Env):
        return None
    from ditree_gym.envs.car_maze import DiTreeCarMazeEnv

    base = problem.unwrapped
    return base.car if isinstance(base, DiTreeCarMazeEnv) else robot_spec()


def check_distinct(cands: list[RunSpec]) -> list[RunSpec]:
    """``cands`` (runs) unless two of them are the same run (equal labels, which are exact): a ValueError naming them."""
    twice = [label for label, n in Counter(c.label for c in cands).items() if n > 1]
    if twice:
        raise ValueError(f"candidates given more than once: {twice} (each seed, DGB and RS combination is one run)")
    return cands


#: How each planner kind is built from a :class:`RunConfig`: ``"rrt"`` (this module's
#: :func:`build_rrt`), and those the agent modules register (``"policy-mpc"``, ``"ompl"``).
PLANNERS: dict[str, Callable[["RunConfig"], object]] = {}


def register_planner(kind: str, build: Callable[["RunConfig"], object]) -> None:
    """Make planner ``kind`` buildable: ``build(config)`` returns a planner with ``params(budget)``
    and ``plan(budget)`` (an agent module registers its own when imported)."""
    PLANNERS[kind] = build


@dataclass(frozen=True)
class RunConfig:
    """One planner run, built once: a frozen, picklable value that builds the planner and is what a
    study job carries, so that the driver and the worker build the same planner from the same value.

    ``agent``: the agent's registry name (recorded); ``planner``: the planner kind
    (:data:`PLANNERS`); ``scenario``; ``run``: the :class:`RunSpec` (seed, DGB, RS); ``proposer``: the
    proposer's name (recorded; a registered name is built by :func:`proposer_factory` unless
    ``factory``, a user's own ``rs -> ActionProposer``, is given); ``robot``: the
    :class:`~ditree_gym.robots.base.RobotSpec`; ``settings``: every other setting the agent adds,
    as sorted ``(name, value)`` pairs (the RRT's ``edge_steps``, ``batch``, ``revision``,
    ``physics_threads``, ``guided``, ``action_horizon``; the MPC's ``timeout_steps``; OMPL's planner and
    ``decomposition``), read with :meth:`setting`.
    """

    agent: str
    planner: str
    scenario: Scenario
    run: RunSpec
    proposer: str
    robot: RobotSpec
    settings: tuple = ()
    factory: ProposerFactory | None = field(default=None, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "scenario", get_scenario(self.scenario))
        object.__setattr__(self, "robot", robot_spec(self.robot))
        object.__setattr__(self, "settings", tuple(sorted(dict(self.settings).items())))
        if self.planner not in PLANNERS:
            raise ValueError(f"unknown planner kind {self.planner!r}; known: {', '.join(sorted(PLANNERS))}")

    def setting(self, name: str, default=None):
        return dict(self.settings).get(name, default)

    def make_proposer(self):
        """The run's proposer, built at its RS (1 for a run without RS)."""
        factory = self.factory if self.factory is not None else proposer_factory(self.proposer)[1]
        proposer = build_proposer(factory, 1.0 if self.run.rs is None else self.run.rs, self.robot)
        check_proposer(proposer)
        return proposer

    def build(self):
        """The planner of this run (its ``params(budget)`` is the run's identity, before any work)."""
        return PLANNERS[self.planner](self)

    def robot_of(self):
        """The live robot of this run's scenario."""
        return self.robot.build(self.scenario)


def build_rrt(config: RunConfig) -> KinodynamicRRT:
    """The :class:`KinodynamicRRT` of ``config`` (its proposer built at the run's RS); a guided run's
    sampler integrates with ``GUIDED_EULER_STEPS`` and executes the robot's ``guided_action_horizon``
    (the Ant's: ``GUIDED_ACTION_HORIZON``; None keeps the sampler's own) actions of
    each chunk (``planners/params.py``); an ``action_horizon`` setting executes that many instead
    (:func:`~ditree_gym.planners.proposer.with_action_horizon`: a horizon other than the proposer's
    own is recorded in its identity)."""
    proposer = config.make_proposer()
    guided = bool(config.setting("guided", False))
    if guided:
        proposer = with_euler_steps(proposer, GUIDED_EULER_STEPS)
        if config.robot.guided_action_horizon is not None:
            proposer = with_action_horizon(proposer, config.robot.guided_action_horizon)
    if config.setting("action_horizon") is not None:
        proposer = with_action_horizon(proposer, config.setting("action_horizon"))
    run = config.run
    return KinodynamicRRT(config.robot_of(), proposer, dgb=run.dgb, seed=run.seed,
                          edge_steps=config.setting("edge_steps"), batch=config.setting("batch"),
                          revision=config.setting("revision", DEFAULT_PLANNER_REVISION),
                          physics_threads=config.setting("physics_threads", 1), guided=guided,
                          record={"agent": config.agent, "rs": run.rs, "proposer": config.proposer})


register_planner("rrt", build_rrt)


def reusable(stem, wanted: dict) -> Saved | None:
    """The pair saved at ``stem`` (read and verified once, :func:`ditree_gym.store.reuse`) when it is
    the run ``wanted`` (a planner's ``params``) describes: each of its
    :data:`~ditree_gym.planners.results.IDENTITY_KEYS` equal. None when nothing is saved there or
    the files are damaged (named in a warning: the caller plans the run again); a saved result of
    another run raises :class:`ResultClash` naming what differs."""
    try:
        return reuse(stem, {"params": identity_of(wanted)}, exact=2, what="result")
    except ProductClash as clash:
        differ = {key.removeprefix("params."): values for key, values in clash.differ.items()}
        raise ResultClash(f"{Stem.of(stem).json} is another run ({describe_mismatch(differ)}); use another output "
                          f"folder or remove it", differ) from None


def result_of(saved: Saved, scenario: Scenario | None = None, *, replay: bool = True) -> PlanResult | None:
    """The result of a pair :func:`reusable` returned, after a plan's own checks
    (:meth:`PlanResult.from_saved`: format, summary against arrays, with ``replay`` the replay from
    the start); None, named in a warning, when they fail (the caller plans the run again). A result
    of another format (:class:`~ditree_gym.planners.results.OtherFormat`) is raised instead: it is
    another version's run, never planned over."""
    try:
        return PlanResult.from_saved(saved, scenario=scenario, replay=replay)
    except OtherFormat:
        raise
    except ResultLoadError as err:
        warnings.warn(f"{err}; it will be planned again", stacklevel=3)
        return None


def saved_result(stem, wanted: dict, *, scenario: Scenario | None = None, replay: bool = True) -> PlanResult | None:
    """The result saved at ``stem`` when it is the run ``wanted`` (a planner's ``params``) describes.

    ``None`` when nothing is saved there, or when the saved files are damaged (named in a warning:
    the caller plans the run again). A saved result of another run raises :class:`ResultClash`
    naming what differs. ``replay=False`` checks the sidecar, checksum and shapes only (enough to
    decide what to plan); otherwise the result is replayed as :meth:`PlanResult.load` does. The one
    resume rule of agents and studies: :func:`reusable`, then :func:`result_of`, so each file is
    read and hashed once. An unsealed result raises :class:`~ditree_gym.store.Unsealed`, one of
    another format :class:`~ditree_gym.planners.results.OtherFormat`: neither is planned over.
    """
    saved = reusable(stem, wanted)
    return None if saved is None else result_of(saved, scenario, replay=replay)


def plan_run(config: RunConfig, budget: Budget, *, stem=None, compact: bool = False) -> PlanResult:
    """Plan the run ``config``, or load it from ``stem`` when a result of the same run is saved there.

    A saved result is reused only when its identity matches (a mismatch raises :class:`ResultClash`);
    a damaged one is named in a warning and planned again. With ``stem`` the new result is saved
    there (``compact``: actions and xy only, see :meth:`PlanResult.save`). The unit of work of
    agents and studies alike; the planner is built once.
    """
    return plan_or_resume(config.build(), budget, stem, config.scenario, compact=compact)


def plan_or_resume(planner, budget: Budget, stem, scenario: Scenario, *, compact: bool = False) -> PlanResult:
    """``planner``'s result under ``budget`` (anything with ``params(budget)`` and ``plan(budget)``):
    the one saved at ``stem`` when it is the same run (:func:`saved_result`), else planned now and
    saved there (``compact``: see :meth:`PlanResult.save`); ``stem`` None plans without files."""
    done = None if stem is None else saved_result(stem, planner.params(budget), scenario=scenario)
    return done if done is not None else plan_and_save(planner, budget, stem, compact=compact)


def plan_and_save(planner, budget: Budget, stem, *, compact: bool = False) -> PlanResult:
    """``planner``'s result under ``budget``, planned now and saved at ``stem`` (None: not saved)."""
    result = planner.plan(budget)
    if stem is not None:
        result.save(stem, compact=compact)
    return result


class Agent(ABC):
    """Base of all planner agents (see the module docstring).

    Common arguments: ``proposer`` (``"flow"``: the learned sampler, ``"uniform"``: uniform controls,
    or a factory ``make_proposer(rs) -> ActionProposer``); ``budget`` (seconds per candidate) and/or
    ``iterations`` (edges per candidate), the default budget of :meth:`plan`; ``robot`` (a
    :class:`~ditree_gym.robots.base.RobotSpec` or a robot name; None: the Ant; part of every run's
    identity when it is not the Ant); ``edge_steps`` (None: the robot's own),
    ``batch`` (None: the revision's own), ``revision`` (the planner revision: 1, the paper's and the
    committed study's, by default; 2 grows the tree one edge at a time and retires nodes whose edges
    keep failing, ``planners/params.py``; part of every run's identity) and ``physics_threads``
    (threads stepping a round's edges; same result) (see :class:`~ditree_gym.planners.rrt.KinodynamicRRT`);
    ``progress`` (tqdm bars: True, False, or None for "when stderr is a terminal").

    A subclass says which runs it makes (:meth:`candidates`) and, for another planner kind than the
    RRT, its :attr:`planner_kind` and :meth:`settings`; each run becomes a :class:`RunConfig`.
    """

    #: Registry name, as the command line and the preset file spell it.
    name: ClassVar[str]
    #: Whether :meth:`plan` returns a :class:`PoolResult` (every candidate) instead of one :class:`PlanResult`.
    pool: ClassVar[bool] = False
    default_proposer: ClassVar[str] = DEFAULT_PROPOSER
    #: Whether the agent's runs are workspace-guided (``KinodynamicRRT(guided=True)``; beyond the paper).
    guided: ClassVar[bool] = False
    #: The planner kind of this agent's runs (:data:`PLANNERS`): how its :class:`RunConfig` builds them.
    planner_kind: ClassVar[str] = "rrt"

    def __init__(self, *, proposer: "str | ProposerFactory | None" = None, budget: "Budget | float | None" = None,
                 iterations: int | None = None, edge_steps: int | None = None, batch: int | None = None,
                 revision: int = DEFAULT_PLANNER_REVISION, physics_threads: int = 1, robot: "RobotSpec | str | None" = None,
                 progress: bool | None = None):
        self._proposer_arg = self.default_proposer if proposer is None else proposer
        self.proposer_name, self.make_proposer = proposer_factory(self._proposer_arg)
        self.budget = None if budget is None and iterations is None else Budget.of(budget, iterations)
        # Given, the robot is the agent's; left out, it is the Ant until an environment of another robot
        # is planned in (:meth:`plan`), and the edge length, unless given, follows the robot.
        self._robot_given, self._edge_steps_arg = robot is not None, edge_steps
        self._set_robot(robot_spec(robot))
        self.revision = check_revision(revision)
        self.batch = check_batch(self.revision, batch)
        self.physics_threads = check_positive_int("physics_threads", physics_threads)
        self.progress = progress
        self.result: PlanResult | PoolResult | None = None
        self._cursor: np.ndarray | None = None
        self._goal_scenario = None  # (name, the robot's scenario) that predict checks goals against
        check_distinct(self.candidates())  # validates the parameters now, before any planning

    def _set_robot(self, spec: RobotSpec) -> None:
        """Plan ``spec`` from now on: the robot, and the edge length when it was not given."""
        if self.proposer_name in (FLOW, FLOW_F32, FLOW_TORCH) and spec.sampler != FLOW:
            # A learned sampler is trained on one robot's states and actions: another robot's queries
            # would not fit it (a shape error deep in the first plan, or worse, none).
            raise ValueError(f"agent {self.name!r}: proposer {self.proposer_name!r} is a learned sampler, and robot "
                             f"{spec.name!r} ships none (RobotSpec.sampler); give proposer= one of its own (a "
                             f"registered name or a factory rs -> ActionProposer)")
        self.robot = spec
        self.edge_steps = check_positive_int("edge_steps", spec.edge_steps if self._edge_steps_arg is None
                                             else self._edge_steps_arg)

    def _take_robot(self, problem) -> None:
        """Before planning ``problem``: an environment of another robot than this agent's is planned with its
        robot when the agent was made without one (``make_agent("guided").plan(car_env)`` plans the
        car), and refused when it was made for another (a ValueError naming both)."""
        spec = problem_robot(problem)
        if spec is None or spec == self.robot:
            return
        if self._robot_given:
            raise ValueError(f"agent {self.name!r} was made for the {self.robot.name} (robot=...), and this is an "
                             f"environment of the {spec.name}: make the agent with robot={spec.name!r}, or none")
        self._set_robot(spec)

    # ----- what a subclass says ------------------------------------------------------------------
    @abstractmethod
    def candidates(self) -> list[RunSpec]:
        """The runs of this agent (:class:`RunSpec`), in order."""

    def reference(self) -> str | None:
        """Label of the run that is the study's single-run reference (the paper's baseline), if any."""
        labels = [c.label for c in self.candidates()]
        ref = RunSpec(42, 0.85, 1.0).label
        return ref if ref in labels else None

    def config(self) -> dict:
        """What identifies this agent's runs (recorded with every result)."""
        return {"agent": self.name, "proposer": self.proposer_name,
                "candidates": [c.label for c in self.candidates()],
                "budget": None if self.budget is None else self.budget.as_dict(),
                "edge_steps": self.edge_steps, "batch": self.batch,
                **({"planner_revision": self.revision} if self.revision != 1 else {}),
                **({"guided": True} if self.guided else {}),
                **({"robot": self.robot.identity()} if self.robot != robot_spec() else {})}

    # ----- planning --------------------------------------------------------------------------------
    def plan(self, problem, budget: "Budget | float | None" = None, *, iterations: int | None = None,
             out=None, progress: bool | None = None) -> "PlanResult | PoolResult":
        """Plan every candidate on ``problem`` (scenario, name, or a DiTreeAntMaze / DiTreeCarMaze env: an
        agent made without ``robot=`` plans the env's robot, one made for another refuses it).

        ``budget``/``iterations`` per candidate (default: the agent's). With ``out``, each candidate is
        saved as it finishes to ``out/<scenario>/<label>.{npz,json}`` and one already there that is
        the same run (:data:`~ditree_gym.planners.results.IDENTITY_KEYS`: problem, proposer and its
        checkpoint, seed, DGB, RS, budget, ...) is loaded instead of replanned. Before anything is
        planned, the output folder is checked as a whole: one that cannot be written, or that holds
        other runs under these candidates' names, is refused (:class:`ResultClash`); a damaged
        candidate file is named in a warning and replanned. A pool also writes
        ``out/<scenario>/summary.json``. Ctrl-C (or SIGTERM through the command line) stops a pool
        cleanly: the finished candidates are kept and the result says ``interrupted``. ``out`` is
        locked to this process meanwhile (:class:`~ditree_gym._io.FolderLock`): a second writer there
        (another process planning, a study) is refused before anything is planned, naming the holder.
        """
        self._take_robot(problem)
        scenario = resolve_problem(problem)
        budget = self._budget(budget, iterations)
        if out is None:
            return self._plan_into(scenario, budget, None, progress)
        # Its one writer: a second one would remove this one's temporaries mid-save (re-entrant, so the command
        # line's `plan`, which holds it until its last figure, plans through here).
        with FolderLock(check_out_folder(out)):
            return self._plan_into(scenario, budget, out, progress)

    def _plan_into(self, scenario: Scenario, budget: Budget, out, progress: bool | None) -> "PlanResult | PoolResult":
        """:meth:`plan`, ``out`` (None: no files) held by this process."""
        from tqdm.auto import tqdm

        cands = self.candidates()
        folder, reusable_runs = (None, {}) if out is None else self._prepare_folder(scenario, cands, budget, out)
        show = self.progress if progress is None else progress
        results, interrupted = [], False
        bar = tqdm(cands, desc=f"{self.name} {scenario.name}", unit="run", disable=(None if show is None else not show),
                   leave=False)
        try:
            for cand in bar:
                bar.set_postfix_str(cand.label)
                results.append(self._plan_run(scenario, cand, budget, folder, reusable_runs.get(cand.label)))
        except KeyboardInterrupt:
            if not self.pool:
                raise
            interrupted = True
        finally:
            bar.close()
        if not self.pool:
            self.result = results[0]
        else:
            self.result = PoolResult(self.name, scenario.name, results, interrupted=interrupted, reference=self.reference())
            if folder is not None:
                write_json(folder / "summary.json", dict(self.result.summary(), config=self.config()))
        self._cursor = None
        return self.result

    def settings(self) -> dict:
        """The planner settings this agent adds to each run (what :class:`RunConfig` carries)."""
        return {"edge_steps": self.edge_steps, "batch": self.batch, "revision": self.revision,
                "physics_threads": self.physics_threads, "guided": self.guided}

    def run_config(self, scenario: Scenario, cand: RunSpec) -> RunConfig:
        """The :class:`RunConfig` of run ``cand`` on ``scenario``: built once, it builds the planner
        here and in a study's worker alike."""
        registered = isinstance(self._proposer_arg, str)
        return RunConfig(self.name, self.planner_kind, scenario, cand, self.proposer_name, self.robot,
                         tuple(self.settings().items()), factory=None if registered else self.make_proposer)

    def run_params(self, scenario: Scenario, cand: RunSpec, budget: Budget) -> dict:
        """The ``params`` a run of ``cand`` on ``scenario`` will record (its identity included), without planning."""
        return self.run_config(scenario, cand).build().params(budget)

    def _prepare_folder(self, scenario: Scenario, cands: list[RunSpec], budget: Budget, out) -> tuple[Path, dict]:
        """Check everything about ``out/<scenario>`` that can be checked before planning (see :meth:`plan`):
        the folder, and for each candidate the store's reuse rule (:func:`reusable`). Returns the
        folder and, by label, the verified pair of each candidate saved there as the same run."""
        folder = check_out_folder(out) / scenario.name
        check_out_folder(folder)
        remove_temp_files(folder)  # a killed save's leftovers (out is locked: no other writer's)
        summary = folder / "summary.json"
        if self.pool and summary.is_file():
            try:
                other = read_json_object(summary, "pool summary").get("agent")
            except ValueError:
                other = None  # damaged: rewritten at the end
            if other is not None and other != self.name:
                raise ResultClash(f"{summary} is the pool summary of agent {other!r}; plan {self.name!r} into another "
                                  f"output folder (candidates are shared by identity, summaries are per agent)")
        clashes, found = [], {}
        for cand in cands:
            stem = Stem(folder / cand.label)
            if not (stem.json.is_file() or stem.npz.is_file()):
                continue  # nothing saved: the run's identity (which builds its proposer) is not needed yet
            try:
                saved = reusable(stem, self.run_params(scenario, cand, budget))
            except ResultClash as clash:
                clashes.append(f"{cand.label}: {describe_mismatch(clash.differ)}")
                continue
            if saved is not None:
                found[cand.label] = saved
        if clashes:
            raise ResultClash(f"{folder} holds {len(clashes)} result(s) of other runs under the names this run writes; "
                              f"use another output folder or remove them:\n  " + "\n  ".join(clashes))
        return folder, found

    def study(self, scenarios: Iterable, out=None, budget: "Budget | float | None" = None, *,
              iterations: int | None = None, progress: bool | None = None) -> dict:
        """:meth:`plan` on each scenario in turn (a progress bar per scenario and per candidate).

        Returns ``{scenario name: result}``; Ctrl-C stops after saving what finished.
        """
        from tqdm.auto import tqdm

        problems = [resolve_problem(s) for s in scenarios]
        show = self.progress if progress is None else progress
        out_results = {}
        bar = tqdm(problems, desc=f"{self.name} scenarios", unit="scenario", disable=(None if show is None else not show))
        try:
            for sc in bar:
                bar.set_postfix_str(sc.name)
                res = self.plan(sc, budget, iterations=iterations, out=out, progress=progress)
                out_results[sc.name] = res
                if isinstance(res, PoolResult) and res.interrupted:
                    break
        except KeyboardInterrupt:
            pass
        finally:
            bar.close()
        return out_results

    def _budget(self, budget, iterations) -> Budget:
        if budget is None and iterations is None:
            if self.budget is None:
                raise ValueError(f"no planning budget for agent {self.name!r}: give budget (seconds) and/or iterations")
            return self.budget
        return Budget.of(budget, iterations)

    def _plan_run(self, scenario: Scenario, cand: RunSpec, budget: Budget, folder: Path | None,
                  saved: Saved | None) -> PlanResult:
        """Run ``cand``: the result of ``saved`` (the pair :meth:`_prepare_folder` found) when it passes a
        plan's checks, else planned now and saved in ``folder`` (None: not saved)."""
        done = None if saved is None else result_of(saved, scenario)
        if done is not None:
            return done
        return plan_and_save(self.run_config(scenario, cand).build(), budget,
                             None if folder is None else folder / cand.label)

    # ----- acting (stable-baselines3 style) ----------------------------------------------------------
    @property
    def planned_actions(self) -> np.ndarray:
        """(n, 8) the actions :meth:`predict` plays: the last plan's trajectory (a pool's best candidate)."""
        if self.result is None:
            raise RuntimeError(f"agent {self.name!r} has not planned yet: call plan() first")
        res = self.result
        if isinstance(res, PoolResult):
            res = res.best or (res.candidates[0] if res.candidates else None)
            if res is None:
                return np.zeros((0, 8))
        return res.actions

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """The next planned action, stable-baselines3's ``predict`` signature.

        ``observation``: the env's observation (a dict, or an array; batched for a VecEnv). The
        action index is carried in ``state`` (returned; pass it back) or, when ``state`` is None, kept
        by the agent; ``episode_start`` (per env) restarts the plan. Once the plan is exhausted the
        actions are zero torques. Returns ``(actions, state)``: actions (8,) or (n_envs, 8) float64
        (the exact values planned, so the replay is bit-identical), state (n_envs,) the next index.

        An observation whose ``desired_goal`` lies outside the goal cell of the benchmark scenario
        planned in (an environment of another scenario) raises a ValueError: the plan leads elsewhere.
        """
        del deterministic  # the plan is deterministic
        actions = self.planned_actions
        self._check_goal(observation)
        obs = observation.get("observation") if isinstance(observation, dict) else observation
        obs = np.asarray(obs)
        batched = obs.ndim >= 2
        n = obs.shape[0] if batched else 1
        if state is not None:
            cursor = np.array(state, dtype=np.int64).reshape(n)
        elif self._cursor is not None and len(self._cursor) == n:
            cursor = self._cursor.copy()
        else:
            cursor = np.zeros(n, dtype=np.int64)
        if episode_start is not None:
            cursor[np.asarray(episode_start, dtype=bool).reshape(n)] = 0
        out = np.zeros((n, actions.shape[1] if actions.ndim == 2 else 8))
        ok = cursor < len(actions)
        out[ok] = actions[cursor[ok]]
        cursor = cursor + 1
        self._cursor = cursor
        return (out if batched else out[0]), cursor

    def _check_goal(self, observation) -> None:
        """The ValueError of :meth:`predict` for an observation of another goal than the one planned for.

        Checked where the plan's scenario is a benchmark one (its map known by name; a custom
        scenario's is not kept with the result); position noise keeps a goal inside its cell."""
        if not isinstance(observation, dict) or "desired_goal" not in observation:
            return
        res = self.result
        name = res.params.get("scenario") if isinstance(res, PlanResult) else getattr(res, "scenario", None)
        try:
            scenario = get_scenario(name)
        except (KeyError, TypeError):
            return
        if self._goal_scenario is None or self._goal_scenario[0] != name:
            # The scenario as this agent's robot plans it (the car's at 1 m cells), built once per plan.
            self._goal_scenario = (name, self.robot.build(scenario).scenario)
        scenario = self._goal_scenario[1]
        goals = np.asarray(observation["desired_goal"], dtype=float).reshape(-1, 2)
        wrong = np.any(scenario.maze.xy_to_cell(goals) != np.asarray(scenario.goal_cell), axis=-1)
        if wrong.any():
            shown = np.round(goals[np.argmax(wrong)], 2).tolist()
            raise ValueError(f"agent {self.name!r} planned for the goal of {scenario.name} (cell {scenario.goal_cell}, "
                             f"at {np.round(scenario.goal_xy, 2).tolist()}), but the observation's desired_goal is "
                             f"{shown}: an environment of another scenario; plan in it first (agent.plan(env))")

    def __repr__(self) -> str:
        return f"{type(self).__name__}(proposer={self.proposer_name!r}, candidates={[c.label for c in self.candidates()]})"


def agent_from_preset(cls: type[Agent], name: str, preset_folder=None, **overrides) -> Agent:
    """An agent of class ``cls`` with the parameters of preset ``planners/<name>.toml``, then ``overrides``.

    A parameter the class does not take raises :class:`~ditree_gym.planners.presets.PresetError` naming them all.
    """
    preset = load_preset(name, preset_folder)
    params = dict(preset["params"], **overrides)
    try:
        return cls(**params)
    except TypeError as err:
        raise PresetError(f"agent {name!r}: bad parameters {sorted(params)} ({err})") from None

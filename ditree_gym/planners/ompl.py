"""OMPL's control planners as classical peers of DiTree, in this project's harness.

Agents ``ompl-rrt``, ``ompl-kpiece`` and ``ompl-est`` run ``ompl.control.RRT``, ``KPIECE1`` and
``EST`` (and ``ompl-syclop-rrt`` / ``ompl-syclop-est`` Syclop, below) from OMPL's Python bindings
(``pip install 'ditree-gym[ompl]'``, the ``ompl==2.0.1`` wheel; Syclop also on ``ompl==1.7.0``, below)
on the same problem as every other agent: the same true dynamics, the same collision disk and flip
test at every physics sub-step, the same goal disk, and the same replay check from the start in a
fresh full-maze environment. This module holds the planner (:class:`OMPLPlanner`, one run on one
scenario) and how it poses the problem to OMPL; the agents over it are in
:mod:`ditree_gym.agents.ompl`. They return a :class:`~ditree_gym.planners.results.PlanResult`, so
saving, resuming, ``predict`` and ``evaluate_policy`` work as for the other agents::

    agent = make_agent("ompl-kpiece")                 # planners/ompl-kpiece.toml
    result = agent.plan("Narrow", budget=120, out="runs/ompl")
    result.success, result.status, result.length

**SST and PDST are not reachable** with ompl 2.0.1. Its bindings define the classes
``ompl.control.SST`` and ``PDST`` (as subclasses of ``ompl.base.Planner``) but bind no
constructor: calling them raises ``TypeError: ... no constructor defined!``. The other routes were
probed and lead nowhere: ``SimpleSetup.setPlannerAllocator`` and ``tools.Benchmark.addPlannerAllocator``
take a Python callable that must itself return a planner object, which again needs the missing
constructor; the planner ``SimpleSetup`` picks when none is set is KPIECE1 here (probed), not
SST; ``ompl.geometric`` has no SST; and a planner cannot be handed over from C++ any other way
(``libompl.so`` exports ``ompl::control::SST::SST(SpaceInformationPtr const&)``, but creating a
shared-pointer-owned C++ object outside the bindings and passing it to ``setPlanner`` has no
supported path). The binding source in OMPL's repository
(``py-bindings/control/planners/sst/SST.cpp``) now binds a constructor, so a later wheel may expose it (:func:`probe_planners` says what the installed one constructs). SST is left out
here; no SST is written in this project.

**Syclop** (agents ``ompl-syclop-rrt``, ``ompl-syclop-est``: ``ompl.control.SyclopRRT`` and
``SyclopEST``) constructs with ompl 2.0.1 and runs with Python callbacks, on the same state space,
propagator, validity test and goal as the others, except where said here. What the wheel binds:
the two constructors ``(si, decomposition)``, and ``GridDecomposition(length, dim, bounds)`` with a
trampoline for ``project`` and ``sampleFullState`` only. Nothing else of Syclop is reachable: no
parameter (``params()`` fails to convert OMPL's ``ParamSet``), no ``addEdgeCostFactor`` or
``setLeadComputeFn``, and ``getNeighbors`` / ``locateRegion`` are not overridable (probed: a Python
``getNeighbors`` is never called), so Syclop runs at OMPL's defaults (lead by A* with probability
0.95, else a random depth-first path; 100 000 free-volume samples; 100 region expansions per lead).

*The decomposition cannot reach C++ with ompl 2.0.1* (:data:`SYCLOP_PROJECTION_DEFECT`): the
trampoline gives ``project(state, coord)`` a Python list copied from C++'s coordinate vector and
copies nothing back (writing into it and returning coordinates were both tried), so C++ locates
every state at coordinate (0, 0). With a grid of several regions Syclop would then put every start,
goal and tree state in the one region holding the origin (the maze's centre) and draw all SyclopRRT
targets there: a wrong planner, not a weak one. :func:`syclop_projection_reaches_cpp` probes it, and
``decomposition`` chooses what runs:

* ``"cells"`` (the spec; refused with ompl 2.0.1): a grid of maze cells (``SYCLOP_CELL_SPLIT`` = 1
  region per cell and axis) over the square from the lower-left corner of the maze's free box (a
  ``GridDecomposition`` has one length for both axes; for Syclop problems the ``xy`` bounds are that
  square, which only widens OMPL's uniform samples). Walls are kept out of the leads through
  Syclop's free-volume estimate, the one lever the wheel leaves: Syclop tests its uniform samples with
  the space's validity checker, and for Syclop that checker also rejects a state whose torso centre
  is in a wall cell or the padding (no propagated state is, its disk would have collided first, so no
  tree verdict changes). A wall region then gets free volume 2.2e-16 and every edge into it an A*
  cost over 1e50 times a free edge's, so no A* lead enters a wall while a free route exists; the
  random depth-first lead (probability 0.05) walks the grid's 4-neighbours and may cross a wall
  region, where there is nothing to expand (a region without tree states is never selected).
  ``sampleFullState`` draws a uniform state of the whole space (as RRT's targets: only xy is used)
  and puts its xy at the point OMPL drew in the region.
* ``"single"`` (what ompl 2.0.1 runs correctly): one region over the free box, widened to hold the
  origin, so that "every state is in region 0" is true. The lead is that region; SyclopRRT is then RRT
  toward uniform targets in the box with no goal bias, SyclopEST EST from a uniformly chosen tree
  state: Syclop's loop around its low-level planner, with no workspace lead.
* ``"auto"`` (the presets): ``"cells"`` where the wheel passes projections, else ``"single"``. The
  resolved decomposition is in each result's ``proposer_identity``, with the installed wheel's
  version (``ompl``), and ``stats`` give ``syclop_decomposition``, ``syclop_regions`` and
  ``syclop_targets`` (SyclopRRT's target draws).

*Two wheels.* ompl 1.7.0 (Boost.Python bindings; a CPython 3.11 wheel) does pass the override to
C++: on Narrow each of the 81 cells' centres is located in its own region, the one
``_SyclopGrid.region_of`` names (``tests/test_ompl.py``), so there ``"auto"`` is ``"cells"``. One
environment cannot hold both wheels: the peers benchmark plans its Syclop rows in a side
environment with 1.7.0 (``make ompl-legacy``, see :mod:`ditree_gym.bench.peers`) and the other
peers with 2.0.1. This module runs on both; where their bindings differ it asks what the installed
ones define, not their version: 1.7.0 takes OMPL's ``std::function`` arguments (propagator,
validity test, termination condition) only in its ``...Fn`` wrapper types and fills a
``vectorUint`` passed to ``PlannerData.getEdges``. Its interpreter crashes at exit (a segfault or a
double free, after the run's results are out), so the side process leaves by ``os._exit``.

For Syclop the goal is a ``GoalSampleableRegion`` (Syclop locates the goal region from one goal
sample: the goal point, the rest zero), tested as the others' goal. An iteration of the budget is one
evaluation of the termination condition, which Syclop makes several times per extension (its lead,
region, extension and new-motion loops each test it). Syclop's ``solve`` reports "Exact solution"
whenever it adds any path (an OMPL quirk), so results read ``ProblemDefinition.hasExactSolution``,
as for the others. The goal bias is recorded as 0.05 and used by neither Syclop planner.

**State space.** A compound space of two real-vector subspaces holding *all* of MuJoCo's
integration state (``mjSTATE_INTEGRATION``, the snapshot of :mod:`ditree_gym.envs.dynamics`):

* ``xy`` (2): the torso centre, maze units, world, bounded by the maze, weight 1;
* ``mujoco`` (S - 2 + 2): every other snapshot entry in snapshot order (time, the rest of qpos,
  qvel, the solver warm start, ctrl, applied forces), then two flags written by the propagator
  (the sub-step verdict of the step that produced the state, and a goal latch, below); bounds
  +-:data:`INTEGRATION_BOUND` ([0, 0] for the flags, so that states OMPL samples read "valid, not
  at the goal"), weight 0.

Why not qpos + qvel alone: restoring positions and velocities without the solver warm start
changes later states in the last bits (see :mod:`ditree_gym.envs.dynamics`), so a state OMPL
extends later would not be the state the env reaches by replaying the actions, and the replay
check could only be approximate. Holding the whole integration state, every OMPL state is exactly
the env's state after those actions, so the replay from the start must reproduce OMPL's states
bit for bit; nothing of MuJoCo's state lives outside the OMPL state vector.

Why weight 0 on everything but xy: the metric decides which tree state a planner extends toward a
random sample. Our uniform-control RRT (``rrt``) and DiTree pick the tree node nearest in torso xy;
giving OMPL the same metric compares the planners' search rules, not metric choices. A uniform
random sample of the other 27 body dimensions (joint angles, velocities) cannot be steered toward
by one random torque held for a few steps, and would otherwise dominate the distance. The planners'
random samples in the ``mujoco`` subspace are drawn (OMPL samples every subspace) and never used.

**The robot.** The problem is posed from a live :class:`~ditree_gym.robots.base.Robot` (default the
Ant, :mod:`ditree_gym.robots.ant`; ``OMPLPlanner(..., robot=...)``): its state layout and xy, its
action bounds and step, its ``propagate``, goal test, success radius and replay. What follows says
what that is for the Ant.

**Controls.** The robot's actions in its bounds (the Ant: 8 torques in [-1, 1];
``RealVectorControlSpace``), sampled uniformly by OMPL's own control sampler, each held for a
random number of env steps in [:data:`MIN_DURATION_STEPS`, :data:`MAX_DURATION_STEPS`]; OMPL's
propagation step is one env step (the robot's ``control_dt``, ``params.CONTROL_DT`` = 0.05 s for
the Ant), so a duration in steps is an integer number of env steps.

**Propagation and validity.** The ``StatePropagator`` (a Python callable OMPL calls once per step)
runs the step through the robot's :meth:`~ditree_gym.robots.base.Robot.propagate` (for the Ant
:meth:`AntDynamics.propagate <ditree_gym.envs.dynamics.AntDynamics.propagate>`, the project's true
dynamics, wall-free model) from the exact snapshot the OMPL state holds, which
applies :class:`~ditree_gym.envs.validity.StateValidity` (1.2 disk against the walls, flip test)
at each of the step's physics sub-steps. The verdict is written into the result state's flag;
OMPL's validity checker reads it, so a step is rejected when any of its sub-steps collided or
flipped, exactly as the env terminates. Because the propagator is called step by step, it
simulates :data:`LOOKAHEAD_STEPS` steps of the control at once and serves the next calls from
them while OMPL continues that control from the state they start from (the same physics, so the
same bits; only the validity check's overhead is shared).

**Goal.** A ``GoalRegion`` whose threshold is the success radius (1.8) around the goal point.
OMPL tests the goal only at the end of a motion (a control held for several steps), while the env
succeeds at the first step whose state is inside the disk. The propagator therefore sets a goal
latch in every state after the motion passed through the disk, and the goal counts a latched state
as satisfied; a solution's actions are cut at the first step inside the disk, where the replay ends.

*Known defect, kept (found 2026-12-17):* OMPL's control RRT draws its goal-biased target with
``GoalSampleableRegion::sampleGoal``; a plain ``GoalRegion`` cannot be sampled, so RRT never draws
a goal target and ``ompl-rrt``'s goal bias has no effect (runs at 0, 0.05 and 0.9 are bit for bit
the same). The committed ``ompl-rrt`` runs are therefore OMPL's RRT without goal bias. Making the
goal sampleable (as for Syclop, below) would change every ``ompl-rrt`` run, so it waits for a
change that also marks those runs as another planner's.

**Results.** Every OMPL path (exact or approximate) is turned into per-step actions (T, 8) and
replayed from the start in a fresh full-maze environment (:func:`ditree_gym.envs.planning.replay`);
the replay must end as OMPL claims (the goal for an exact solution, no event for an approximate one)
with OMPL's states at every control boundary. Only such a replay-verified exact solution is a
success. A mismatch is not raised away nor hidden: the result says ``status="replay_mismatch"``,
``success=False``, with ``stats["replay_status"]`` and ``stats["replay_max_diff"]``, and a warning
is issued.

**Budgets and seeds.** Seconds on the wall or CPU clock and/or iterations, through a Python
``PlannerTerminationCondition`` that OMPL evaluates once per planner iteration (one sampled motion);
an iteration budget of N lets exactly N iterations run. ``ompl.util.RNG.setSeed(seed)`` is called
before every run, so that all of OMPL's generators of that run (planner, state and control
samplers) are seeded from it: under an iteration budget a seed fixes the run bit for bit, also
when several runs share a process (``tests/test_ompl.py`` checks it). OMPL refuses seed 0, so the
OMPL agents do too. With ompl 2.0.1 the goal bias can be set on RRT only (``KPIECE1`` and ``EST``
bind no setter and no parameter set): they run at OMPL's default, 0.05.
"""

from __future__ import annotations

import contextlib
import math
import time
import warnings
import weakref

import numpy as np

from ditree_gym.budget import Budget
from ditree_gym.checks import check_seed, check_unit_interval
from ditree_gym.envs.scenarios import Scenario
from ditree_gym.envs.validity import COLLISION, FLIP, VALID
from ditree_gym.metrics import path_length
from ditree_gym.planners.params import REPLAY_ATOL, UNIFORM_HOLD_STEPS
from ditree_gym.planners.proposer import ProposerUnavailable
from ditree_gym.planners.results import PlanResult
from ditree_gym.robots.base import Robot, RobotSpec, as_robot

# ----- tuning constants (each with its reason) -------------------------------------------------------

#: The OMPL release these peers are written and tested against (the ``ompl`` extra pins it): the
#: Python bindings change between releases (2.0.1 binds no SST constructor, no parameter sets). The
#: Syclop peers also run on 1.7.0 (module docstring, "Two wheels"); a run records the installed version.
OMPL_VERSION = "2.0.1"

#: Shortest and longest time a sampled control is held, in env steps of 0.05 s (OMPL samples the
#: duration uniformly in this range, both ends included). Our uniform-control RRT holds each draw
#: for ``UNIFORM_HOLD_STEPS`` = 8 steps, the hold its measurement found to keep the coverage of
#: per-step draws with fewer flips (``planners/params.py``); OMPL draws a duration per control
#: instead, so the range is centred on that hold (mean 8 steps), from half of it (shorter holds
#: flip more) to one and a half times it (one torque held much longer only folds the legs).
MIN_DURATION_STEPS: int = UNIFORM_HOLD_STEPS // 2
MAX_DURATION_STEPS: int = UNIFORM_HOLD_STEPS + UNIFORM_HOLD_STEPS // 2

#: Env steps simulated ahead when OMPL starts (or leaves) a motion. OMPL calls the propagator once
#: per env step, and one call of ``AntDynamics.propagate`` costs about as much in its validity check
#: for several steps as for one (measured on Narrow while a study loaded both cores: 500 us for one
#: step, 302 us per step for four); the steps ahead are kept and served, bit-identical, while OMPL
#: continues the same control from the state they start from. A motion runs at least
#: ``MIN_DURATION_STEPS`` steps unless it collides or flips, so a motion that stays valid wastes at
#: most ``LOOKAHEAD_STEPS - 1`` steps of its last chunk. One that fails inside a chunk still pays
#: for the whole chunk (``AntDynamics`` checks validity after it, then truncates): results count
#: those steps in ``simulated_steps`` and the motions failing at their first step in
#: ``first_step_failures`` (on Narrow most of OMPL's RRT motions, see docs/peers.md).
LOOKAHEAD_STEPS: int = MIN_DURATION_STEPS

#: Side of a KPIECE / EST projection cell over torso xy (maze units). A quarter of a 4-unit maze
#: cell: a motion of at most 12 steps moves the ant under one unit, so a cell holds the ends of a
#: few motions, and a corridor is four cells wide, enough for the planners' coverage grid to tell
#: its middle from its walls. OMPL's own default (a twentieth of each maze extent) would give cells
#: of 1.2 to 5 units across the 15 scenarios, coarser than the corridors' free width on the largest.
PROJECTION_CELL: float = 1.0

#: Bounds of every non-xy dimension of the state space (time, joint angles, velocities, solver warm
#: start, flags). They never bind: OMPL only needs finite bounds to accept the start state and to
#: draw (unused) uniform samples; accelerations in the warm start stay far below 1e12.
INTEGRATION_BOUND: float = 1e12

#: OMPL's own default goal bias of its control RRT, KPIECE1 and EST (the only value ompl 2.0.1 lets
#: KPIECE1 and EST run at); also the ``rrt`` agent's DGB.
OMPL_GOAL_BIAS: float = 0.05

#: Agent suffix -> ``ompl.control`` class for the planners that construct with ompl 2.0.1.
PLANNERS: dict[str, str] = {"rrt": "RRT", "kpiece": "KPIECE1", "est": "EST", "syclop-rrt": "SyclopRRT",
                            "syclop-est": "SyclopEST"}
#: The planners that construct with a decomposition of the workspace (Syclop, see the module docstring).
SYCLOP = ("SyclopRRT", "SyclopEST")
#: Syclop decompositions: ``"cells"`` (one region per maze cell, walls excluded from the leads: needs a
#: wheel whose ``GridDecomposition.project`` override reaches C++), ``"single"`` (one region over the
#: maze: what ompl 2.0.1 runs correctly), ``"auto"`` (cells where the wheel allows it, else single).
DECOMPOSITIONS = ("auto", "cells", "single")
#: Regions per maze cell along each axis of the ``"cells"`` decomposition: 1, a region is a maze cell
#: (4 units). Syclop's lead is then the maze's own cell path; finer regions would only lengthen the
#: lead, while Syclop's coverage grid (128 cells per side of the decomposition) already resolves
#: positions inside a cell.
SYCLOP_CELL_SPLIT: int = 1
#: Planners of ``ompl.control`` that exist in the bindings but cannot be constructed (see the module docstring).
UNREACHABLE: dict[str, str] = {"sst": "SST", "pdst": "PDST"}
#: Planners whose goal bias the 2.0.1 bindings let us set.
GOAL_BIAS_SETTABLE = ("RRT",)
#: What ompl 2.0.1 does with a Python ``GridDecomposition.project`` (measured by :func:`syclop_projection_reaches_cpp`).
SYCLOP_PROJECTION_DEFECT = (
    "ompl 2.0.1's GridDecomposition trampoline hands project() a Python list copied from the C++ coordinate "
    "vector and never copies it back (writing into the list or returning coordinates is lost), so C++ locates "
    "every state at coordinate (0, 0): one region for all states, for Syclop's lead, region selection and "
    "coverage alike")

# Layout of the ``mujoco`` subspace's two trailing flags.
_FLAGS = 2
_VERDICT, _LATCH = -2, -1


class OMPLUnavailable(ProposerUnavailable, ImportError):
    """OMPL's Python bindings are not installed (or not the version these peers need)."""


def import_ompl():
    """``(ompl.base, ompl.control, ompl.util)``, or :class:`OMPLUnavailable` naming the extra to install."""
    try:
        from ompl import base as ob
        from ompl import control as oc
        from ompl import util as ou
    except ImportError as err:
        raise OMPLUnavailable(f"the OMPL peers need OMPL's Python bindings, which are not installed here ({err}); "
                              f"install them with: pip install 'ditree-gym[ompl]' (ompl=={OMPL_VERSION})") from None
    return ob, oc, ou


def _callable(module, wrapper: str, fn):
    """``fn`` as the bindings take it where OMPL wants a ``std::function``: ompl 1.7.0's Boost.Python bindings
    take only their wrapper type (``module.<wrapper>``, e.g. ``ompl.control.StatePropagatorFn``), 2.0.1's
    nanobind bindings have no such type and take the Python callable itself. Keyed on what the installed
    bindings define, so a wheel is run by what it binds, whatever its version string says."""
    wrap = getattr(module, wrapper, None)
    return fn if wrap is None else wrap(fn)


def ompl_version() -> str | None:
    """The installed ``ompl`` distribution's version, or None."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("ompl")
    except PackageNotFoundError:
        return None


def planner_class_name(planner: str) -> str:
    """The ``ompl.control`` class for ``planner`` (``"rrt"``, ``"kpiece"``, ``"est"`` or the class name itself).

    Unknown names raise a KeyError listing the known ones; SST and PDST a ValueError saying why
    they are left out.
    """
    if not isinstance(planner, str):
        raise TypeError(f"an OMPL planner is named by a string, one of {', '.join(PLANNERS)}; got {planner!r}")
    key = planner.lower()
    by_class = {v.lower(): v for v in PLANNERS.values()}
    if key in PLANNERS:
        return PLANNERS[key]
    if key in by_class:
        return by_class[key]
    if key in UNREACHABLE or key in (v.lower() for v in UNREACHABLE.values()):
        cls = UNREACHABLE.get(key, planner.upper())
        raise ValueError(f"OMPL planner {cls} cannot be constructed from ompl {OMPL_VERSION}'s Python bindings (the "
                         f"class is bound without a constructor); known planners: {', '.join(PLANNERS)}")
    raise KeyError(f"unknown OMPL planner {planner!r}; known: {', '.join(PLANNERS)} "
                   f"(ompl.control {', '.join(PLANNERS.values())}); {', '.join(UNREACHABLE.values())} are not reachable "
                   f"with ompl {OMPL_VERSION}")


def probe_planners() -> dict[str, str]:
    """Which ``ompl.control`` planners construct here: ``{class name: "ok" or the error}`` (needs ompl)."""
    ob, oc, ou = import_ompl()
    space = ob.RealVectorStateSpace(1)
    bounds = ob.RealVectorBounds(1)
    bounds.setLow(-1.0)
    bounds.setHigh(1.0)
    space.setBounds(bounds)
    cspace = oc.RealVectorControlSpace(space, 1)
    cspace.setBounds(bounds)
    si = oc.SpaceInformation(space, cspace)
    out = {}
    for cls in list(PLANNERS.values()) + list(UNREACHABLE.values()):
        try:
            if cls in SYCLOP:
                getattr(oc, cls)(si, _single_region(ob, oc, ((-1.0,), (1.0,))))
            else:
                getattr(oc, cls)(si)
            out[cls] = "ok"
        except Exception as err:  # noqa: BLE001 - the probe reports whatever the bindings say
            out[cls] = f"{type(err).__name__}: {err}"
    return out


def _single_region(ob, oc, box):
    """A one-region ``GridDecomposition`` over ``box`` ((lo...), (hi...)) whose ``project`` writes the
    state's first coordinates (in vain with ompl 2.0.1) and whose ``sampleFullState`` draws a uniform state."""
    dim = len(box[0])
    bounds = ob.RealVectorBounds(dim)
    for d in range(dim):
        bounds.setLow(d, float(box[0][d]))
        bounds.setHigh(d, float(box[1][d]))

    class OneRegion(oc.GridDecomposition):
        def project(self, state, coord):
            for d in range(dim):
                coord[d] = state[d]

        def sampleFullState(self, sampler, coord, state):
            sampler.sampleUniform(state)

    return OneRegion(1, dim, bounds)


_PROJECTION_PROBE: dict = {}


def syclop_projection_reaches_cpp() -> bool:
    """Whether a Python ``GridDecomposition.project`` override decides where C++ locates a state (needs ompl).

    A 2-region decomposition of [0, 2] whose ``project`` writes the state's coordinate: a state at 1.5
    must be located in region 1. ompl 2.0.1 locates it in region 0 (see :data:`SYCLOP_PROJECTION_DEFECT`).
    """
    if "ok" not in _PROJECTION_PROBE:
        ob, oc, ou = import_ompl()
        bounds = ob.RealVectorBounds(1)
        bounds.setLow(0.0)
        bounds.setHigh(2.0)

        class Probe(oc.GridDecomposition):
            def project(self, state, coord):
                coord[0] = state[0]
                return [state[0]]

            def sampleFullState(self, sampler, coord, state):
                sampler.sampleUniform(state)

        space = ob.RealVectorStateSpace(1)
        space.setBounds(bounds)
        state = space.allocState()
        state[0] = 1.5
        _PROJECTION_PROBE["ok"] = Probe(2, 1, bounds).locateRegion(state) == 1
    return _PROJECTION_PROBE["ok"]


def resolve_decomposition(decomposition: str) -> str:
    """``"cells"`` or ``"single"`` for ``decomposition`` (one of :data:`DECOMPOSITIONS`) on the installed wheel.

    ``"auto"`` is ``"cells"`` where the wheel passes a Python projection to C++, else ``"single"``;
    ``"cells"`` on a wheel that does not (ompl 2.0.1) is a ValueError saying why.
    """
    if decomposition not in DECOMPOSITIONS:
        raise ValueError(f"a Syclop decomposition is one of {', '.join(DECOMPOSITIONS)}, got {decomposition!r}")
    if decomposition == "single":
        return "single"
    works = syclop_projection_reaches_cpp()
    if decomposition == "cells" and not works:
        raise ValueError(f"Syclop's maze-cell decomposition cannot be used with this ompl ({ompl_version()}): "
                         f"{SYCLOP_PROJECTION_DEFECT}; use decomposition='single' (or 'auto')")
    return "cells" if works else "single"


def check_ompl_seed(seed) -> int:
    """``seed`` as an int OMPL's RNG accepts (1 to 2**32 - 1: 0 is ignored by ``RNG.setSeed``), or a ValueError."""
    seed = check_seed(seed)
    if not 1 <= seed < 2**32:
        raise ValueError(f"OMPL's RNG takes seeds from 1 to 2**32 - 1 (it ignores 0), got {seed}")
    return seed


def ompl_budget(budget=None, iterations=None) -> Budget:
    """A :class:`Budget` OMPL can run under (seconds on the wall or CPU clock and/or iterations), or an error naming the problem."""
    if budget is not None and (isinstance(budget, bool) or not isinstance(budget, (Budget, int, float, np.integer, np.floating))):
        raise TypeError(f"an OMPL budget is a Budget or a number of seconds, got {type(budget).__name__} {budget!r}")
    return Budget.of(budget, iterations)


@contextlib.contextmanager
def _ompl_log(ou, level):
    """OMPL's log level set to ``level`` for the block (its Info lines would go to stdout, which the CLI prints JSON on)."""
    previous = ou.getLogLevel()
    ou.setLogLevel(level)
    try:
        yield
    finally:
        ou.setLogLevel(previous)


class _SyclopGrid:
    """Syclop's decomposition of one scenario's workspace (torso xy, maze units, world), as plain data.

    ``"cells"``: a ``GridDecomposition`` needs one number of regions per axis, so it covers the
    square ``[lo, lo + n s]^2`` from the lower-left corner of the maze's free box, n the larger of
    its sides in cells, with ``SYCLOP_CELL_SPLIT`` regions per cell and axis; region ``ix L + iy``
    holds ``x`` in column ``ix`` and ``y`` in row ``iy`` from the bottom, the number C++ gives it
    (``GridDecomposition::coordToRegion`` runs the last axis fastest; measured with ompl 1.7.0). ``blocked``
    marks regions in a wall cell or outside the map. ``"single"``: one region over the free box,
    widened to hold the origin, where ompl 2.0.1 locates every state.
    """

    def __init__(self, scenario: Scenario, kind: str):
        if kind not in ("cells", "single"):
            raise ValueError(f"_SyclopGrid: kind is 'cells' or 'single', got {kind!r}")
        maze = scenario.maze
        self.kind = kind
        box_lo, box_hi = maze.bounds
        if kind == "single":
            self.length = 1
            self.lo = np.minimum(box_lo, -1e-6)  # coordinate (0, 0) strictly inside (ompl 2.0.1 locates states there)
            self.hi = np.maximum(box_hi, 1e-6)
            self.cell = float(np.max(self.hi - self.lo))
            self.blocked = (False,)
        else:
            n = int(round(float(np.max(box_hi - box_lo)) / maze.scale))
            self.length = n * SYCLOP_CELL_SPLIT
            self.cell = maze.scale / SYCLOP_CELL_SPLIT
            self.lo = np.asarray(box_lo, dtype=float)
            self.hi = self.lo + n * maze.scale
            centres = np.array([[self.lo[0] + (ix + 0.5) * self.cell, self.lo[1] + (iy + 0.5) * self.cell]
                                for ix in range(self.length) for iy in range(self.length)])
            cells = maze.xy_to_cell(centres)
            self.blocked = tuple(bool(maze.is_wall_cell(c)) for c in cells)
        x0, y0, inv, last = float(self.lo[0]), float(self.lo[1]), 1.0 / self.cell, self.length - 1
        length = self.length

        def region_of(x: float, y: float) -> int:
            ix = min(max(int(math.floor((x - x0) * inv)), 0), last)
            iy = min(max(int(math.floor((y - y0) * inv)), 0), last)
            return ix * length + iy

        self.region_of = region_of

    @property
    def regions(self) -> int:
        return self.length * self.length

    def info(self) -> dict:
        """What makes this decomposition (for a result's ``proposer_identity``)."""
        out = {"kind": self.kind, "regions_per_side": self.length, "region_side": self.cell,
               "low": [float(v) for v in self.lo], "high": [float(v) for v in self.hi]}
        if self.kind == "cells":
            out["wall_regions"] = int(sum(self.blocked))
        return out

    def make(self, ob, oc):
        """The ``ompl.control.GridDecomposition`` (a Python subclass holding plain data only, see _ControlProblem)."""
        bounds = ob.RealVectorBounds(2)
        for d in range(2):
            bounds.setLow(d, float(self.lo[d]))
            bounds.setHigh(d, float(self.hi[d]))
        cells = self.kind == "cells"

        class MazeDecomposition(oc.GridDecomposition):
            samples = 0  # sampleFullState calls (SyclopRRT's targets)

            def project(self, state, coord):
                # Torso xy. With ompl 2.0.1 the written coordinates never reach C++ (SYCLOP_PROJECTION_DEFECT).
                s = state[0]
                coord[0], coord[1] = s[0], s[1]

            def sampleFullState(self, sampler, coord, state):
                # A target only, as RRT's random samples: a uniform state of the whole space (the mujoco
                # subspace drawn and never used, its flags "valid, not latched"), its xy put at ``coord``,
                # a point OMPL drew in the region. One region: the uniform xy is already in it.
                self.samples += 1
                sampler.sampleUniform(state)
                if cells:
                    s = state[0]
                    s[0], s[1] = coord[0], coord[1]

        return MazeDecomposition(self.length, 2, bounds)


class _ControlProblem:
    """The OMPL spaces, propagator, validity checker, goal and projection of one robot in one scenario
    (one planning run), all built from the live :class:`~ditree_gym.robots.base.Robot`: its state
    layout and workspace xy, action bounds and step, :meth:`~ditree_gym.robots.base.Robot.propagate`
    (sub-step validity included), goal test and success radius. Nothing here knows the Ant.

    A robot's xy must be two entries of its state (``robot.layout.xy``, as for the Ant's torso): they
    are the ``xy`` subspace, every other entry the weight-0 ``mujoco`` subspace (module docstring).
    """

    def __init__(self, robot: Robot, ob, oc, decomposition: str | None = None):
        """``decomposition``: None (no Syclop), ``"cells"`` or ``"single"`` (see :func:`resolve_decomposition`)."""
        self.robot, self.scenario = robot, robot.scenario
        self._index_state()
        self.grid = _SyclopGrid(self.scenario, decomposition) if decomposition is not None else None
        # OMPL's objects are made in this order (state space, control space, projection, space
        # information, goal, decomposition); the order is part of what a seed fixes.
        self.space = self._state_space(ob)
        self.cspace = self._control_space(ob, oc)
        self.projection = self._projection(ob)
        self.si = self._space_information(ob, oc)
        self.goal_region = self._goal(ob)
        self.decomposition = self.grid.make(ob, oc) if self.grid is not None else None
        # calls: env steps served to OMPL; simulated_steps: env steps the physics ran (look-ahead
        # thrown away included); lookaheads / first_step_failures: chunks simulated / those whose
        # first step collided or flipped.
        self.calls = self.simulated_steps = self.lookaheads = self.first_step_failures = 0
        self.t_physics = 0.0
        # (state bytes, action bytes) -> (next state, verdict, in goal region) for the steps simulated ahead.
        self._ahead: dict = {}

    # ----- set-up, step by step ----------------------------------------------------------------------
    # No callback that OMPL's C++ objects hold may reference this problem: such a reference runs from
    # Python through C++ (a std::function, a trampoline's shared_ptr) back to Python, where the garbage
    # collector cannot see it, so the cycle (problem -> si -> propagator -> problem) was never freed and
    # nanobind listed every object in it as "leaked" at interpreter exit. The goal, validity test and
    # projection below close over plain numbers only; the propagator reaches the problem through a weak
    # reference. The problem, its spaces and the planner are then freed by reference counting as soon
    # as OMPLPlanner.plan returns.

    def _index_state(self) -> None:
        """Where a state's xy and the rest sit: ``xy_index`` (2,), ``rest_index``, ``n_rest`` (rest and flags)."""
        layout = self.robot.layout
        self.size = layout.size
        self.xy_index = np.asarray(layout.xy(np.arange(layout.size)), dtype=np.int64)
        xy = set(self.xy_index.tolist())
        self.rest_index = np.array([i for i in range(layout.size) if i not in xy])
        self.n_rest = len(self.rest_index) + _FLAGS
        self.verdict_index, self.latch_index = self.n_rest + _VERDICT, self.n_rest + _LATCH

    def _state_space(self, ob):
        """The compound space: ``xy`` bounded by the maze (the Syclop grid's square for ``"cells"``), weight
        1; the rest of the state and the two flags, weight 0 (module docstring)."""
        space = ob.CompoundStateSpace()
        xy = ob.RealVectorStateSpace(2)
        lo, hi = self.scenario.maze.bounds
        if self.grid is not None and self.grid.kind == "cells":
            lo, hi = self.grid.lo, self.grid.hi  # the grid's square: its padding must be sampled too (docstring)
        b = ob.RealVectorBounds(2)
        for d in range(2):
            b.setLow(d, float(lo[d]))
            b.setHigh(d, float(hi[d]))
        xy.setBounds(b)
        rest = ob.RealVectorStateSpace(self.n_rest)
        rb = ob.RealVectorBounds(self.n_rest)
        rb.setLow(-INTEGRATION_BOUND)
        rb.setHigh(INTEGRATION_BOUND)
        for flag in (_VERDICT, _LATCH):
            # [0, 0]: a state OMPL samples (EST's valid-state sampler draws its expansion targets)
            # carries "valid, no goal"; only the propagator writes other values (see _validity_checker).
            rb.setLow(self.n_rest + flag, 0.0)
            rb.setHigh(self.n_rest + flag, 0.0)
        rest.setBounds(rb)
        space.addSubspace(xy, 1.0)
        space.addSubspace(rest, 0.0)
        return space

    def _control_space(self, ob, oc):
        """The robot's actions in its bounds (OMPL samples them uniformly)."""
        robot = self.robot
        cspace = oc.RealVectorControlSpace(self.space, robot.action_dim)
        cb = ob.RealVectorBounds(robot.action_dim)
        for d in range(robot.action_dim):
            cb.setLow(d, float(robot.action_low[d]))
            cb.setHigh(d, float(robot.action_high[d]))
        cspace.setBounds(cb)
        return cspace

    def _projection(self, ob):
        """The xy projection KPIECE and EST grid (registered as the space's default)."""

        class XYProjection(ob.ProjectionEvaluator):
            def getDimension(self):
                return 2

            def project(self, state, projection):
                s = state[0]
                projection[0] = s[0]
                projection[1] = s[1]

        projection = XYProjection(self.space)
        self.space.registerDefaultProjection(projection)
        return projection

    def _space_information(self, ob, oc):
        """The control space information: the propagator, the validity checker, one env step per
        propagation step, the controls' durations."""
        si = oc.SpaceInformation(self.space, self.cspace)
        si.setStatePropagator(_callable(oc, "StatePropagatorFn", self._propagator()))
        si.setStateValidityChecker(_callable(ob, "StateValidityCheckerFn", self._validity_checker()))
        si.setPropagationStepSize(self.robot.control_dt)
        si.setMinMaxControlDuration(MIN_DURATION_STEPS, MAX_DURATION_STEPS)
        si.setup()
        return si

    def _propagator(self):
        weak_self = weakref.ref(self)

        def propagate(state, control, duration, result) -> None:
            weak_self()._propagate(state, control, duration, result)

        return propagate

    def _validity_checker(self):
        """The verdict of every physics sub-step of the step that produced a state (the propagator's).

        States OMPL samples itself carry VALID (their flag's bounds are [0, 0]): they are only targets
        to steer toward (RRT's and EST's samples), never tree states, which all come from the
        propagator. Judging them by their xy disk too would cost a wall query per step.
        """
        verdict_index = self.verdict_index
        if self.grid is None or self.grid.kind != "cells":

            def is_valid(state) -> bool:
                return state[1][verdict_index] == VALID

            return is_valid
        blocked, region_of = self.grid.blocked, self.grid.region_of

        def is_valid_in_cells(state) -> bool:  # Syclop's: walls also mark a state invalid
            # A state whose xy is in a wall cell (or the padding) is invalid. Propagated states never are
            # (the robot's disk would have collided first), so this changes no verdict of a tree state;
            # it makes Syclop's free-volume estimate, which tests OMPL's uniform samples with this
            # checker, give wall regions no free volume (module docstring).
            if state[1][verdict_index] != VALID:
                return False
            s = state[0]
            return not blocked[region_of(s[0], s[1])]

        return is_valid_in_cells

    def _goal(self, ob):
        """The success disk around the goal point (Syclop's can be sampled), its threshold the robot's
        success radius; a latched state (its motion passed through the disk) satisfies it."""
        goal = self.goal = (float(self.scenario.goal_xy[0]), float(self.scenario.goal_xy[1]))
        latch_index = self.latch_index

        class SuccessDisk(ob.GoalRegion):
            def distanceGoal(self, state):
                if state[1][latch_index] > 0.5:
                    return 0.0  # the motion passed through the disk (the goal latch)
                s = state[0]
                return math.hypot(s[0] - goal[0], s[1] - goal[1])

        class SampleableSuccessDisk(ob.GoalSampleableRegion):
            # Syclop's: it locates the goal region from one goal sample (the goal point, the rest zero,
            # "valid, not latched"); the test of a state is SuccessDisk's.
            def distanceGoal(self, state):
                if state[1][latch_index] > 0.5:
                    return 0.0
                s = state[0]
                return math.hypot(s[0] - goal[0], s[1] - goal[1])

            def sampleGoal(self, state):
                state[0][0], state[0][1] = goal
                rest = state[1]
                for i in range(latch_index + 1):
                    rest[i] = 0.0

            def maxSampleCount(self):
                return 1

        region = (SampleableSuccessDisk if self.grid is not None else SuccessDisk)(self.si)
        region.setThreshold(self.robot.success_radius)
        return region

    # ----- state conversion ----------------------------------------------------------------------
    def read(self, state) -> tuple[np.ndarray, int, bool]:
        """``(robot state (S,), verdict, goal latch)`` of an OMPL state."""
        snap = np.empty(self.size)
        s0, s1 = state[0], state[1]
        snap[self.xy_index[0]], snap[self.xy_index[1]] = s0[0], s0[1]
        n = self.n_rest
        snap[self.rest_index] = [s1[i] for i in range(n - _FLAGS)]
        return snap, int(s1[n + _VERDICT]), bool(s1[n + _LATCH] > 0.5)

    def write(self, state, snapshot: np.ndarray, verdict: int, latch: bool) -> None:
        s0, s1 = state[0], state[1]
        s0[0], s0[1] = float(snapshot[self.xy_index[0]]), float(snapshot[self.xy_index[1]])
        for i, v in enumerate(snapshot[self.rest_index].tolist()):
            s1[i] = v
        n = self.n_rest
        s1[n + _VERDICT] = float(verdict)
        s1[n + _LATCH] = 1.0 if latch else 0.0

    def start_state(self, snapshot: np.ndarray):
        st = self.space.allocState()
        self.write(st, snapshot, VALID, bool(self.robot.at_goal(self.robot.xy(snapshot))))
        return st

    # ----- OMPL callbacks --------------------------------------------------------------------------
    def _propagate(self, state, control, duration, result) -> None:
        t0 = time.perf_counter()
        snap, _, latch = self.read(state)
        steps = max(1, int(round(duration / self.robot.control_dt)))  # OMPL passes one propagation step (one env step)
        action = np.array([control[i] for i in range(self.robot.action_dim)])
        for _ in range(steps):
            key = (snap.tobytes(), action.tobytes())
            if key not in self._ahead:
                self._simulate_ahead(snap, action)
            snap, verdict, in_goal = self._ahead[key]
            latch = latch or in_goal
            if verdict != VALID:
                break
        self.write(result, snap, verdict, latch)
        self.calls += 1
        self.t_physics += time.perf_counter() - t0

    def _simulate_ahead(self, snap: np.ndarray, action: np.ndarray) -> None:
        """Hold ``action`` for ``LOOKAHEAD_STEPS`` steps from ``snap`` through the robot's ``propagate`` (sub-step
        validity included) and keep each step's outcome, keyed by the state it starts from."""
        robot = self.robot
        prop = robot.propagate(snap, np.tile(action, (LOOKAHEAD_STEPS, 1)), stop_at_goal=False)
        code = {"collision": COLLISION, "flip": FLIP}.get(prop.status, VALID)
        in_goal = robot.at_goal(robot.xy(prop.snapshots))
        a = action.tobytes()
        self._ahead = {}
        before = snap
        for i, after in enumerate(prop.snapshots):
            verdict = code if i == prop.event_step else VALID
            self._ahead[(before.tobytes(), a)] = (after, verdict, bool(in_goal[i]) and verdict == VALID)
            before = after
        self.simulated_steps += prop.simulated
        self.lookaheads += 1
        self.first_step_failures += int(prop.event_step == 0 and code != VALID)


class OMPLPlanner:
    """One OMPL control planner on one scenario (see the module docstring).

    Arguments: ``problem`` (a scenario name, a :class:`Scenario` or a live
    :class:`~ditree_gym.robots.base.Robot` of one scenario), ``planner`` (``"rrt"``, ``"kpiece"``,
    ``"est"``, ``"syclop-rrt"``, ``"syclop-est"``), ``seed`` (1 to 2**32 - 1), ``goal_bias`` (in
    [0, 1]; RRT only, the others run at OMPL's 0.05), ``record`` (extra entries for the result's
    ``params``, e.g. the agent), ``decomposition`` (Syclop only: one of :data:`DECOMPOSITIONS`,
    resolved when planning, see :func:`resolve_decomposition`), ``robot`` (which robot a scenario is
    planned for: a :class:`~ditree_gym.robots.base.RobotSpec`, a name or its identity dict; None: the
    Ant; with a live Robot as ``problem``, None or its own spec). The planner's ``robot`` is the live
    robot, ``scenario`` its scenario; ``params`` record the robot's entries
    (:meth:`Robot.record <ditree_gym.robots.base.Robot.record>`: for the Ant ``env_revision`` and ``mujoco``).
    """

    def __init__(self, problem: "Robot | Scenario | str", planner: str = "rrt", *, seed: int = 42,
                 goal_bias: float = OMPL_GOAL_BIAS, record: dict | None = None, decomposition: str = "auto",
                 robot: "RobotSpec | str | dict | None" = None):
        self.robot = as_robot(problem, robot)
        self.scenario = self.robot.scenario
        self.planner = planner_class_name(planner)
        self.seed = check_ompl_seed(seed)
        self.goal_bias = check_goal_bias(self.planner, goal_bias)
        self.record = dict(record or {})
        if decomposition not in DECOMPOSITIONS:
            raise ValueError(f"a Syclop decomposition is one of {', '.join(DECOMPOSITIONS)}, got {decomposition!r}")
        if self.planner not in SYCLOP and decomposition != "auto":
            raise ValueError(f"OMPL {self.planner} takes no decomposition (only {', '.join(SYCLOP)} do), got {decomposition!r}")
        self.decomposition = decomposition

    def identity(self) -> dict:
        """The ``proposer_identity`` of this planner's results: what, besides seed and budget, makes its runs."""
        # The installed wheel's version: its bindings decide what runs (Syclop's decomposition with 1.7.0, one
        # region with 2.0.1), so runs under two wheels are two runs. Without ompl nothing plans here.
        out = {"name": "ompl", "planner": self.planner, "ompl": ompl_version() or OMPL_VERSION,
               "min_duration_steps": MIN_DURATION_STEPS,
               "max_duration_steps": MAX_DURATION_STEPS, "projection_cell": PROJECTION_CELL,
               "metric": "torso xy (full integration state held, weight 0)"}
        if self.planner in SYCLOP:
            # Resolved here (it needs ompl): "auto" on another wheel may be another decomposition, another run.
            try:
                out["decomposition"] = _SyclopGrid(self.scenario, resolve_decomposition(self.decomposition)).info()
            except OMPLUnavailable:  # nothing can plan here; the identity says what was asked for
                out["decomposition"] = {"requested": self.decomposition}
        return out

    def params(self, budget: Budget) -> dict:
        return dict(self.record, scenario=self.scenario.name, seed=self.seed, dgb=self.goal_bias, rs=None,
                    proposer=f"ompl-{self.planner}", ompl_planner=self.planner,
                    **budget.record(),
                    edge_steps=MAX_DURATION_STEPS, batch=1, min_duration_steps=MIN_DURATION_STEPS,
                    **self.robot.record(), problem=self.scenario.identity(), proposer_identity=self.identity())

    def plan(self, budget: "Budget | float | None" = None, iterations: int | None = None) -> PlanResult:
        """Run the planner until it solves the problem or the budget is spent; return the replay-checked result."""
        budget = ompl_budget(budget, iterations)
        ob, oc, ou = import_ompl()
        meter = budget.start()

        with _ompl_log(ou, ou.LOG_WARN):
            with _ompl_log(ou, ou.LOG_NONE):
                # Reseeds OMPL's seed generator; the generators of this run are all created below. OMPL
                # logs an error when generators existed before (earlier runs in this process), although
                # the new seed does take effect for every generator made afterwards (tested).
                ou.RNG.setSeed(self.seed)
            syclop = self.planner in SYCLOP
            prob = _ControlProblem(self.robot, ob, oc, resolve_decomposition(self.decomposition) if syclop else None)
            root = self.robot.start_state()
            pdef = ob.ProblemDefinition(prob.si)
            pdef.addStartState(prob.start_state(root))
            pdef.setGoal(prob.goal_region)
            planner = getattr(oc, self.planner)(prob.si, prob.decomposition) if syclop else getattr(oc, self.planner)(prob.si)
            if self.planner in GOAL_BIAS_SETTABLE:
                planner.setGoalBias(self.goal_bias)
            planner.setProblemDefinition(pdef)
            planner.setup()
            # After setup: the planner's configuration step sizes the projection's cells first.
            for d in range(2):
                prob.projection.setCellSizes(d, PROJECTION_CELL)

            counter = {"iterations": 0, "reason": None}

            def terminate() -> bool:
                if meter.out_of_iterations(counter["iterations"]):
                    counter["reason"] = "iterations"
                    return True
                if meter.out_of_time():
                    counter["reason"] = "time"
                    return True
                counter["iterations"] += 1
                return False

            t_solve = meter.elapsed()
            condition = ob.PlannerTerminationCondition(_callable(ob, "PlannerTerminationConditionFn", terminate))
            status = planner.solve(condition)
            t_end_solve, cpu_end_solve = meter.elapsed(), meter.cpu()
            exact = bool(pdef.hasExactSolution())
            path = pdef.getSolutionPath() if pdef.hasSolution() else None
            controls, durations, boundary = self._path_arrays(prob, path)
            tree_xy, tree_parent = self._tree(prob, planner, ob, ou)

        t_solution = t_end_solve if exact else None
        actions = np.repeat(controls, durations, axis=0) if len(controls) else np.empty((0, self.robot.action_dim))
        ends = np.cumsum(durations).astype(np.int64)

        t2 = time.perf_counter()
        check = self._verify(actions, ends, boundary, exact, root)
        t_replay = time.perf_counter() - t2
        rep = check["replay"]
        success = exact and check["ok"]
        if not check["ok"]:
            result_status = "replay_mismatch"
            warnings.warn(f"{self.scenario.name}, OMPL {self.planner} seed {self.seed}: {check['why']}; reported as "
                          f"status 'replay_mismatch', not as a success", stacklevel=2)
        elif exact:
            result_status = "goal"
        else:
            result_status = counter["reason"] or f"ompl:{status}"

        wall = meter.elapsed()
        search = t_end_solve - t_solve
        edge_xy = tree_xy[1:].astype(np.float32) if len(tree_xy) else np.empty((0, 2), np.float32)
        offsets = np.concatenate([[0, 0], np.arange(1, len(tree_xy))]).astype(np.int64) if len(tree_xy) else np.zeros(1, np.int64)
        return PlanResult(
            success=bool(success), status=result_status, snapshots=rep.snapshots, actions=rep.actions,
            length=path_length(rep.xy), wall_time=wall, time_to_solution=t_solution if success else None,
            iterations=int(counter["iterations"]), tree_size=int(len(tree_xy)),
            time_breakdown={"planner": max(0.0, search - prob.t_physics), "physics": prob.t_physics, "replay": t_replay,
                            "rest": max(0.0, wall - search - t_replay)},
            params=self.params(budget),
            stats={"ompl_status": str(status), "ompl_exact": exact, "propagations": prob.calls,
                   "env_steps": prob.calls, "simulated_steps": prob.simulated_steps, "lookaheads": prob.lookaheads,
                   "first_step_failures": prob.first_step_failures, "path_controls": int(len(controls)),
                   "path_steps": int(ends[-1]) if len(ends) else 0, "replay_status": rep.status,
                   "replay_max_diff": check["max_diff"], "cpu_time": meter.cpu(), "time_polls": meter.time_polls,
                   "cpu_time_to_solution": cpu_end_solve if success else None,
                   "search_time": search,
                   **({"syclop_decomposition": prob.grid.kind, "syclop_regions": prob.grid.regions,
                       "syclop_targets": int(prob.decomposition.samples)} if prob.grid is not None else {})},
            replay_identical=check["identical"],
            tree_xy=tree_xy.astype(np.float32), tree_parent=tree_parent, tree_edge_xy=edge_xy, tree_edge_offsets=offsets,
        )

    # ----- helpers -----------------------------------------------------------------------------------
    @staticmethod
    def _path_arrays(prob: _ControlProblem, path):
        """``(controls (n, A), durations (n,) env steps, boundary states (n + 1, S))`` of an OMPL PathControl."""
        a_dim, dt = prob.robot.action_dim, prob.robot.control_dt
        if path is None:
            return np.empty((0, a_dim)), np.empty(0, np.int64), np.empty((0, prob.size))
        n = path.getControlCount()
        controls = np.array([[path.getControl(i)[j] for j in range(a_dim)] for i in range(n)]).reshape(n, a_dim)
        durations = np.array([int(round(path.getControlDuration(i) / dt)) for i in range(n)], dtype=np.int64)
        boundary = np.array([prob.read(path.getState(i))[0] for i in range(path.getStateCount())]).reshape(-1, prob.size)
        return controls, durations, boundary

    @staticmethod
    def _tree(prob: _ControlProblem, planner, ob, ou) -> tuple[np.ndarray, np.ndarray]:
        """Tree node xy (N, 2) and parents (N,), the root first (parent -1), from OMPL's planner data.

        OMPL keeps a motion's end state only, so the figures draw each edge straight from its parent.
        """
        vector = getattr(ou, "vectorUint", None)  # ompl 1.7.0's bindings fill one passed in; 2.0.1's return a list

        def edges(v):
            if vector is None:
                return data.getEdges(v)
            out = vector()
            data.getEdges(v, out)
            return list(out)

        data = ob.PlannerData(prob.si)
        planner.getPlannerData(data)
        n = data.numVertices()
        if n == 0:
            return np.empty((0, 2)), np.empty(0, np.int32)
        roots = [data.getStartIndex(i) for i in range(data.numStartVertices())] or [0]
        order, parent_of, seen = [], {}, set()
        for r in roots:
            stack = [r]
            parent_of[r] = -1
            while stack:
                v = stack.pop()
                if v in seen:
                    continue
                seen.add(v)
                order.append(v)
                for child in edges(v):
                    if child not in seen:
                        parent_of[child] = v
                        stack.append(child)
        position = {v: i for i, v in enumerate(order)}
        xy = np.empty((len(order), 2))
        for i, v in enumerate(order):
            s = data.getVertex(v).getState()[0]
            xy[i] = s[0], s[1]
        parent = np.array([position.get(parent_of[v], -1) if parent_of[v] >= 0 else -1 for v in order], dtype=np.int32)
        return xy, parent

    def _verify(self, actions: np.ndarray, ends: np.ndarray, boundary: np.ndarray, exact: bool, root: np.ndarray) -> dict:
        """Replay ``actions`` from the start in a fresh environment (the robot's replay); compare with OMPL's states.

        ``boundary`` (n + 1, S): OMPL's states at the start and after each control, ``ends`` (n,) their
        step indices. An exact solution must replay to the goal (at or before its last step, where
        the goal latch was set), an approximate one without any event; every boundary state the
        replay reaches must equal OMPL's (bit for bit, or within ``REPLAY_ATOL``).
        """
        rep = self.robot.replay(actions)
        expected = "goal" if exact else "running"
        out = {"replay": rep, "identical": None, "max_diff": None, "ok": False, "why": ""}
        if len(boundary) and not np.array_equal(boundary[0], root):
            out["why"] = "OMPL's path does not start at the scenario's start state"
            return out
        reached = np.concatenate([[0], ends])[: len(boundary)]
        reached = reached[reached < len(rep.snapshots)]
        got, want = rep.snapshots[reached], boundary[: len(reached)]
        diff = float(np.max(np.abs(got - want), initial=0.0))
        out["max_diff"] = diff
        out["identical"] = bool(np.array_equal(got, want))
        if rep.status != expected:
            out["why"] = f"OMPL's {'solution' if exact else 'path'} replays with status {rep.status!r}, expected {expected!r}"
        elif exact and len(ends) and len(rep.snapshots) - 1 <= (ends[-2] if len(ends) > 1 else 0):
            out["why"] = "the replay reached the goal before OMPL's last control (the goal latch was set earlier)"
        elif diff > REPLAY_ATOL:
            out["why"] = f"replayed states differ from OMPL's by up to {diff:g}"
        else:
            out["ok"] = True
        return out


def check_goal_bias(planner_cls: str, goal_bias) -> float:
    """``goal_bias`` in [0, 1] when ``planner_cls`` can take it (ompl 2.0.1: RRT any, KPIECE1 / EST only 0.05)."""
    value = check_unit_interval("goal bias (DGB)", goal_bias)
    if planner_cls not in GOAL_BIAS_SETTABLE and value != OMPL_GOAL_BIAS:
        raise ValueError(f"OMPL {planner_cls}'s goal bias cannot be set through ompl {OMPL_VERSION}'s Python bindings; "
                         f"it runs at OMPL's default {OMPL_GOAL_BIAS} (got dgb={goal_bias!r})")
    return value


__all__ = ["DECOMPOSITIONS", "SYCLOP", "SYCLOP_CELL_SPLIT", "SYCLOP_PROJECTION_DEFECT", "resolve_decomposition",
           "syclop_projection_reaches_cpp", "GOAL_BIAS_SETTABLE", "INTEGRATION_BOUND", "LOOKAHEAD_STEPS", "MAX_DURATION_STEPS", "MIN_DURATION_STEPS",
           "OMPL_GOAL_BIAS", "OMPL_VERSION", "OMPLPlanner", "OMPLUnavailable", "PLANNERS", "PROJECTION_CELL", "UNREACHABLE",
           "check_goal_bias", "check_ompl_seed", "import_ompl", "ompl_budget", "ompl_version", "planner_class_name", "probe_planners"]

"""The action-proposer protocol: the seam between the RRT and whatever proposes an edge's controls.

The planner asks a proposer for action chunks, one row per edge being grown, and executes the
first ``action_horizon`` actions of each chunk through the true dynamics before asking again with
the new state. Two proposers satisfy the protocol:

* :class:`UniformControlProposer`: the classical kinodynamic RRT's control sampler (uniform random
  controls held piecewise-constant), the peer DiTree is compared with;
* ``ditree_gym.sampler.FlowProposer``: DiTree's learned flow-matching sampler, constructed with its
  refinement strength ``rs`` (lambda); ``"flow"`` evaluates it in portable numerics (the default),
  ``"flow-torch"`` as the float32 torch network (fast on some CPUs, but its bits follow the CPU),
  ``"flow-f32"`` in the cheaper portable numerics ``"portable-f32"`` (exact float32 products).

Agents do not hold proposers but *proposer factories*, ``make_proposer(rs) -> ActionProposer``,
because a pool agent needs one proposer per RS value. :func:`proposer_factory` resolves the names
``"uniform"`` and ``"flow"`` (the default); :func:`register_proposer` adds others.

All randomness of a proposer must come from the ``rng`` argument of :meth:`ActionProposer.propose`,
so that a planner seed determines a run completely.
"""

from __future__ import annotations

import copy
import functools
import math
from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np

from ditree_gym.planners.params import EDGE_STEPS, UNIFORM_HOLD_STEPS
from ditree_gym.sampler.query import ProposalQuery

#: Learned sampler name on the command line and in presets: the shipped flow model in portable
#: numerics (the same trajectory from a seed on every machine).
FLOW = "flow"
#: The same model in its float32 torch form, whose kernels follow the CPU: what every result
#: committed before the portable path was planned with (their identity has no ``numerics`` entry).
FLOW_TORCH = "flow-torch"
#: The same model in the opt-in ``portable-f32`` numerics (exact float32 products of 8-bit weights):
#: as portable as ``flow``, cheaper per call, with trajectories (and an identity) of its own.
FLOW_F32 = "flow-f32"
UNIFORM = "uniform"
DEFAULT_PROPOSER = FLOW


@runtime_checkable
class ActionProposer(Protocol):
    """Proposes action chunks for a batch of edges.

    ``history``: H, how many states of history it wants in a query (the flow sampler: 3);
    ``chunk``: actions per proposal (64); ``action_horizon``: how many of them the planner executes
    before querying again (the flow sampler: 2; at most ``chunk``).
    """

    history: int
    chunk: int
    action_horizon: int

    def propose(self, query: ProposalQuery, rng: np.random.Generator) -> np.ndarray:
        """(B, chunk, A) actions in the query's action bounds (``query.action_low`` / ``action_high``;
        None: [-1, 1]); the planner clips to the robot's bounds."""
        ...


class ProposerUnavailable(RuntimeError):
    """A named proposer that cannot be built here (e.g. the learned sampler is not installed)."""


def proposer_name(proposer) -> str:
    """The name a result records for ``proposer``: its ``name`` attribute, else its class name."""
    return str(getattr(proposer, "name", type(proposer).__name__))


def proposer_identity(proposer) -> dict:
    """What a saved result records to say which proposer made it: the proposer's ``identity``
    (a method or a dict: name, settings, the hash of a learned checkpoint), else just its name.

    Resume matches on it, so a result planned with another checkpoint is never reused; a proposer
    that gives no identity is matched by name alone.
    """
    ident = getattr(proposer, "identity", None)
    if callable(ident):
        ident = ident()
    if isinstance(ident, dict):
        return dict(ident)
    return {"name": proposer_name(proposer)}


def check_proposer(proposer) -> None:
    """Raise ``TypeError``/``ValueError`` naming what is wrong with a would-be :class:`ActionProposer`."""
    if not isinstance(proposer, ActionProposer):
        raise TypeError(f"{type(proposer).__name__} is not an ActionProposer: it needs attributes history, chunk, "
                        f"action_horizon and a method propose(query, rng)")
    for label in ("history", "chunk", "action_horizon"):
        value = getattr(proposer, label)
        if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
            raise ValueError(f"proposer {proposer_name(proposer)}: {label} must be a positive integer, got {value!r}")
    if proposer.action_horizon > proposer.chunk:
        raise ValueError(f"proposer {proposer_name(proposer)}: action_horizon {proposer.action_horizon} exceeds its "
                         f"chunk {proposer.chunk}")


class UniformControlProposer:
    """The classical kinodynamic RRT's control sampler, OMPL-style, for any robot.

    Each proposal is a fresh chunk of ``chunk`` actions made of controls drawn uniformly in the
    query's action bounds (``query.action_low`` / ``action_high``: the robot's, e.g. the car's
    [-10, 10] x [-2, 2]; None or the Ant's ``[-1, 1]^8``: drawn as ``rng.uniform(-1, 1)``, the
    expression every committed result used) and each held constant for ``hold_steps`` env steps (piecewise-constant controls,
    as OMPL's control planners propagate a sampled control for a duration). It ignores the query
    (the target, history and map): in kinodynamic RRT the target only chooses the node to grow from.
    With ``action_horizon == chunk`` (the default) the planner queries it once per edge.
    See ``planners/params.py`` (``UNIFORM_HOLD_STEPS``) for the choice of the hold.
    """

    name = UNIFORM
    history = 1

    def __init__(self, chunk: int = EDGE_STEPS, hold_steps: int = UNIFORM_HOLD_STEPS, action_horizon: int | None = None):
        for label, value in (("chunk", chunk), ("hold_steps", hold_steps)):
            if int(value) != value or value < 1:
                raise ValueError(f"{label} must be a positive integer, got {value!r}")
        self.chunk = int(chunk)
        self.hold_steps = int(hold_steps)
        self.action_horizon = self.chunk if action_horizon is None else int(action_horizon)
        check_proposer(self)

    def identity(self) -> dict:
        return {"name": self.name, "chunk": self.chunk, "hold_steps": self.hold_steps, "action_horizon": self.action_horizon}

    def propose(self, query: ProposalQuery, rng: np.random.Generator) -> np.ndarray:
        segments = math.ceil(self.chunk / self.hold_steps)
        size = (len(query), segments, query.action_dim)
        low, high = query.action_low, query.action_high
        if low is None or high is None or (np.all(np.asarray(low) == -1.0) and np.all(np.asarray(high) == 1.0)):
            # The Ant's bounds (or none given): the expression every committed result was drawn with.
            controls = rng.uniform(-1.0, 1.0, size=size)
        else:  # another robot's bounds: uniform over its own box, one draw per entry as above
            controls = rng.uniform(np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64), size=size)
        return np.repeat(controls, self.hold_steps, axis=1)[:, : self.chunk]

    def __repr__(self) -> str:
        return f"UniformControlProposer(chunk={self.chunk}, hold_steps={self.hold_steps}, action_horizon={self.action_horizon})"


ProposerFactory = Callable[[float], ActionProposer]


def with_euler_steps(proposer: ActionProposer, steps: int) -> ActionProposer:
    """``proposer`` integrating its flow with ``steps`` Euler steps: a copy whose identity records them.

    A proposer without a flow to integrate (no ``steps`` attribute: uniform controls) is returned as
    it is. A flow proposer whose identity does not record its Euler steps is refused (ValueError):
    results made with the copy must not be taken for the original's.
    """
    if not hasattr(proposer, "steps"):
        return proposer
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ValueError(f"Euler steps must be a positive integer, got {steps!r}")
    ident = getattr(proposer, "identity", None)
    if not (isinstance(ident, dict) and "euler_steps" in ident):
        raise ValueError(f"proposer {proposer_name(proposer)}: its identity does not record its Euler steps, so a copy "
                         f"with {steps} steps could not be told apart from it")
    copy_ = copy.copy(proposer)
    copy_.steps = int(steps)
    copy_.identity = dict(ident, euler_steps=int(steps))
    return copy_


def with_action_horizon(proposer: ActionProposer, horizon: int) -> ActionProposer:
    """``proposer`` with the planner executing ``horizon`` actions of each chunk before its next query:
    a copy whose identity records ``action_horizon``.

    ``horizon`` is an integer in ``[1, proposer.chunk]``, else a ValueError naming it. A horizon equal
    to the proposer's own returns the proposer as it is, so a run that asks for its own horizon keeps
    the identity (and the results) it always had.
    """
    chunk = int(proposer.chunk)
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or not 1 <= horizon <= chunk:
        raise ValueError(f"proposer {proposer_name(proposer)}: action_horizon must be an integer from 1 to its chunk "
                         f"{chunk} (actions executed of each predicted chunk), got {horizon!r}")
    if int(horizon) == int(proposer.action_horizon):
        return proposer
    copy_ = copy.copy(proposer)
    copy_.action_horizon = int(horizon)
    copy_.identity = dict(proposer_identity(proposer), action_horizon=int(horizon))
    return copy_


def _uniform_factory(rs: float) -> ActionProposer:
    del rs  # no warm start to refine: the classical peer has no RS
    return UniformControlProposer()


@functools.lru_cache(maxsize=None)
def _asset_hash(path: str) -> str:
    from ditree_gym._io import sha256_file

    return sha256_file(path)[:16]


def shipped_flow_identity(rs: float, steps: int, numerics: str = "torch", folder=None) -> dict:
    """Identity of the sampler shipped in ``folder`` (default: the Ant's) at ``rs``: hashes of its
    checkpoint (and, below RS 1, of the warm start's ``steering.npz`` where it has one: the Ant's,
    which then shapes every chunk), its Euler steps and RS, and for portable numerics their revision
    (torch numerics add nothing: the identity results always had)."""
    from pathlib import Path

    from ditree_gym.sampler.sampler import ASSET_DIR, numerics_identity

    folder = ASSET_DIR if folder is None else Path(folder)
    ident = {"name": FLOW, "checkpoint": _asset_hash(str(folder / "flow.pt")), "rs": float(rs), "euler_steps": int(steps)}
    if rs < 1.0 and (folder / "steering.npz").is_file():
        ident["steering"] = _asset_hash(str(folder / "steering.npz"))
    ident.update(numerics_identity(numerics))
    return ident


def sampler_folder(robot=None):
    """The folder of ``robot``'s shipped flow sampler (a :class:`~ditree_gym.robots.base.RobotSpec`, a
    name, or None: the Ant's, ``assets/sampler``); a ProposerUnavailable when the robot ships none."""
    from ditree_gym.robots.base import robot_spec
    from ditree_gym.sampler.sampler import ASSET_DIR

    spec = robot_spec(robot)
    if spec.sampler is None:
        raise ProposerUnavailable(f"robot {spec.name!r} ships no flow sampler (RobotSpec.sampler is None); plan it "
                                  f"with the classical proposer (proposer='uniform') or register one of its own")
    return ASSET_DIR.parent / spec.sampler_folder


def _flow_factory(rs: float, numerics: str = "portable", robot=None) -> ActionProposer:
    """The learned sampler of ``robot`` (None: the Ant), ``ditree_gym.sampler.FlowProposer(rs=rs,
    numerics=numerics)`` with the robot's shipped checkpoint (:func:`sampler_folder`)."""
    from ditree_gym.sampler import FlowProposer
    from ditree_gym.sampler.proposer import shipped_sampler
    from ditree_gym.sampler.sampler import check_refinement

    check_refinement(rs)  # a bad RS is the caller's error, named before any file is read
    folder = sampler_folder(robot)
    try:
        sampler = shipped_sampler(None if robot is None or folder.name == "sampler" else str(folder))
        proposer = FlowProposer(rs=rs, sampler=sampler, numerics=numerics)
        proposer.identity = shipped_flow_identity(proposer.rs, proposer.steps, proposer.numerics,
                                                  None if folder.name == "sampler" else folder)
    except ValueError:
        raise  # a bad argument (e.g. RS outside [0, 1]) is the caller's error, not a missing sampler
    except Exception as err:
        raise ProposerUnavailable(f"the learned sampler could not be loaded ({type(err).__name__}: {err}); plan with "
                                  f"the classical proposer instead (--proposer uniform / proposer='uniform')") from err
    return proposer


def _robot_aware(factory):
    factory.robot_aware = True  # build_proposer passes the run's robot
    return factory


_FACTORIES: dict[str, ProposerFactory] = {UNIFORM: _uniform_factory, FLOW: _robot_aware(functools.partial(_flow_factory)),
                                          FLOW_TORCH: _robot_aware(functools.partial(_flow_factory, numerics="torch")),
                                          FLOW_F32: _robot_aware(functools.partial(_flow_factory, numerics="portable-f32"))}


def build_proposer(factory: ProposerFactory, rs: float, robot=None) -> ActionProposer:
    """``factory(rs)``, or ``factory(rs, robot=robot)`` for a factory marked ``robot_aware`` (the
    learned samplers', which load the robot's own checkpoint): the proposer of a run of ``robot``."""
    if getattr(factory, "robot_aware", False):
        return factory(rs, robot=robot)
    return factory(rs)


def register_proposer(name: str, factory: ProposerFactory) -> None:
    """Make ``factory(rs) -> ActionProposer`` available under ``name`` (replacing one of that name)."""
    if not callable(factory):
        raise TypeError(f"a proposer factory must be callable as factory(rs), got {type(factory).__name__}")
    _FACTORIES[str(name)] = factory


def proposer_names() -> list[str]:
    return sorted(_FACTORIES)


def proposer_factory(proposer: "str | ProposerFactory" = DEFAULT_PROPOSER) -> tuple[str, ProposerFactory]:
    """``(name, factory)`` for a proposer name (``"flow"``, ``"uniform"``, registered ones) or a factory.

    A factory passed in is named after its ``name`` attribute or its ``__name__``.
    """
    if isinstance(proposer, str):
        if proposer not in _FACTORIES:
            raise KeyError(f"unknown proposer {proposer!r}; known: {', '.join(proposer_names())}")
        return proposer, _FACTORIES[proposer]
    if not callable(proposer):
        raise TypeError(f"proposer must be a name ({', '.join(proposer_names())}) or a factory rs -> ActionProposer, "
                        f"got {type(proposer).__name__}")
    return str(getattr(proposer, "name", getattr(proposer, "__name__", type(proposer).__name__))), proposer

"""The input of H-Graph hybridization: a pool of candidate trajectories, whoever planned them.

A candidate is any object with

* ``actions``: (T, A) the actions executed, in order, from the start (the Ant: 8 torques);
* ``snapshots``: (T + 1, S) the robot's state after each action, the start state first (the Ant:
  ``mjSTATE_INTEGRATION`` vectors, see :mod:`ditree_gym.envs.dynamics`);
* ``xy``: (T + 1, 2) the workspace positions of those states (the Ant: torso xy), maze units, world;
* ``success``: whether the trajectory reached the goal without collision;
* optionally ``label`` (a string naming it, e.g. ``"seed=42 dgb=0.85"``).

The planners' results provide these attributes; :class:`PoolTrajectory` is the module's own small
implementation (tests, pools read from disk). The H-Graph never asks where a candidate came from.

Pools are cleaned by :func:`prepare_pool`: unsuccessful candidates are dropped (and listed, with the
reason, in the result), so are candidates marked successful whose last state is not in the goal
region of the robot's scenario. An empty pool, or one with nothing successful left, raises
:class:`PoolError`, as does malformed data (wrong shapes, NaN, candidates that do not share the
start state).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Protocol, runtime_checkable

import numpy as np

from ditree_gym import store
from ditree_gym._io import is_temp_file, write_json
from ditree_gym.envs.dynamics import snapshot_xy
from ditree_gym.hybrid.params import START_TOLERANCE
from ditree_gym.metrics import path_length
from ditree_gym.robots.base import robot_spec


class PoolError(ValueError):
    """A pool that cannot be hybridized: empty, nothing successful, or malformed candidates."""


@runtime_checkable
class CandidateLike(Protocol):
    """What the H-Graph needs of a candidate (see the module docstring)."""

    actions: Any
    snapshots: Any
    xy: Any
    success: bool


@dataclass
class PoolTrajectory:
    """One candidate trajectory of a pool, held in memory or read from files. ``xy`` defaults to the
    Ant's torso xy of ``snapshots`` (another robot's candidates give their own).

    For purely geometric use (:func:`ditree_gym.hybrid.hybridize_xy`) only ``xy`` matters; the
    kinodynamic path needs ``actions`` and ``snapshots``.
    """

    actions: np.ndarray
    snapshots: np.ndarray
    xy: np.ndarray | None = None
    success: bool = True
    label: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        self.actions = np.asarray(self.actions, dtype=np.float64)
        self.snapshots = np.asarray(self.snapshots, dtype=np.float64)
        self.xy = snapshot_xy(self.snapshots).copy() if self.xy is None else np.asarray(self.xy, dtype=np.float64)

    @property
    def length(self) -> float:
        """Sum of xy distances between consecutive states, maze units (the paper's length)."""
        return path_length(self.xy)

    def __len__(self) -> int:
        return len(self.actions)

    # ----- files ----------------------------------------------------------------------------
    def save(self, path) -> Path:
        """Write ``<path>.npz`` (actions, snapshots, xy) and the ``<path>.json`` sidecar, atomically, as a
        pair (:func:`ditree_gym.store.write`, the project's one writer; the sidecar's arrays record
        holds the npz's SHA-256 and shapes). ``path`` may carry either suffix or none; returns the json path.
        """
        return store.write(path, {"actions": self.actions, "snapshots": self.snapshots, "xy": self.xy}, {
            "kind": "ditree_gym.hybrid.PoolTrajectory", "label": self.label, "success": bool(self.success),
            "steps": int(len(self.actions)), "length": float(self.length), "arrays": {}, "meta": self.meta})[1]

    @classmethod
    def load(cls, path) -> "PoolTrajectory":
        """Read a candidate written by :meth:`save` (or any npz with ``actions`` and ``snapshots``):
        :meth:`from_saved` of the pair :func:`ditree_gym.store.read` verified; :class:`PoolError`
        naming the file for a missing, truncated, mixed or malformed one."""
        return cls.from_saved(store.read(path, "candidate", PoolError, bare=True))

    @classmethod
    def from_saved(cls, saved: store.Saved) -> "PoolTrajectory":
        """The candidate of a pair the store read (its arrays the recorded ones where a sidecar records them).

        The json sidecar is optional: without it the label is the file stem and the candidate is
        taken as successful (:func:`prepare_pool` still checks that it ends at the goal). A sidecar
        that is there must be intact: an object with a bool ``success`` (both this class and the
        planners write one), ``label`` a string and ``meta`` / ``params`` objects where present.
        Files written before the class was renamed say ``"kind": "ditree_gym.hybrid.Candidate"``; the
        kind is not read back, so they load alike.
        """
        side = saved.stem.json
        info = {"success": True} if saved.sidecar is None else saved.sidecar
        if "success" not in info:
            raise PoolError(f"{side}: damaged candidate sidecar, it has no 'success' key")
        if not isinstance(info["success"], bool):
            raise PoolError(f"{side}: damaged candidate sidecar, 'success' must be true or false, got {info['success']!r}")
        label = info.get("label", saved.stem.name)
        if not isinstance(label, str):
            raise PoolError(f"{side}: damaged candidate sidecar, 'label' must be a string, got {label!r}")
        for key in ("meta", "params"):
            if key in info and not isinstance(info[key], dict):
                raise PoolError(f"{side}: damaged candidate sidecar, {key!r} must be an object, got {info[key]!r}")
        arrays = float_arrays(saved, ("actions", "snapshots"), ("xy",), PoolError)
        meta = info.get("meta") or ({"params": info["params"]} if "params" in info else {})  # a planner's sidecar
        saved.check_content(PoolError)
        return cls(arrays["actions"], arrays["snapshots"], arrays.get("xy"), info["success"], label, dict(meta))


def float_arrays(saved: store.Saved, required: Iterable[str], optional: Iterable[str],
                 error: type[ValueError]) -> dict:
    """The arrays ``required`` (and those of ``optional`` it holds) of a product the store read, as
    2-D float64 arrays; else ``error`` naming the file."""
    required, optional = tuple(required), tuple(optional)
    raw = saved.require(required, error)
    arrays = {}
    for k in required + tuple(k for k in optional if k in raw):
        v = raw[k]
        if v.ndim != 2 or not (np.issubdtype(v.dtype, np.integer) or np.issubdtype(v.dtype, np.floating)):
            raise error(f"{saved.stem.npz}: {k} must be a 2-D array of real numbers, got {v.dtype} of shape {v.shape}")
        arrays[k] = v.astype(np.float64)
    return arrays


def save_pool(folder, candidates: Iterable, meta: dict | None = None) -> Path:
    """Write each candidate as ``folder/candidate_<i>.npz`` + ``.json`` and a ``folder/pool.json`` index."""
    folder = Path(folder)
    names = []
    for i, c in enumerate(candidates):
        cand = as_candidate(c, i)
        cand.save(folder / f"candidate_{i:03d}")
        names.append(f"candidate_{i:03d}")
    return write_json(folder / "pool.json", {"kind": "ditree_gym.hybrid.pool", "candidates": names, "meta": meta or {}})


def load_trajectories(folder) -> list[PoolTrajectory]:
    """The candidate trajectories of a pool folder, in order.

    Those listed in ``pool.json`` (written by :func:`save_pool`), else those of a planner study's
    ``summary.json`` (its ``results[*].label``), else every ``*.npz`` whose sidecar is not a saved
    hybridization result. Each candidate is read by :meth:`PoolTrajectory.load`.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise PoolError(f"pool folder not found: {folder}")
    index, summary = folder / "pool.json", folder / "summary.json"
    if index.is_file():
        names = store.read_json(index, "pool index", PoolError).get("candidates", [])
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise PoolError(f"{index}: damaged pool index, 'candidates' must be a list of names, got {names!r}")
        source = index
    elif summary.is_file() and "results" in (meta := store.read_json(summary, "study summary", PoolError)):
        results = meta["results"]
        if not isinstance(results, list) or not all(isinstance(r, dict) and isinstance(r.get("label"), str) for r in results):
            raise PoolError(f"{summary}: damaged study summary, 'results' must be a list of objects with a 'label'")
        names, source = [r["label"] for r in results], summary
    else:
        # Hidden .<stem>.XXXX.npz files are temporaries of a killed atomic write, never candidates.
        names = [p.stem for p in sorted(folder.glob("*.npz"))  # p ends in .npz
                 if not is_temp_file(p) and not _is_hybrid_result(p.with_suffix(".json"))]
        source = None
    if not names:
        raise PoolError(f"pool folder {folder} holds no candidates (*.npz)")
    if source is not None:
        # An index names files of this folder; a path in it would read candidates from elsewhere.
        bad = [n for n in names if Path(n).name != n or n in ("", ".", "..") or is_temp_file(n)]
        if bad:
            raise PoolError(f"{source}: candidate names must be file names in {folder}, got {bad}")
    return [PoolTrajectory.load(folder / n) for n in names]


def _is_hybrid_result(sidecar: Path) -> bool:
    try:
        return store.read_json(sidecar, "sidecar").get("format") == "ditree_gym.hybrid.HybridResult"
    except ValueError:
        return False


# ----- validation ------------------------------------------------------------------------------

def _label(obj, index: int) -> str:
    label = getattr(obj, "label", None)
    return str(label) if label not in (None, "") else f"candidate {index}"


def as_candidate(obj, index: int = 0, geometric: bool = False, robot=None) -> PoolTrajectory:
    """Check a :class:`CandidateLike` and convert it to a :class:`PoolTrajectory` (arrays as float64).

    ``robot``: whose trajectory it must be, a live :class:`~ditree_gym.robots.base.Robot` or a
    :class:`~ditree_gym.robots.base.RobotSpec` (default: the Ant): ``actions`` (T, A) and
    ``snapshots`` (T + 1, S) of its sizes, ``xy`` its workspace positions of those states.
    ``geometric``: only ``xy`` is required and checked (``success`` defaults to True), and a bare
    (T + 1, 2) array is accepted as an xy-only candidate (no actions: (T, 0); no states: (T + 1, 0)).
    """
    label = _label(obj, index)
    if geometric and not hasattr(obj, "xy"):
        obj = _XYOnly(np.asarray(obj, dtype=np.float64))
    elif not all(hasattr(obj, name) for name in ("actions", "snapshots", "xy")):
        raise PoolError(f"{label}: not a candidate (needs actions, snapshots, xy and success attributes), "
                        f"got {type(obj).__name__}")
    xy = np.asarray(obj.xy, dtype=np.float64)
    if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) < 2:
        raise PoolError(f"{label}: xy must have shape (T + 1, 2) with T >= 1, got {xy.shape}")
    if not np.all(np.isfinite(xy)):
        raise PoolError(f"{label}: xy contains NaN or inf")
    success = bool(getattr(obj, "success", True))
    meta = dict(getattr(obj, "meta", None) or {})
    if geometric:
        return PoolTrajectory(np.zeros((len(xy) - 1, 0)), np.zeros((len(xy), 0)), xy, success, label, meta)
    actions = np.asarray(obj.actions, dtype=np.float64)
    snapshots = np.asarray(obj.snapshots, dtype=np.float64)
    robot = robot_spec() if robot is None else robot
    dim, layout = robot.action_dim, robot.layout
    if actions.ndim != 2 or actions.shape[1] != dim:
        raise PoolError(f"{label}: actions must have shape (T, {dim}), got {actions.shape}")
    if snapshots.shape != (len(actions) + 1, layout.size):
        raise PoolError(f"{label}: snapshots must have shape (T + 1, {layout.size}) = ({len(actions) + 1}, "
                        f"{layout.size}) for {len(actions)} actions, got {snapshots.shape}")
    if xy.shape != (len(actions) + 1, 2):
        raise PoolError(f"{label}: xy must have shape ({len(actions) + 1}, 2), got {xy.shape}")
    if not (np.all(np.isfinite(actions)) and np.all(np.isfinite(snapshots))):
        raise PoolError(f"{label}: actions or snapshots contain NaN or inf")
    if not np.allclose(xy, layout.xy(snapshots), atol=1e-9):
        raise PoolError(f"{label}: xy is not the workspace xy of its snapshots")
    return PoolTrajectory(actions, snapshots, xy, success, label, meta)


@dataclass
class _XYOnly:
    xy: np.ndarray


@dataclass
class PreparedPool:
    """A cleaned pool: the successful ``candidates`` and what was ``dropped`` (label, reason)."""

    candidates: list[PoolTrajectory]
    dropped: list[tuple[str, str]]
    n_input: int

    @property
    def lengths(self) -> np.ndarray:
        return np.array([c.length for c in self.candidates])

    @property
    def best_index(self) -> int:
        return int(np.argmin(self.lengths))

    @property
    def best(self) -> PoolTrajectory:
        return self.candidates[self.best_index]


def prepare_pool(pool, robot=None, geometric: bool = False) -> PreparedPool:
    """Validate and clean a pool (a sequence of :class:`CandidateLike`).

    Drops candidates with ``success`` False (without checking their data) and, when ``robot`` (the
    live :class:`~ditree_gym.robots.base.Robot` of the scenario) is given, candidates whose last
    state is not in its goal region. Raises :class:`PoolError` for an empty pool, a pool without any
    successful candidate, malformed candidates (:func:`as_candidate`, of ``robot``'s sizes; without
    one, the Ant's), or (kinodynamic use) candidates that do not share the start state (qpos and
    qvel within ``START_TOLERANCE``).
    """
    if pool is None:
        raise PoolError("the pool is None: hybridization needs a sequence of candidates")
    items = list(pool)
    if not items:
        raise PoolError("the pool is empty: hybridization needs at least one successful candidate")
    kept, dropped = [], []
    for i, obj in enumerate(items):
        if not bool(getattr(obj, "success", True)):  # dropped unread: a failed run's data is never used
            dropped.append((_label(obj, i), "not successful"))
            continue
        cand = as_candidate(obj, i, geometric=geometric, robot=robot)
        if robot is not None and not bool(robot.at_goal(cand.xy[-1])):
            d = float(np.linalg.norm(cand.xy[-1] - robot.scenario.goal_xy))
            dropped.append((cand.label, f"marked successful but its last state is {d:.2f} units from the goal "
                                        f"(success radius {robot.success_radius})"))
            continue
        kept.append(cand)
    if not kept:
        reasons = "; ".join(f"{label}: {why}" for label, why in dropped)
        raise PoolError(f"no successful candidate in a pool of {len(items)} ({reasons})")
    if not geometric:
        layout = (robot_spec() if robot is None else robot).layout
        ref = kept[0].snapshots[0]
        for c in kept[1:]:
            s = c.snapshots[0]
            gap = max(np.abs(s[layout.qpos] - ref[layout.qpos]).max(), np.abs(s[layout.qvel] - ref[layout.qvel]).max())
            if gap > START_TOLERANCE:
                raise PoolError(f"{c.label} starts from a different state than {kept[0].label} (max qpos/qvel "
                                f"difference {gap:.3g}): all candidates of a pool must start from the same state")
    return PreparedPool(kept, dropped, len(items))

"""Planning results and their files: arrays in an ``.npz``, everything else in a JSON sidecar.

``result.save("runs/x/seed42-dgb0.85-rs1")`` writes ``seed42-dgb0.85-rs1.npz`` and
``seed42-dgb0.85-rs1.json`` as a pair (:func:`ditree_gym.store.write`, the one writer: both to
temporaries, then renamed, the JSON last), so its presence marks a complete result and a save that
fails (a full disk) leaves the previous pair as it was; a lone ``.npz`` is named as an interrupted
save. The sidecar records the SHA-256 and the shapes of its arrays and the SHA-256 of its own
content, so a pair mixed by an interrupted save over an older result (one run's sidecar, another's
arrays), a truncated or edited ``.npz``, an edited or damaged sidecar (its content checksum
``null`` included) and a summary that its arrays contradict (a length that is not the executed xy's,
a success that did not end in the goal region, states or actions of NaN or inf) are each refused
with a :class:`ResultLoadError` naming the file, never loaded as a result. Reading is the store's
(:func:`ditree_gym.store.read`: each file read and hashed once); :meth:`PlanResult.from_saved` adds
what a plan's numbers mean.

What a saved run *is* lives in its ``params``: :data:`IDENTITY_KEYS` (the problem's fingerprint
and env revision, the proposer's identity with the sampler checkpoint's hash, seed, DGB, RS,
budget, edge length, batch). A study reuses a saved run only when each of them is equal
(:func:`identity_mismatch`; the one reuse rule, :func:`ditree_gym.store.reuse`, with ``exact=2``); the agent that asked for it is not part of it, so the factorial study
and its seed-only / DGB-only ablation share candidates.

``save(stem, compact=True)`` keeps only the actions (no states, no xy, no tree: a long RS-0.25 run
of 10,000 steps is 300 KB even so): what a committed study result holds. Loading it replays the
actions from the start in a fresh environment, which rebuilds the states bit for bit and
re-checks the result: a compact result whose replay does not end as saved, with the saved length
and number of steps, is refused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ditree_gym import store
from ditree_gym._io import exact_float32, json_safe
from ditree_gym.metrics import path_length
from ditree_gym.robots.base import robot_spec
from ditree_gym.runner import Product
from ditree_gym.store import Saved, Stem

FORMAT_VERSION = 2

#: Array fields of a full :class:`PlanResult` file; a compact one holds ``actions`` (and, if written
#: before xy was dropped from compact files, ``xy``).
_ARRAYS = ("snapshots", "actions", "tree_xy", "tree_parent", "tree_edge_xy", "tree_edge_offsets")
_COMPACT_ARRAYS = ("actions",)
_SIDECAR_FIELDS = ("success", "status", "length", "steps", "wall_time", "time_to_solution", "iterations", "tree_size",
                   "time_breakdown", "params", "stats", "replay_identical", "arrays")

#: The entries of a run's ``params`` that say what the run is: equal keys, equal run (under an
#: iteration budget bit for bit; under a time budget the same run cut at the same wall-clock limit).
#: ``mujoco`` is the MuJoCo version: releases change the integrator's arithmetic, so a run planned
#: under another version is another run (and need not replay here); ``anytime`` is set only for
#: runs that went on past their first solution; ``planner_revision`` only from revision 2 on
#: (``planners/params.py``: a run without it, every committed one, is revision 1); ``guidance``
#: (the lead's parameters) only for guided runs (``KinodynamicRRT(guided=True)``); ``budget_polls``
#: only for a run planned again to a recorded cut (:func:`~ditree_gym.budget.reproduction_budget`).
IDENTITY_KEYS = ("problem", "proposer_identity", "seed", "dgb", "rs", "budget_seconds", "budget_iterations",
                 "budget_clock", "budget_polls", "edge_steps", "batch", "env_revision", "mujoco", "anytime", "planner_revision",
                 "guidance", "robot")


class ResultLoadError(ValueError):
    """A result file that is missing, damaged, of another format, or whose arrays are not its own."""


class OtherFormat(ResultLoadError):
    """A result written by another version of ditree-gym (another ``format_version``): not damaged, so
    a resume refuses it rather than planning over it."""


def identity_of(params: dict) -> dict:
    """The :data:`IDENTITY_KEYS` of a run's ``params``, normalised as JSON stores them (:func:`ditree_gym.store.plain`)."""
    return store.plain({k: params.get(k) for k in IDENTITY_KEYS})


def identity_mismatch(saved: dict, wanted: dict) -> dict:
    """``{key: (saved value, wanted value)}`` for every identity key on which two runs' params differ:
    the store's match (:func:`ditree_gym.store.mismatch`) of ``wanted``'s :data:`IDENTITY_KEYS`,
    each value compared whole (a key absent from both is equal)."""
    return store.mismatch(identity_of(wanted), saved, exact=True)


def clock_times(summary: dict, clock: str) -> tuple[float | None, float]:
    """``(time to solution, search seconds)`` on ``clock`` (``"wall"`` or ``"cpu"``) of a result's summary
    (:meth:`PlanResult.summary`, or a sidecar as saved); the time is None for a failure.

    Search seconds: the planning call less its replay check (on the CPU clock the replay's elapsed
    time is taken as its CPU time: it runs on one thread). A run saved without its CPU time to
    solution (before it was recorded) has no CPU time: a ValueError.
    """
    stats, success = summary.get("stats") or {}, bool(summary["success"])
    replay = (summary.get("time_breakdown") or {}).get("replay", 0.0)
    if clock == "wall":
        return summary["time_to_solution"], max(1e-9, summary["wall_time"] - replay)
    if "cpu_time" not in stats or (success and stats.get("cpu_time_to_solution") is None):
        raise ValueError("the run records no CPU time to solution")
    return (stats["cpu_time_to_solution"] if success else None), max(1e-9, stats["cpu_time"] - replay)


def describe_mismatch(differ: dict) -> str:
    """One line per differing key, the problem's fingerprint shortened."""
    def short(v):
        if isinstance(v, dict) and "fingerprint" in v:
            v = dict(v, fingerprint=str(v["fingerprint"])[:12])
        return repr(v)

    return "; ".join(f"{k}: saved {short(a)}, now {short(b)}" for k, (a, b) in differ.items())


def read_sidecar(stem) -> dict:
    """The sidecar of the result saved at ``stem``, its files verified (:func:`ditree_gym.store.read`)
    and its structure checked (:func:`checked_sidecar`); a ResultLoadError naming the file."""
    return checked_sidecar(store.read(stem, "result", ResultLoadError))


def checked_sidecar(saved: Saved) -> dict:
    """The sidecar of a result read by the store, after the structural checks of a result (format,
    fields, an arrays record with checksum and shapes, a summary consistent in itself); else
    ResultLoadError naming it."""
    js, meta = saved.stem.json, saved.sidecar
    if meta.get("format_version") != FORMAT_VERSION:
        raise OtherFormat(f"{js}: format_version {meta.get('format_version')!r}, this code reads {FORMAT_VERSION} "
                          f"(written by another version of ditree-gym): plan into another folder, or remove its two "
                          f"files to plan it here again")
    missing = [k for k in _SIDECAR_FIELDS if k not in meta]
    if missing:
        raise ResultLoadError(f"{js}: damaged result sidecar, missing {missing}")
    for key, kind in (("params", dict), ("arrays", dict), ("time_breakdown", dict), ("stats", dict)):
        if not isinstance(meta[key], kind):
            raise ResultLoadError(f"{js}: damaged result sidecar, {key!r} must be a JSON object, got {meta[key]!r}")
    arrays = meta["arrays"]
    if not (isinstance(arrays.get("sha256"), str) and isinstance(arrays.get("shapes"), dict)):
        raise ResultLoadError(f"{js}: damaged result sidecar, 'arrays' lacks the checksum and shapes of {saved.stem.npz.name}")
    _check_summary(js, meta)
    return meta


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _check_summary(js: Path, meta: dict) -> None:
    """The summary's own consistency: types, a success exactly when the status is ``"goal"``, a finite length."""
    bad = []
    if not isinstance(meta["success"], bool):
        bad.append(f"success {meta['success']!r} is not true or false")
    elif not isinstance(meta["status"], str) or meta["success"] != (meta["status"] == "goal"):
        bad.append(f"success {meta['success']!r} with status {meta['status']!r} (a success is exactly a run that "
                   f"ended at the goal)")
    length = meta["length"]
    if not (isinstance(length, (int, float)) and not isinstance(length, bool) and math.isfinite(length) and length >= 0):
        bad.append(f"length {length!r} is not a finite number of units")
    for key in ("steps", "iterations", "tree_size"):
        if not (_is_int(meta[key]) and meta[key] >= 0):
            bad.append(f"{key} {meta[key]!r} is not a count")
    if bad:
        raise ResultLoadError(f"{js}: its summary contradicts itself ({'; '.join(bad)}): not a valid result")


def _check_finite(npz: Path, arrays: dict) -> None:
    """A saved trajectory or tree holds numbers: a NaN or inf in any float array is refused."""
    bad = [k for k, v in arrays.items() if np.issubdtype(v.dtype, np.floating) and not np.all(np.isfinite(v))]
    if bad:
        raise ResultLoadError(f"{npz}: {', '.join(sorted(bad))} hold NaN or inf: not a valid result")


@dataclass
class PlanResult:
    """One planner run.

    Trajectory: ``snapshots`` (n + 1, S) the executed states from the start (the replayed states of
    a success, identical to the planner's), ``actions`` (n, 8); for a failure the path to the tree
    node nearest the goal. ``success``: the replay from the start in a fresh environment reached the
    goal; ``status``: ``"goal"``, ``"time"`` (wall-clock budget spent) or ``"iterations"``
    (iteration budget spent). ``length``: xy length of the executed states (maze units).

    Search: ``wall_time`` (s, the whole call including the replay check), ``time_to_solution`` (s,
    until the goal edge was found; None on failure), ``iterations`` (edges attempted),
    ``tree_size`` (nodes, root included), ``time_breakdown`` (``proposer``, ``physics``, ``replay``,
    ``rest`` seconds, summing to ``wall_time``), ``stats`` (counts: rounds, proposer calls, edges
    kept / collided / flipped, env steps simulated; ``cpu_time`` and ``cpu_time_to_solution``, the
    process's CPU seconds for the call and to the goal edge), ``params`` (what produced it: agent, scenario,
    seed, dgb, rs, proposer, budget, edge_steps, batch, ...).

    Tree (for figures): ``tree_xy`` (N, 2) node xy, ``tree_parent`` (N,) parent index (-1 at the
    root), ``tree_edge_xy`` (M, 2) every edge's states' xy concatenated, edge of node i at
    ``tree_edge_xy[tree_edge_offsets[i]:tree_edge_offsets[i + 1]]``; float32 to keep files small.
    """

    success: bool
    status: str
    snapshots: np.ndarray | None
    actions: np.ndarray
    length: float
    wall_time: float
    time_to_solution: float | None
    iterations: int
    tree_size: int
    time_breakdown: dict
    params: dict
    stats: dict = field(default_factory=dict)
    replay_identical: bool | None = None
    tree_xy: np.ndarray = field(default_factory=lambda: np.empty((0, 2), np.float32))
    tree_parent: np.ndarray = field(default_factory=lambda: np.empty(0, np.int32))
    tree_edge_xy: np.ndarray = field(default_factory=lambda: np.empty((0, 2), np.float32))
    tree_edge_offsets: np.ndarray = field(default_factory=lambda: np.zeros(1, np.int64))
    #: (n + 1, 2) executed xy as a compact file stored it; used only while ``snapshots`` is None.
    stored_xy: np.ndarray | None = field(default=None, repr=False)

    @property
    def robot(self):
        """The :class:`~ditree_gym.robots.base.RobotSpec` of the run (``params["robot"]``; none: the Ant)."""
        return robot_spec(self.params.get("robot"))

    @property
    def xy(self) -> np.ndarray:
        """(n + 1, 2) workspace position (the Ant: torso xy) of the executed states, maze units, world."""
        return self.stored_xy if self.snapshots is None else self.robot.layout.xy(self.snapshots)

    @property
    def steps(self) -> int:
        return len(self.actions)

    @property
    def label(self) -> str:
        return candidate_label(self.params)

    @property
    def identity(self) -> dict:
        """What this run is (see :data:`IDENTITY_KEYS`); two results with equal identities are the same run."""
        return identity_of(self.params)

    def clock_times(self, clock: str) -> tuple[float | None, float]:
        """``(time to solution, search seconds)`` on ``clock``: :func:`clock_times` of this result's summary."""
        return clock_times(self.summary(), clock)

    def edge_xy(self, node: int) -> np.ndarray:
        """(k, 2) xy of the states of the edge that created tree node ``node`` (empty for the root)."""
        o = self.tree_edge_offsets
        return self.tree_edge_xy[o[node] : o[node + 1]]

    def summary(self) -> dict:
        """The scalar fields, JSON-ready (what the sidecar and study tables hold)."""
        return {
            "success": bool(self.success), "status": self.status, "length": float(self.length), "steps": self.steps,
            "wall_time": float(self.wall_time),
            "time_to_solution": None if self.time_to_solution is None else float(self.time_to_solution),
            "iterations": int(self.iterations), "tree_size": int(self.tree_size),
            "time_breakdown": {k: float(v) for k, v in self.time_breakdown.items()},
            "stats": {k: (int(v) if isinstance(v, (int, np.integer)) else v) for k, v in self.stats.items()},
            "replay_identical": self.replay_identical, "params": json_safe(self.params),
        }

    # ----- files -------------------------------------------------------------------------------
    def product(self, compact: bool = False):
        """This result as a runner product (:class:`~ditree_gym.runner.Product`): its arrays and its sidecar.

        ``compact``: keep only ``actions``, in float32 when that is exact, as the learned sampler's
        are (a committed study result; :meth:`load` rebuilds the states and xy by replay); a
        failure keeps no trajectory at all, only its summary (loaded back with no actions and the
        start state). The writer (:func:`ditree_gym.store.write`) adds the npz's file name,
        SHA-256 and array shapes to the sidecar's ``arrays`` record. A worker returns this to
        the driver, which writes it: the same bytes as :meth:`save` in the worker.
        """
        omitted = compact and not self.success
        if omitted:
            # A failure's partial path (to the node nearest the goal) is never reported or fused, so
            # a compact file keeps only its summary: the study's four failed 500 s runs held 1.5 MB
            # of such paths, which would have taken results/ past its 20 MB.
            arrays = {"actions": np.zeros((0, self.robot.action_dim), dtype=np.float32)}
        elif compact:
            arrays = {"actions": exact_float32(np.asarray(self.actions, dtype=np.float64))}
        else:
            if self.snapshots is None:
                raise ValueError("this result was loaded without its snapshots; save it compact")
            arrays = {k: getattr(self, k) for k in _ARRAYS}
        record = {"compact": bool(compact)}
        if omitted:
            record["trajectory_omitted"] = True
        return Product(arrays, dict(self.summary(), format_version=FORMAT_VERSION, arrays=record))

    def save(self, stem, *, compact: bool = False) -> tuple[Path, Path]:
        """Write :meth:`product` (``compact``: see there) to ``stem.npz`` and ``stem.json`` as a pair,
        through the one writer (:func:`ditree_gym.store.write`); returns both paths."""
        return store.write(stem, *self.product(compact))

    @classmethod
    def load(cls, stem, *, scenario=None, replay: bool = True) -> "PlanResult":
        """Read ``stem.{npz,json}`` (:func:`ditree_gym.store.read`: each file read and hashed once) and
        check it (:meth:`from_saved`, whose arguments these are); a :class:`ResultLoadError` naming
        the file when it is damaged or mixed."""
        saved = store.read(stem, "result", ResultLoadError)
        return cls.from_saved(saved, scenario=scenario, replay=replay)

    @classmethod
    def from_saved(cls, saved: Saved, *, scenario=None, replay: bool = True) -> "PlanResult":
        """The result of a pair the store read and verified (:func:`ditree_gym.store.read` or
        :func:`~ditree_gym.store.reuse`: its arrays are the recorded ones), after a plan's own checks;
        a :class:`ResultLoadError` naming the file otherwise.

        ``replay`` (the default; what every table, figure and benchmark summary loads): the actions
        are replayed from the start of ``scenario`` (default: the registered scenario of its
        ``params``, whose fingerprint must match) in a fresh environment, and the result counts only
        if the replay ends as saved (at the goal for a success) with the saved steps, exactly the
        saved length, and the saved states bit for bit (a full file) or xy (older compact files
        that hold it); a compact file's snapshots are the replay's. Whatever the sidecar says, a
        success is then a path that reaches the goal and its length is the executed one.

        ``replay=False`` (resuming: is this run saved?): a sealed sidecar (its content checksum
        holds) is trusted for the numbers it records, without a replay; ``snapshots`` is then None
        for a compact file, and ``xy`` too unless the file holds it. Every load checks the rest
        before it returns: no array holds NaN or inf, a full file's length is its states' and a
        full success's last state is in ``scenario``'s goal region (a full success of an
        unregistered scenario needs ``scenario``), and an edited sidecar, or one whose checksum
        entry is null or removed, is refused (:func:`ditree_gym.store.read`). Only the migration
        that seals older files reads an unsealed one (``store.read(..., unsealed=True)``), with
        ``replay``: without it an unsealed result is refused.
        """
        stem, npz, js = saved.stem, saved.stem.npz, saved.stem.json
        meta = checked_sidecar(saved)
        record = saved.record
        compact = bool(record.get("compact", False))
        arrays = saved.require(_COMPACT_ARRAYS if compact else _ARRAYS, ResultLoadError)
        _check_finite(npz, arrays)
        steps = meta["steps"]
        omitted = compact and bool(record.get("trajectory_omitted", False))
        if omitted and meta["success"]:
            raise ResultLoadError(f"{js}: a success saved without its trajectory: not a valid result")
        robot = _saved_spec(js, meta)
        if arrays["actions"].shape != (0 if omitted else steps, robot.action_dim):
            raise ResultLoadError(f"{npz}: array shapes {record['shapes']} do not match the sidecar's {steps} steps "
                                  f"of {robot.action_dim} actions")
        fields = {k: meta[k] for k in ("success", "status", "length", "wall_time", "time_to_solution", "iterations",
                                       "tree_size", "time_breakdown", "params", "stats", "replay_identical")}
        if omitted:  # a failure's summary only (see save): the start state, nothing to replay
            start = _start_state(stem, meta, scenario) if replay else None
            saved.check_content(ResultLoadError)
            return cls(**fields, snapshots=start, actions=np.zeros((0, robot.action_dim)))
        if compact:
            xy, actions = arrays.get("xy"), arrays["actions"].astype(np.float64)
            if xy is not None and xy.shape != (steps + 1, 2):
                raise ResultLoadError(f"{npz}: xy has shape {xy.shape}, expected {(steps + 1, 2)}")
            if replay:
                snapshots = _replay_saved(stem, meta, actions, scenario, xy=xy)
                saved.check_content(ResultLoadError)
                return cls(**fields, snapshots=snapshots, actions=actions)
            _check_sealed(saved)  # without a replay the summary's numbers are the sidecar's: sealed ones only
            stored = None if xy is None else xy.astype(np.float64)
            return cls(**fields, snapshots=None, actions=actions, stored_xy=stored)
        if arrays["snapshots"].shape[0] != steps + 1:
            raise ResultLoadError(f"{npz}: {arrays['snapshots'].shape[0]} states for {steps} actions")
        xy = robot.layout.xy(arrays["snapshots"])
        length = path_length(xy)
        if length != meta["length"]:
            raise ResultLoadError(f"{js}: its states have length {length!r}, not the saved {meta['length']!r}: not a "
                                  f"valid result")
        if meta["success"]:
            _check_at_goal(js, _saved_robot(stem, meta, scenario), xy[-1])
        if replay:  # states anyone could have written: only the actions that replay to them make them a path
            _replay_saved(stem, meta, arrays["actions"].astype(np.float64), scenario, snapshots=arrays["snapshots"])
            saved.check_content(ResultLoadError)
        else:
            _check_sealed(saved)
        return cls(**fields, **{k: arrays[k] for k in _ARRAYS})


def _check_sealed(saved: Saved) -> None:
    """A result loaded without its replay must be sealed (its content checksum holds): an unsealed one,
    which only the migration reads (``store.read(..., unsealed=True)``), is vouched for by its replay alone."""
    if not saved.check_content(ResultLoadError):
        raise ResultLoadError(f"{saved.stem.json}: an unsealed result is loaded only with its replay (replay=True)")


def _check_at_goal(js: Path, robot, xy: np.ndarray) -> None:
    """A success ends in ``robot``'s goal region: ``xy`` (2,), the last executed state's, maze units, world."""
    if not bool(robot.at_goal(xy)):
        d = float(np.linalg.norm(xy - robot.scenario.goal_xy))
        raise ResultLoadError(f"{js}: a success whose last state is {d:.2f} units from the goal (success radius "
                              f"{robot.success_radius}): not a valid result")


def _saved_scenario(stem, meta: dict, scenario):
    """The scenario a result was saved for (``scenario``, default its registered one, as the run's
    robot plans it: the car's at 1 m cells), fingerprint checked."""
    from ditree_gym.envs.scenarios import get_scenario

    js = Stem.of(stem).json
    params = meta["params"]
    problem = params.get("problem") or {}
    try:
        scenario = get_scenario(scenario if scenario is not None else params.get("scenario"))
    except (KeyError, TypeError) as err:
        raise ResultLoadError(f"{js}: cannot check it against its scenario, which is unknown here ({err}); pass "
                              f"scenario=") from None
    if problem.get("fingerprint") != scenario.fingerprint and params.get("robot") is not None:
        # A robot that plans a maze at its own scale (the car: 1 m cells) saved its own problem of the
        # scenario; the Ant (no "robot" entry) plans the scenario as it is and is checked as before.
        scenario = _saved_spec(js, meta).build(scenario).scenario
    if problem.get("fingerprint") != scenario.fingerprint:
        raise ResultLoadError(f"{js}: saved for another problem than {scenario.name!r} (fingerprint differs)")
    return scenario


def _saved_spec(js, meta: dict):
    """The :class:`~ditree_gym.robots.base.RobotSpec` a result was planned with (its ``params["robot"]``;
    none: the Ant), or a ResultLoadError naming the file."""
    try:
        return robot_spec(meta["params"].get("robot"))
    except (KeyError, TypeError, ValueError) as err:
        raise ResultLoadError(f"{js}: planned with a robot unknown here ({err})") from None


def _saved_robot(stem, meta: dict, scenario):
    """The live robot of the scenario a result was saved for."""
    return _saved_spec(Stem.of(stem).json, meta).build(_saved_scenario(stem, meta, scenario))


def _start_state(stem, meta: dict, scenario) -> np.ndarray:
    """(1, S): the start state of the scenario a result was saved for."""
    return _saved_robot(stem, meta, scenario).start_state()[None]


def mujoco_hint(params: dict) -> str:
    """What to say about MuJoCo's version when a saved trajectory does not replay (its arithmetic
    changes between releases: 4.1.0 replays 4.0.x trajectories into collisions)."""
    import mujoco

    saved, here = params.get("mujoco"), mujoco.__version__
    if saved == here:
        return ""
    if saved is None:
        return (f" (MuJoCo {here} here; the file does not record the version it was planned under: the committed "
                f"results replay under the one the `reproduce` extra pins, pip install 'ditree-gym[reproduce]')")
    extra = " (for the committed results: pip install 'ditree-gym[reproduce]')" if saved == REPRODUCE_MUJOCO else ""
    return f" (planned under MuJoCo {saved}, replayed under {here}: install mujoco=={saved}{extra} or plan it again)"


#: The MuJoCo every committed result was planned and verified under: the ``reproduce`` extra's pin.
REPRODUCE_MUJOCO = "4.0.1"


def _replay_saved(stem, meta: dict, actions: np.ndarray, scenario, *, xy: np.ndarray | None = None,
                  snapshots: np.ndarray | None = None) -> np.ndarray:
    """The snapshots of a saved result, rebuilt by replaying ``actions`` (T, A) from the start in a
    fresh environment and checked against what was saved: the status its summary claims (the goal
    for a success), its steps and length, and its ``xy`` (T + 1, 2) or ``snapshots`` (T + 1, S)
    where the file holds them, bit for bit; a ResultLoadError naming the file otherwise."""
    js = Stem.of(stem).json
    rep = _saved_robot(stem, meta, scenario).replay(actions)
    expected = "goal" if meta["success"] else "running"
    same = len(rep.snapshots) == meta["steps"] + 1 and rep.length == meta["length"]
    if xy is not None:
        same = same and np.array_equal(rep.xy.astype(xy.dtype), xy)
    if snapshots is not None:
        same = same and np.array_equal(np.asarray(rep.snapshots, dtype=snapshots.dtype), snapshots)
    if rep.status != expected or not same:
        raise ResultLoadError(f"{js}: its actions replay to status {rep.status!r}, {len(rep.snapshots)} states and length "
                              f"{rep.length!r}, not the saved {expected!r}, {meta['steps'] + 1} and {meta['length']!r}: "
                              f"not a valid result{mujoco_hint(meta['params'])}")
    return rep.snapshots


@dataclass
class PoolResult:
    """Every candidate of a pool agent on one scenario, in candidate order, with their statistics.

    ``interrupted``: the study was stopped (Ctrl-C) before every candidate ran; ``candidates`` then
    holds those that finished. ``reference``: label of the candidate that is the study's single-run
    baseline (seed 42, DGB 0.85, RS 1; the RS sweep's is RS 0.5), if the pool holds it.
    """

    agent: str
    scenario: str
    candidates: list[PlanResult]
    interrupted: bool = False
    reference: str | None = None

    def __getitem__(self, label: str) -> PlanResult:
        for c in self.candidates:
            if c.label == label:
                return c
        raise KeyError(f"no candidate {label!r} in the pool; have {[c.label for c in self.candidates]}")

    @property
    def successes(self) -> list[PlanResult]:
        return [c for c in self.candidates if c.success]

    @property
    def best(self) -> PlanResult | None:
        """The shortest successful candidate (the first of equally short ones), or None."""
        ok = self.successes
        return min(ok, key=lambda c: c.length) if ok else None

    @property
    def success(self) -> bool:
        return bool(self.successes)

    def statistics(self) -> dict:
        """Success rate and the spread of lengths, times and tree sizes over the candidates."""
        lengths = [c.length for c in self.successes]
        best = self.best

        def spread(values):
            if not values:
                return None
            v = np.asarray(values, dtype=float)
            return {"min": float(v.min()), "median": float(np.median(v)), "mean": float(v.mean()), "max": float(v.max())}

        return {
            "agent": self.agent, "scenario": self.scenario, "candidates": len(self.candidates),
            "successes": len(lengths), "success_rate": len(lengths) / len(self.candidates) if self.candidates else None,
            "best": None if best is None else best.label, "best_length": None if best is None else float(best.length),
            "length": spread(lengths),
            "time_to_solution": spread([c.time_to_solution for c in self.successes]),
            "wall_time": spread([c.wall_time for c in self.candidates]),
            "tree_size": spread([c.tree_size for c in self.candidates]),
            "reference": self.reference,
            "reference_length": (float(self[self.reference].length) if self.reference in [c.label for c in self.successes]
                                 else None),
            "interrupted": self.interrupted,
        }

    def summary(self) -> dict:
        return dict(self.statistics(), results=[dict(c.summary(), label=c.label) for c in self.candidates])

    @classmethod
    def load(cls, folder, *, scenario=None) -> "PoolResult":
        """The pool a study wrote to ``folder`` (``out/<scenario>``): its ``summary.json`` and every
        candidate's files (:meth:`PlanResult.load`, checked against ``scenario``, default the
        registered one the files name)."""
        folder = Path(folder)
        path = folder / "summary.json"
        if not path.is_file():
            raise ResultLoadError(f"no pool summary at {path}")
        meta = store.read_json(path, "pool summary", ResultLoadError)
        try:
            labels = [r["label"] for r in meta["results"]]
            agent, name = meta["agent"], meta["scenario"]
        except (KeyError, TypeError) as err:
            raise ResultLoadError(f"{path}: damaged pool summary ({type(err).__name__}: {err})") from None
        return cls(agent, name, [PlanResult.load(folder / label, scenario=scenario) for label in labels],
                   interrupted=bool(meta.get("interrupted", False)), reference=meta.get("reference"))


def exact_number(value: float) -> str:
    """The shortest decimal that reads back as exactly ``value`` (``0.85``, ``1``, ``0.5000001``).

    Labels use it so that two different parameter values can never share a file name (``:g``
    printed 0.5 and 0.5000001 alike).
    """
    return np.format_float_positional(float(value), trim="-")


def candidate_label(params: dict) -> str:
    """File-name label of a candidate, e.g. ``seed42-dgb0.85-rs1`` (rs omitted when None); exact, so
    distinct (seed, DGB, RS) triples have distinct labels."""
    parts = [f"seed{int(params['seed'])}", f"dgb{exact_number(params['dgb'])}"]
    if params.get("rs") is not None:
        parts.append(f"rs{exact_number(params['rs'])}")
    return "-".join(parts)


__all__ = ["IDENTITY_KEYS", "OtherFormat", "PlanResult", "PoolResult", "ResultLoadError", "candidate_label",
           "exact_number", "checked_sidecar", "clock_times", "identity_mismatch", "identity_of", "read_sidecar"]

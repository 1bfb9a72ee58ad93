"""Planning results and their files: arrays in an ``.npz``, everything else in a JSON sidecar.

``result.save("runs/x/seed42-dgb0.85-rs1")`` writes ``seed42-dgb0.85-rs1.npz`` and
``seed42-dgb0.85-rs1.json`` as a pair (:func:`~ditree_gym.runner.write_product`, the one writer: both to temporaries, then
renamed, the JSON last), so its presence marks a complete result and a save that fails (a full
disk) leaves the previous pair as it was; a lone ``.npz`` is named as an interrupted save. The
sidecar records the SHA-256 and the shapes of its arrays and the SHA-256 of its own content, so a
pair mixed by an interrupted save over an older result (one run's sidecar, another's arrays), a
truncated or edited ``.npz``, an edited or damaged sidecar and a summary that its arrays contradict
(a length that is not the executed xy's, a success that did not end at the goal) are each refused
with a :class:`ResultLoadError` naming the file, never loaded as a result.

What a saved run *is* lives in its ``params``: :data:`IDENTITY_KEYS` (the problem's fingerprint
and env revision, the proposer's identity with the sampler checkpoint's hash, seed, DGB, RS,
budget, edge length, batch). A study reuses a saved run only when all of them match
(:func:`identity_mismatch`); the agent that asked for it is not part of it, so the factorial study
and its seed-only / DGB-only ablation share candidates.

``save(stem, compact=True)`` keeps only the actions (no states, no xy, no tree: a long RS-0.25 run
of 10,000 steps is 300 KB even so): what a committed study result holds. Loading it replays the
actions from the start in a fresh environment, which rebuilds the states bit for bit and
re-checks the result: a compact result whose replay does not end as saved, with the saved length
and number of steps, is refused.
"""

from __future__ import annotations

import json
import math
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ditree_gym._io import content_check, content_sha256, exact_float32, json_safe, read_json_object, sha256_file
from ditree_gym.metrics import path_length
from ditree_gym.envs.dynamics import ACTION_DIM, snapshot_xy
from ditree_gym.runner import Product, write_product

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
#: (the lead's parameters) only for guided runs (``KinodynamicRRT(guided=True)``).
IDENTITY_KEYS = ("problem", "proposer_identity", "seed", "dgb", "rs", "budget_seconds", "budget_iterations",
                 "budget_clock", "edge_steps", "batch", "env_revision", "mujoco", "anytime", "planner_revision",
                 "guidance")


class ResultLoadError(ValueError):
    """A result file that is missing, damaged, of another format, or whose arrays are not its own."""


def result_paths(stem) -> tuple[Path, Path]:
    """The ``(npz, json)`` paths of a result stem (a path without suffix; a given suffix is dropped)."""
    stem = Path(stem)
    if stem.suffix in (".npz", ".json"):
        stem = stem.with_suffix("")
    return stem.with_name(stem.name + ".npz"), stem.with_name(stem.name + ".json")


def result_exists(stem) -> bool:
    """Whether both files of ``stem`` are there (they may still be damaged: :meth:`PlanResult.load` checks)."""
    npz, js = result_paths(stem)
    return npz.is_file() and js.is_file()


def identity_of(params: dict) -> dict:
    """The :data:`IDENTITY_KEYS` of a run's ``params``, normalised as JSON stores them."""
    return json.loads(json.dumps(json_safe({k: params.get(k) for k in IDENTITY_KEYS})))


def identity_mismatch(saved: dict, wanted: dict) -> dict:
    """``{key: (saved value, wanted value)}`` for every identity key on which two runs' params differ."""
    a, b = identity_of(saved), identity_of(wanted)
    return {k: (a[k], b[k]) for k in IDENTITY_KEYS if a[k] != b[k]}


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
    """The JSON sidecar of ``stem`` after structural checks (format, fields, arrays record); ResultLoadError naming it."""
    npz, js = result_paths(stem)
    if npz.is_file() and not js.is_file():
        raise ResultLoadError(f"{npz} has no {js.name} beside it: an interrupted save (the sidecar is written last); "
                              f"remove it to plan the run again")
    if not js.is_file() or not npz.is_file():
        raise ResultLoadError(f"no complete result at {js.with_suffix('')} (need both {npz.name} and {js.name})")
    try:
        meta = read_json_object(js, "result sidecar")
    except ValueError as err:
        raise ResultLoadError(str(err)) from None
    if meta.get("format_version") != FORMAT_VERSION:
        raise ResultLoadError(f"{js}: format_version {meta.get('format_version')!r}, this code reads {FORMAT_VERSION} "
                              f"(written by another version of ditree-gym: replan it into a new folder)")
    missing = [k for k in _SIDECAR_FIELDS if k not in meta]
    if missing:
        raise ResultLoadError(f"{js}: damaged result sidecar, missing {missing}")
    for key, kind in (("params", dict), ("arrays", dict), ("time_breakdown", dict), ("stats", dict)):
        if not isinstance(meta[key], kind):
            raise ResultLoadError(f"{js}: damaged result sidecar, {key!r} must be a JSON object, got {meta[key]!r}")
    arrays = meta["arrays"]
    if not (isinstance(arrays.get("sha256"), str) and isinstance(arrays.get("shapes"), dict)):
        raise ResultLoadError(f"{js}: damaged result sidecar, 'arrays' lacks the checksum and shapes of {npz.name}")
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


def _check_content(js: Path, meta: dict) -> bool:
    """True when the sidecar records its content checksum and it matches; False when it records none
    (written before sidecars did); a ResultLoadError when it was edited after it was saved."""
    state = content_check(meta)
    if state is False:
        raise ResultLoadError(f"{js}: edited after it was saved (its content checksum differs): its numbers are not "
                              f"the run's; remove both files to plan it again")
    return bool(state)


#: Compact results whose summary was verified by a replay in this process: (npz, npz sha256, sidecar
#: content) -> the replayed xy. A summary-only load of the same files then needs no second replay.
_VERIFIED: dict = {}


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
    def xy(self) -> np.ndarray:
        """(n + 1, 2) torso xy of the executed states, maze units, world."""
        return self.stored_xy if self.snapshots is None else snapshot_xy(self.snapshots)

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
        start state). The writer (:func:`~ditree_gym.runner.write_product`) adds the npz's file
        name, SHA-256 and array shapes to the sidecar's ``arrays`` record. A worker returns this to
        the driver, which writes it: the same bytes as :meth:`save` in the worker.
        """
        omitted = compact and not self.success
        if omitted:
            # A failure's partial path (to the node nearest the goal) is never reported or fused, so
            # a compact file keeps only its summary: the study's four failed 500 s runs held 1.5 MB
            # of such paths, which would have taken results/ past its 20 MB.
            arrays = {"actions": np.zeros((0, ACTION_DIM), dtype=np.float32)}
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
        through the one writer (:func:`~ditree_gym.runner.write_product`); returns both paths."""
        npz, _ = result_paths(stem)
        return write_product(npz.with_name(npz.name[: -len('.npz')]), self.product(compact))

    @classmethod
    def load(cls, stem, *, scenario=None, replay: bool = True, verify: bool = True) -> "PlanResult":
        """Read ``stem.{npz,json}``; a :class:`ResultLoadError` naming the file when it is damaged or mixed.

        A compact file's snapshots are rebuilt by replaying its actions from the start of
        ``scenario`` (default: the registered scenario of its ``params``, whose fingerprint must
        match) in a fresh environment; the replay must end as saved (at the goal for a success)
        with the saved number of steps and exactly the saved length (and xy, in older files that
        hold it). ``replay=False`` skips that: ``snapshots`` is then None and ``xy`` too unless the
        file holds it, for tables that need only the summary and the actions.

        Every number of the summary is checked before it is returned: a success is a run that ended
        at the goal; the length is the executed xy's (recomputed from the states of a full file, from
        the replay of a compact one); a sidecar that records its content checksum (every one saved
        since it was added) must match it, so an edited one is refused. Without ``replay``, an older
        sidecar (no content checksum) of a compact success is verified by one replay all the same
        (its xy kept, its states not); ``verify=False`` skips that replay, for callers that only ask
        whether a run is saved and show none of its numbers.
        """
        npz, js = result_paths(stem)
        meta = read_sidecar(stem)
        record = meta["arrays"]
        if sha256_file(npz) != record["sha256"]:
            raise ResultLoadError(f"{npz} is not the array file {js.name} was saved with (checksum differs): an "
                                  f"interrupted save or an edit mixed the pair; remove both files to replan it")
        try:
            with np.load(npz, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files}
        except (zipfile.BadZipFile, EOFError, OSError, ValueError) as err:
            raise ResultLoadError(f"{npz}: damaged array file ({type(err).__name__}: {err})") from None
        compact = bool(record.get("compact", False))
        needed = _COMPACT_ARRAYS if compact else _ARRAYS
        missing = set(needed) - set(arrays)
        if missing:
            raise ResultLoadError(f"{npz}: missing arrays {sorted(missing)}")
        steps = meta["steps"]
        omitted = compact and bool(record.get("trajectory_omitted", False))
        if omitted and meta["success"]:
            raise ResultLoadError(f"{js}: a success saved without its trajectory: not a valid result")
        shapes = {k: list(v.shape) for k, v in arrays.items()}
        if shapes != record["shapes"] or arrays["actions"].shape != (0 if omitted else steps, ACTION_DIM):
            raise ResultLoadError(f"{npz}: array shapes {shapes} do not match the sidecar's {record['shapes']} "
                                  f"and {steps} steps")
        fields = {k: meta[k] for k in ("success", "status", "length", "wall_time", "time_to_solution", "iterations",
                                       "tree_size", "time_breakdown", "params", "stats", "replay_identical")}
        if omitted:  # a failure's summary only (see save): the start state, nothing to replay
            start = _start_state(stem, meta, scenario) if replay else None
            _check_content(js, meta)
            return cls(**fields, snapshots=start, actions=np.zeros((0, ACTION_DIM)))
        if compact:
            xy, actions = arrays.get("xy"), arrays["actions"].astype(np.float64)
            if xy is not None and xy.shape != (steps + 1, 2):
                raise ResultLoadError(f"{npz}: xy has shape {xy.shape}, expected {(steps + 1, 2)}")
            key = (str(npz.resolve()), record["sha256"], content_sha256(meta))
            if replay:
                snapshots = _replay_compact(stem, meta, actions, xy, scenario)
                _check_content(js, meta)
                _VERIFIED[key] = snapshot_xy(snapshots)
                return cls(**fields, snapshots=snapshots, actions=actions)
            # Without a replay the summary's numbers are the sidecar's: trusted when its content
            # checksum holds (written by this code); an older sidecar has none, so its length and
            # steps are verified by one replay (its xy kept), unless the caller only asks what is saved.
            stored = None if xy is None else xy.astype(np.float64)
            if not _check_content(js, meta) and verify:
                if key not in _VERIFIED:
                    _VERIFIED[key] = snapshot_xy(_replay_compact(stem, meta, actions, xy, scenario))
                stored = _VERIFIED[key]
            return cls(**fields, snapshots=None, actions=actions, stored_xy=stored)
        if arrays["snapshots"].shape[0] != steps + 1:
            raise ResultLoadError(f"{npz}: {arrays['snapshots'].shape[0]} states for {steps} actions")
        length = path_length(snapshot_xy(arrays["snapshots"]))
        if length != meta["length"]:
            raise ResultLoadError(f"{js}: its states have length {length!r}, not the saved {meta['length']!r}: not a "
                                  f"valid result")
        _check_content(js, meta)
        return cls(**fields, **{k: arrays[k] for k in _ARRAYS})


def _saved_scenario(stem, meta: dict, scenario):
    """The scenario a compact result was saved for (``scenario``, default its registered one), fingerprint checked."""
    from ditree_gym.envs.scenarios import get_scenario

    js = result_paths(stem)[1]
    params = meta["params"]
    problem = params.get("problem") or {}
    try:
        scenario = get_scenario(scenario if scenario is not None else params.get("scenario"))
    except (KeyError, TypeError) as err:
        raise ResultLoadError(f"{js}: cannot rebuild its states, the scenario is unknown here ({err}); pass scenario=") from None
    if problem.get("fingerprint") != scenario.fingerprint:
        raise ResultLoadError(f"{js}: saved for another problem than {scenario.name!r} (fingerprint differs)")
    return scenario


def _start_state(stem, meta: dict, scenario) -> np.ndarray:
    """(1, S): the start state of the scenario a result was saved for."""
    from ditree_gym.envs.dynamics import AntDynamics

    return AntDynamics().initial_snapshot(_saved_scenario(stem, meta, scenario).start_xy)[None]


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


def _replay_compact(stem, meta: dict, actions: np.ndarray, xy: np.ndarray | None, scenario) -> np.ndarray:
    """The snapshots of a compact result, rebuilt by replay and checked against what was saved."""
    from ditree_gym.envs.planning import replay

    js = result_paths(stem)[1]
    scenario = _saved_scenario(stem, meta, scenario)
    rep = replay(scenario, actions)
    expected = "goal" if meta["success"] else "running"
    same = len(rep.snapshots) == meta["steps"] + 1 and rep.length == meta["length"]
    if xy is not None:
        same = same and np.array_equal(rep.xy.astype(xy.dtype), xy)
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
    def load(cls, folder) -> "PoolResult":
        """The pool a study wrote to ``folder`` (``out/<scenario>``): its ``summary.json`` and every candidate's files."""
        folder = Path(folder)
        path = folder / "summary.json"
        if not path.is_file():
            raise ResultLoadError(f"no pool summary at {path}")
        try:
            meta = read_json_object(path, "pool summary")
            labels = [r["label"] for r in meta["results"]]
            agent, scenario = meta["agent"], meta["scenario"]
        except ValueError as err:
            raise ResultLoadError(str(err)) from None
        except (KeyError, TypeError) as err:
            raise ResultLoadError(f"{path}: damaged pool summary ({type(err).__name__}: {err})") from None
        return cls(agent, scenario, [PlanResult.load(folder / label) for label in labels],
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


__all__ = ["IDENTITY_KEYS", "PlanResult", "PoolResult", "ResultLoadError", "candidate_label", "exact_number",
           "clock_times", "identity_mismatch", "identity_of", "read_sidecar", "result_exists", "result_paths"]

"""The result of a hybridization: the executable trajectory, how it was found, and the paper's comparisons.

Gains are defined as in the paper's tables: the percentage by which the H-Graph trajectory is
shorter than a reference length, ``100 * (reference - length) / reference`` (positive = shorter).
The references are **best individual** (the shortest successful candidate of the pool), **pool
mean** (the mean length of the successful candidates) and **baseline** (the length of the fixed
default configuration's run, given by the caller; undefined when that run failed).

Files: ``save(path)`` writes ``<path>.npz`` (actions, snapshots, xy) and a ``<path>.json`` sidecar
with everything else, as a pair (:func:`ditree_gym.store.write`, the one writer: the json renamed
into place last, so a json on disk means a complete result). ``save(path, compact=True)`` keeps
only actions and xy (a committed study result). The sidecar's arrays record holds the npz's SHA-256,
shapes and ``compact``, and the sidecar its own content's checksum (results saved before the store
recorded ``"arrays": "<name>.npz"`` with ``arrays_sha256`` and ``compact`` beside it: read alike).
Loading (:func:`ditree_gym.store.read`, then :meth:`HybridResult.from_saved`) replays a compact
result's actions from the start in a fresh environment to rebuild the states, and refuses one whose
replay does not reproduce the saved xy and length, and a sidecar edited after it was saved.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path

import numpy as np

from ditree_gym import store
from ditree_gym._io import exact_float32, json_safe
from ditree_gym.metrics import path_length
from ditree_gym.params import ENV_REVISION
from ditree_gym.hybrid.pool import float_arrays
from ditree_gym.robots.base import as_robot, robot_spec

FORMAT = "ditree_gym.hybrid.HybridResult"
FORMAT_VERSION = 1


class HybridResultError(ValueError):
    """A saved hybridization result that is missing, truncated or malformed (the message names the file)."""


def gain_pct(reference: float | None, length: float | None) -> float | None:
    """``100 * (reference - length) / reference``: how much shorter ``length`` is, in percent (None if undefined)."""
    if reference is None or length is None or not (math.isfinite(reference) and reference > 0) or not math.isfinite(length):
        return None
    return 100.0 * (reference - length) / reference


@dataclass
class HybridResult:
    """What :func:`ditree_gym.hybrid.hybridize` returns.

    Trajectory: ``actions`` (T, A), ``snapshots`` (T + 1, S) (the replayed states, start first),
    ``length`` (units, of that replay), ``status`` (the replay's: ``"goal"`` for a valid result);
    ``robot`` (the identity of the robot whose states they are; None: the Ant).

    Provenance: ``fallback`` (True when the result is the best input candidate unchanged) and
    ``fallback_reason``; ``source`` (``"hgraph"`` or the label of the candidate returned); ``route``
    (the fused route's segments: candidate index, label, first and last state; the part executed).

    Pool and search statistics: ``scenario``, ``strategy``, ``delta``, ``bridge_steps``,
    ``n_candidates`` (input pool size), ``n_successful``, ``dropped`` ([label, reason] of the
    candidates filtered out), ``candidate_lengths``, ``labels``, ``candidate_bridges`` (unordered
    state pairs found), ``bridges_verified`` (bridges simulated), ``bridges_rejected`` (failed
    verifications), ``bridges_removed`` (directed bridge edges removed, neighbours included),
    ``rounds`` (bridged routes executed), ``graph_length`` (geometric length of the last route
    searched), ``simulated_steps``, ``time_s`` (graph, search and verification, seconds; the
    one-off load of the expert model is not counted), ``replay_time_s``, ``replay_state_error``
    (largest |qpos| difference between the verifier's states and the fresh replay's; 0 means the
    replay reproduced the verified execution exactly), ``rejection_reasons``.

    References: ``best_individual``, ``pool_mean``, ``baseline_length``; the gains are properties.
    """

    actions: np.ndarray
    snapshots: np.ndarray
    length: float
    status: str
    fallback: bool
    fallback_reason: str
    source: str
    route: list = field(default_factory=list)
    scenario: str = ""
    strategy: str = "radius"
    delta: float = 0.0
    bridge_steps: int = 0
    n_candidates: int = 0
    n_successful: int = 0
    dropped: list = field(default_factory=list)
    candidate_lengths: list = field(default_factory=list)
    labels: list = field(default_factory=list)
    candidate_bridges: int = 0
    bridges_verified: int = 0
    bridges_rejected: int = 0
    bridges_removed: int = 0
    rounds: int = 0
    graph_length: float | None = None
    simulated_steps: int = 0
    time_s: float = 0.0
    replay_time_s: float = 0.0
    replay_state_error: float | None = None
    rejection_reasons: list = field(default_factory=list)
    best_individual: float | None = None
    pool_mean: float | None = None
    baseline_length: float | None = None
    #: Length of the fused route's replay before the never-worse rule (None when no bridged route
    #: was executed to the goal): below the best candidate's it is the result; above it, the result
    #: falls back and this says by how much H-Graph alone would have lost (the paper's negative gains).
    fused_length: float | None = None
    #: Kinodynamic shortcutting (``strategy="shortcut"``, :func:`ditree_gym.hybrid.shortcut`): the
    #: shortcuts kept and the length of the trajectory it started from; there ``candidate_bridges``
    #: counts the pairs with a shorter clear route, ``bridges_verified`` the executions tried and
    #: ``bridges_rejected`` those that collided, flipped or lost the route.
    shortcuts_accepted: int = 0
    input_length: float | None = None
    #: The robot that executed it: its :meth:`~ditree_gym.robots.base.RobotSpec.identity`, or None for
    #: the Ant (whose results record nothing, as its runs' ``params`` do: every saved one is the Ant's).
    robot: dict | None = None

    # ----- derived ---------------------------------------------------------------------------
    @property
    def success(self) -> bool:
        return self.status == "goal"

    @property
    def xy(self) -> np.ndarray:
        """(T + 1, 2) workspace position (the Ant: torso xy) of the states, maze units, world."""
        return robot_spec(self.robot).layout.xy(self.snapshots)

    @property
    def n_states(self) -> int:
        """States of the trajectory, the start included (the paper's state counts)."""
        return int(len(self.snapshots))

    @property
    def gain_vs_best_pct(self) -> float | None:
        return gain_pct(self.best_individual, self.length)

    @property
    def gain_vs_pool_mean_pct(self) -> float | None:
        return gain_pct(self.pool_mean, self.length)

    @property
    def gain_vs_baseline_pct(self) -> float | None:
        return gain_pct(self.baseline_length, self.length)

    def summary(self) -> dict:
        """Every field but the arrays (and ``robot`` for the Ant, which records none), plus ``n_states``,
        ``success`` and the three gains (JSON-ready)."""
        out = {f.name: json_safe(getattr(self, f.name)) for f in fields(self) if f.name not in ("actions", "snapshots")
               and not (f.name == "robot" and self.robot is None)}
        out.update(n_states=self.n_states, success=self.success, gain_vs_best_pct=self.gain_vs_best_pct,
                   gain_vs_pool_mean_pct=self.gain_vs_pool_mean_pct, gain_vs_baseline_pct=self.gain_vs_baseline_pct)
        return out

    # ----- files ---------------------------------------------------------------------------
    def save(self, path, *, compact: bool = False, extra: dict | None = None) -> Path:
        """Write ``<path>.npz`` and ``<path>.json`` atomically (``path`` may carry either suffix); returns the json path.

        ``compact``: the npz holds actions and xy only (see the module docstring). ``extra``:
        entries added to the sidecar (e.g. what the result was made from).
        """
        if compact:  # float32 where exact, as in a compact PlanResult
            arrays = {"actions": exact_float32(np.asarray(self.actions, dtype=np.float64)),
                      "xy": np.asarray(self.xy, dtype=np.float32)}
        else:
            arrays = {"actions": self.actions, "xy": self.xy, "snapshots": self.snapshots}
        sidecar = {"format": FORMAT, "format_version": FORMAT_VERSION, "env_revision": ENV_REVISION,
                   "arrays": {"compact": bool(compact)}, **(extra or {}), **self.summary()}
        return store.write(path, arrays, sidecar)[1]

    @classmethod
    def load(cls, path, *, scenario=None) -> "HybridResult":
        """Read a result written by :meth:`save`: :meth:`from_saved` of the pair
        :func:`ditree_gym.store.read` verified (each file read and hashed once)."""
        return cls.from_saved(store.read(path, "HybridResult", HybridResultError), scenario=scenario)

    @classmethod
    def from_saved(cls, saved: store.Saved, *, scenario=None) -> "HybridResult":
        """The result of a pair the store read and verified (its arrays the recorded ones).

        Raises :class:`HybridResultError` (a ValueError) naming the file when the sidecar is not a
        result of this format: a required key missing, a field of the wrong type, no arrays. A
        compact result is replayed from the start of ``scenario`` (default: the registered scenario
        it names) to rebuild its states; a replay that differs from the saved xy is refused, as is a
        length that is not its states' and a sidecar edited after it was saved.
        """
        side, meta = saved.stem.json, saved.sidecar
        if meta.get("format") != FORMAT:
            raise HybridResultError(f"{side} is not a saved HybridResult (format {meta.get('format')!r})")
        if meta.get("format_version") != FORMAT_VERSION:
            raise HybridResultError(f"{side}: format_version {meta.get('format_version')} != {FORMAT_VERSION}")
        kwargs = _fields_of(side, meta)
        compact = bool((saved.record or {}).get("compact", False))
        data = float_arrays(saved, ("actions", "xy") if compact else ("actions", "snapshots"), (), HybridResultError)
        actions = data["actions"]
        if compact:
            snapshots = _replayed_states(side, kwargs, actions, data["xy"], scenario)
        else:
            snapshots = data["snapshots"]
        spec = _spec_of(side, kwargs)
        if actions.ndim != 2 or actions.shape[1] != spec.action_dim or len(snapshots) != len(actions) + 1:
            raise HybridResultError(f"{saved.stem.npz}: actions {actions.shape} and snapshots {snapshots.shape} are "
                                    f"not a trajectory ((T, {spec.action_dim}) and (T + 1, S))")
        # The numbers the arrays fix are recomputed: the length is the executed states' (a compact
        # result's are its replay's); the others (bridges, times, ...) hold only while the sidecar's
        # content checksum does.
        length = path_length(spec.layout.xy(snapshots))
        undefined = kwargs.get("status") != "goal" and not math.isfinite(kwargs["length"])  # e.g. "no_pool": NaN
        if not undefined and length != kwargs["length"]:
            raise HybridResultError(f"{side}: its trajectory has length {length!r}, not the saved {kwargs['length']!r}: "
                                    f"edited after it was saved; make the result again")
        saved.check_content(HybridResultError)
        return cls(actions=actions, snapshots=snapshots, **kwargs)


def saved_hybrid(stem, identity: dict, *, scenario=None, candidate_lengths: dict | None = None) -> HybridResult | None:
    """The fused (or shortcut) result saved at ``stem`` when it may be reused, else None (make it again).

    First the project's one reuse rule (:func:`ditree_gym.store.reuse`: the files are intact and the
    sidecar records ``identity``, e.g. the inputs' checksums and :func:`~ditree_gym.hybrid.core.made_with`),
    then what only a post-processed result needs, on the pair it returned (read once): a sidecar
    that records its content checksum (its bridge counts and times are not fixed by its arrays; one
    written before sidecars had it is not vouched for), its length verified by replaying its arrays
    (:meth:`HybridResult.from_saved`) and, with ``candidate_lengths`` (label -> replayed length of
    each input), its inputs' lengths those of the replayed candidates. Anything else is named in a
    warning and None is returned.
    """
    import warnings

    saved = store.reuse(stem, identity, stale="redo", what="fused result")
    if saved is None:
        return None
    side = saved.stem.json
    try:
        if saved.content is not True:
            raise HybridResultError(f"{side}: written before its sidecar recorded its content checksum, so its bridge "
                                    f"counts and times cannot be verified")
        res = HybridResult.from_saved(saved, scenario=scenario)
        if candidate_lengths is not None and (
                len(res.labels) != len(res.candidate_lengths)
                or any(candidate_lengths.get(l) != x for l, x in zip(res.labels, res.candidate_lengths))):
            raise HybridResultError(f"{side}: its candidates' lengths are not the replayed ones of its inputs")
        return res
    except ValueError as err:
        warnings.warn(f"{err}; making it again", stacklevel=2)
        return None


def _spec_of(side: Path, kwargs: dict):
    """The :class:`~ditree_gym.robots.base.RobotSpec` a sidecar's fields name (none: the Ant), else
    HybridResultError naming ``side``."""
    try:
        return robot_spec(kwargs.get("robot"))
    except (KeyError, TypeError, ValueError) as err:
        raise HybridResultError(f"{side}: damaged sidecar, unknown robot ({err})") from None


def _replayed_states(side: Path, kwargs: dict, actions: np.ndarray, xy: np.ndarray, scenario) -> np.ndarray:
    """The states of a compact result: its actions replayed from the start by its robot, checked
    against the saved xy."""
    from ditree_gym.envs.scenarios import get_scenario

    spec = _spec_of(side, kwargs)
    if actions.ndim != 2 or actions.shape[1] != spec.action_dim or xy.shape != (len(actions) + 1, 2):
        raise HybridResultError(f"{side}: actions {actions.shape} and xy {xy.shape} are not a trajectory")
    try:
        scen = get_scenario(scenario if scenario is not None else kwargs.get("scenario"))
    except (KeyError, TypeError) as err:
        raise HybridResultError(f"{side}: cannot rebuild its states, unknown scenario ({err}); pass scenario=") from None
    rob = as_robot(scen, spec)
    if not len(actions):
        return rob.start_state()[None]
    rep = rob.replay(actions)
    # Compact files keep xy in float32 (and float_arrays widens it): compare at that precision.
    if rep.status != kwargs.get("status") or not np.array_equal(rep.xy.astype(np.float32), xy.astype(np.float32)):
        raise HybridResultError(f"{side}: its actions replay to {rep.status!r} with other states than saved: not a valid result")
    return rep.snapshots


# What each sidecar field may hold, by its annotation. Non-finite floats are saved as null (JSON has
# no NaN), so a null float reads back as NaN; "float | None" fields keep None (undefined).
_KINDS = {"float": "number or null", "float | None": "number or null", "int": "integer", "str": "string",
          "bool": "true or false", "list": "list", "dict | None": "object or null"}


def _fields_of(side: Path, meta: dict) -> dict:
    """The dataclass fields of a sidecar, type-checked, else HybridResultError naming ``side``."""
    kwargs = {}
    for f in fields(HybridResult):
        if f.name in ("actions", "snapshots"):
            continue
        if f.name not in meta:
            if f.default is MISSING and f.default_factory is MISSING:
                raise HybridResultError(f"{side}: damaged sidecar, the required key {f.name!r} is missing")
            continue
        value, kind = meta[f.name], str(f.type)
        ok = {"float": value is None or _is_number(value), "float | None": value is None or _is_number(value),
              "int": isinstance(value, int) and not isinstance(value, bool), "str": isinstance(value, str),
              "bool": isinstance(value, bool), "list": isinstance(value, list),
              "dict | None": value is None or isinstance(value, dict)}.get(kind, True)
        if not ok:
            raise HybridResultError(f"{side}: damaged sidecar, {f.name!r} must be a {_KINDS[kind]}, got {value!r}")
        kwargs[f.name] = math.nan if kind == "float" and value is None else value
    return kwargs


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)

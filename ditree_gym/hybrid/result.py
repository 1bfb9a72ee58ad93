"""The result of a hybridization: the executable trajectory, how it was found, and the paper's comparisons.

Gains are defined as in the paper's tables: the percentage by which the H-Graph trajectory is
shorter than a reference length, ``100 * (reference - length) / reference`` (positive = shorter).
The references are **best individual** (the shortest successful candidate of the pool), **pool
mean** (the mean length of the successful candidates) and **baseline** (the length of the fixed
default configuration's run, given by the caller; undefined when that run failed).

Files: ``save(path)`` writes ``<path>.npz`` (actions, snapshots, xy) and a ``<path>.json`` sidecar
with everything else, as a pair (:func:`~ditree_gym._io.write_pair`: the json renamed into place
last, so a json on disk means a complete result). ``save(path, compact=True)`` keeps only actions
and xy (a committed study result). The sidecar records the npz's SHA-256 and its own content's;
loading a compact result replays its actions from the start in a fresh environment to rebuild the
states, and refuses one whose replay does not reproduce the saved xy and length, and a sidecar
edited after it was saved.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path

import numpy as np

from ditree_gym._io import content_check, exact_float32, json_safe, sha256_file, with_extension, write_pair
from ditree_gym.envs.dynamics import ACTION_DIM, snapshot_xy
from ditree_gym.metrics import path_length
from ditree_gym.params import ENV_REVISION
from ditree_gym.hybrid.pool import read_arrays, read_sidecar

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

    Trajectory: ``actions`` (T, 8), ``snapshots`` (T + 1, S) (the replayed states, start first),
    ``length`` (units, of that replay), ``status`` (the replay's: ``"goal"`` for a valid result).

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

    # ----- derived ---------------------------------------------------------------------------
    @property
    def success(self) -> bool:
        return self.status == "goal"

    @property
    def xy(self) -> np.ndarray:
        """(T + 1, 2) torso xy of the states, maze units, world."""
        return snapshot_xy(self.snapshots)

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
        """Every field but the arrays, plus ``n_states``, ``success`` and the three gains (JSON-ready)."""
        out = {f.name: json_safe(getattr(self, f.name)) for f in fields(self) if f.name not in ("actions", "snapshots")}
        out.update(n_states=self.n_states, success=self.success, gain_vs_best_pct=self.gain_vs_best_pct,
                   gain_vs_pool_mean_pct=self.gain_vs_pool_mean_pct, gain_vs_baseline_pct=self.gain_vs_baseline_pct)
        return out

    # ----- files ---------------------------------------------------------------------------
    def save(self, path, *, compact: bool = False, extra: dict | None = None) -> Path:
        """Write ``<path>.npz`` and ``<path>.json`` atomically (``path`` may carry either suffix); returns the json path.

        ``compact``: the npz holds actions and xy only (see the module docstring). ``extra``:
        entries added to the sidecar (e.g. what the result was made from).
        """
        base = Path(path)
        base = base.with_suffix("") if base.suffix in (".npz", ".json") else base
        if compact:  # float32 where exact, as in a compact PlanResult
            arrays = {"actions": exact_float32(np.asarray(self.actions, dtype=np.float64)),
                      "xy": np.asarray(self.xy, dtype=np.float32)}
        else:
            arrays = {"actions": self.actions, "xy": self.xy, "snapshots": self.snapshots}
        npz = with_extension(base, ".npz")

        def sidecar(digest):
            return {"format": FORMAT, "format_version": FORMAT_VERSION, "env_revision": ENV_REVISION,
                    "arrays": npz.name, "arrays_sha256": digest, "compact": bool(compact), **(extra or {}),
                    **self.summary()}

        return write_pair(npz, arrays, with_extension(base, ".json"), sidecar)[1]

    @classmethod
    def load(cls, path, *, scenario=None) -> "HybridResult":
        """Read a result written by :meth:`save`.

        Raises :class:`HybridResultError` (a ValueError) naming the file when either file is missing,
        empty or truncated, or the sidecar is not a result of this format: not a JSON object, a
        required key missing, a field of the wrong type, arrays that are not the ones it was saved
        with. A compact result is replayed from the start of ``scenario`` (default: the registered
        scenario it names) to rebuild its states; a replay that differs from the saved xy is refused.
        """
        base = Path(path)
        base = base.with_suffix("") if base.suffix in (".npz", ".json") else base
        side = with_extension(base, ".json")
        if not side.is_file():
            raise HybridResultError(f"no saved HybridResult at {base} ({side.name} not found)")
        meta = read_sidecar(side, "HybridResult sidecar", HybridResultError)
        if meta.get("format") != FORMAT:
            raise HybridResultError(f"{side} is not a saved HybridResult (format {meta.get('format')!r})")
        if meta.get("format_version") != FORMAT_VERSION:
            raise HybridResultError(f"{side}: format_version {meta.get('format_version')} != {FORMAT_VERSION}")
        arrays = meta.get("arrays")
        # The arrays sit beside the sidecar; a path here would read another folder's file.
        if not isinstance(arrays, str) or Path(arrays).name != arrays or arrays in ("", ".", ".."):
            raise HybridResultError(f"{side}: damaged sidecar, 'arrays' must name the npz file beside it, got {arrays!r}")
        kwargs = _fields_of(side, meta)
        npz = side.parent / arrays
        if not npz.is_file():
            raise HybridResultError(f"{side}: its arrays {npz.name} are not beside it, so its numbers cannot be "
                                    f"verified; make the result again")
        if meta.get("arrays_sha256") is not None and sha256_file(npz) != meta["arrays_sha256"]:
            raise HybridResultError(f"{npz} is not the array file {side.name} was saved with (checksum differs); "
                                    f"remove both files to make the result again")
        compact = bool(meta.get("compact", False))
        data = read_arrays(npz, ("actions", "xy") if compact else ("actions", "snapshots"), (), HybridResultError)
        actions = data["actions"].astype(np.float64)
        if compact:
            snapshots = _replayed_states(side, kwargs, actions, data["xy"], scenario)
        else:
            snapshots = data["snapshots"]
        if actions.ndim != 2 or actions.shape[1] != ACTION_DIM or len(snapshots) != len(actions) + 1:
            raise HybridResultError(f"{npz}: actions {actions.shape} and snapshots {snapshots.shape} are "
                                    f"not a trajectory ((T, {ACTION_DIM}) and (T + 1, S))")
        # The numbers the arrays fix are recomputed: the length is the executed states' (a compact
        # result's are its replay's); the others (bridges, times, ...) hold only while the sidecar's
        # content checksum does.
        length = path_length(snapshot_xy(snapshots))
        undefined = kwargs.get("status") != "goal" and not math.isfinite(kwargs["length"])  # e.g. "no_pool": NaN
        if not undefined and length != kwargs["length"]:
            raise HybridResultError(f"{side}: its trajectory has length {length!r}, not the saved {kwargs['length']!r}: "
                                    f"edited after it was saved; make the result again")
        if content_check(meta) is False:
            raise HybridResultError(f"{side}: edited after it was saved (its content checksum differs): its numbers "
                                    f"are not the result's; make the result again")
        return cls(actions=actions, snapshots=snapshots, **kwargs)

    @staticmethod
    def sidecar_verifiable(path) -> bool:
        """Whether the sidecar at ``path`` records its content checksum (every one saved since it was
        added): only then can :meth:`load` vouch for the numbers its arrays do not fix."""
        from ditree_gym._io import read_json_object

        base = Path(path)
        base = base.with_suffix("") if base.suffix in (".npz", ".json") else base
        try:
            return bool(content_check(read_json_object(with_extension(base, ".json"), "HybridResult sidecar")))
        except ValueError:
            return False


def saved_hybrid(stem, identity: dict, *, scenario=None, candidate_lengths: dict | None = None) -> HybridResult | None:
    """The fused (or shortcut) result saved at ``stem`` when it may be reused, else None (make it again).

    First the project's one reuse rule (:func:`ditree_gym.runner.saved`: the files are intact and the
    sidecar records ``identity``, e.g. the inputs' checksums and :func:`~ditree_gym.hybrid.core.made_with`),
    then what only a post-processed result needs: a sidecar that records its content checksum (its
    bridge counts and times are not fixed by its arrays; one written before sidecars had it, or
    edited since, is not vouched for), its length verified by replaying its arrays (:meth:`HybridResult.load`)
    and, with ``candidate_lengths`` (label -> replayed length of each input), its inputs' lengths
    those of the replayed candidates. Anything else is named in a warning and None is returned.
    """
    import warnings

    from ditree_gym.runner import saved

    side = with_extension(Path(stem), ".json")
    try:
        if saved(stem, identity, stale="redo") is None:
            return None
        if not HybridResult.sidecar_verifiable(stem):
            raise HybridResultError(f"{side}: written before its sidecar recorded its content checksum, so its bridge "
                                    f"counts and times cannot be verified")
        res = HybridResult.load(stem, scenario=scenario)
        if candidate_lengths is not None and (
                len(res.labels) != len(res.candidate_lengths)
                or any(candidate_lengths.get(l) != x for l, x in zip(res.labels, res.candidate_lengths))):
            raise HybridResultError(f"{side}: its candidates' lengths are not the replayed ones of its inputs")
        return res
    except ValueError as err:
        warnings.warn(f"{err}; making it again", stacklevel=2)
        return None


def _replayed_states(side: Path, kwargs: dict, actions: np.ndarray, xy: np.ndarray, scenario) -> np.ndarray:
    """The states of a compact result: its actions replayed from the start, checked against the saved xy."""
    from ditree_gym.envs.planning import replay
    from ditree_gym.envs.scenarios import get_scenario

    if actions.ndim != 2 or actions.shape[1] != ACTION_DIM or xy.shape != (len(actions) + 1, 2):
        raise HybridResultError(f"{side}: actions {actions.shape} and xy {xy.shape} are not a trajectory")
    try:
        scen = get_scenario(scenario if scenario is not None else kwargs.get("scenario"))
    except (KeyError, TypeError) as err:
        raise HybridResultError(f"{side}: cannot rebuild its states, unknown scenario ({err}); pass scenario=") from None
    if not len(actions):
        from ditree_gym.envs.dynamics import AntDynamics

        return AntDynamics().initial_snapshot(scen.start_xy)[None]
    rep = replay(scen, actions)
    # Compact files keep xy in float32 (and read_arrays widens it): compare at that precision.
    if rep.status != kwargs.get("status") or not np.array_equal(rep.xy.astype(np.float32), xy.astype(np.float32)):
        raise HybridResultError(f"{side}: its actions replay to {rep.status!r} with other states than saved: not a valid result")
    return rep.snapshots


# What each sidecar field may hold, by its annotation. Non-finite floats are saved as null (JSON has
# no NaN), so a null float reads back as NaN; "float | None" fields keep None (undefined).
_KINDS = {"float": "number or null", "float | None": "number or null", "int": "integer", "str": "string",
          "bool": "true or false", "list": "list"}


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
              "bool": isinstance(value, bool), "list": isinstance(value, list)}.get(kind, True)
        if not ok:
            raise HybridResultError(f"{side}: damaged sidecar, {f.name!r} must be a {_KINDS[kind]}, got {value!r}")
        kwargs[f.name] = math.nan if kind == "float" and value is None else value
    return kwargs


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)

"""The result of a hybridization: the executable trajectory, how it was found, and the paper's comparisons.

Gains are defined as in the paper's tables: the percentage by which the H-Graph trajectory is
shorter than a reference length, ``100 * (reference - length) / reference`` (positive = shorter).
The references are **best individual** (the shortest successful candidate of the pool), **pool
mean** (the mean length of the successful candidates) and **baseline** (the length of the fixed
default configuration's run, given by the caller; undefined when that run failed).

Files: ``save(path)`` writes ``<path>.npz`` (actions, snapshots, xy) and a ``<path>.json`` sidecar
with everything else, each atomically (the json last, so a json on disk means a complete result).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from ditree_gym._io import atomic_path, with_extension, write_json
from ditree_gym.envs.dynamics import snapshot_xy
from ditree_gym.envs.registration import ENV_REVISION

FORMAT = "ditree_gym.hybrid.HybridResult"
FORMAT_VERSION = 1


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
        out = {f.name: _plain(getattr(self, f.name)) for f in fields(self) if f.name not in ("actions", "snapshots")}
        out.update(n_states=self.n_states, success=self.success, gain_vs_best_pct=self.gain_vs_best_pct,
                   gain_vs_pool_mean_pct=self.gain_vs_pool_mean_pct, gain_vs_baseline_pct=self.gain_vs_baseline_pct)
        return out

    # ----- files ---------------------------------------------------------------------------
    def save(self, path) -> Path:
        """Write ``<path>.npz`` and ``<path>.json`` atomically (``path`` may carry either suffix); returns the json path."""
        base = Path(path)
        base = base.with_suffix("") if base.suffix in (".npz", ".json") else base
        with atomic_path(with_extension(base, ".npz")) as tmp:
            np.savez_compressed(tmp, actions=self.actions, snapshots=self.snapshots, xy=self.xy)
        meta = {"format": FORMAT, "format_version": FORMAT_VERSION, "env_revision": ENV_REVISION,
                "arrays": with_extension(base, ".npz").name, **self.summary()}
        return write_json(with_extension(base, ".json"), meta)

    @classmethod
    def load(cls, path) -> "HybridResult":
        """Read a result written by :meth:`save`."""
        base = Path(path)
        base = base.with_suffix("") if base.suffix in (".npz", ".json") else base
        meta = json.loads(with_extension(base, ".json").read_text())
        if meta.get("format") != FORMAT:
            raise ValueError(f"{with_extension(base, '.json')} is not a saved HybridResult (format {meta.get('format')!r})")
        if meta.get("format_version") != FORMAT_VERSION:
            raise ValueError(f"{with_extension(base, '.json')}: format_version {meta.get('format_version')} != {FORMAT_VERSION}")
        with np.load(base.parent / meta["arrays"]) as data:
            actions, snapshots = data["actions"], data["snapshots"]
        names = {f.name for f in fields(cls)} - {"actions", "snapshots"}
        kwargs = {k: v for k, v in meta.items() if k in names}
        if kwargs.get("length") is None:  # a result without a trajectory (no successful candidate)
            kwargs["length"] = math.nan
        return cls(actions=actions, snapshots=snapshots, **kwargs)


def _plain(value):
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None  # JSON has no NaN / inf
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if hasattr(value, "__dataclass_fields__"):
        return _plain(asdict(value))
    return value

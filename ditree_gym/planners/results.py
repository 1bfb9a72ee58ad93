"""Planning results and their files: arrays in an ``.npz``, everything else in a JSON sidecar.

``result.save("runs/x/seed42-dgb0.85-rs1")`` writes ``seed42-dgb0.85-rs1.npz`` and then
``seed42-dgb0.85-rs1.json``, each atomically; the JSON is written last, so its presence marks a
complete result (a study resumes by skipping candidates whose JSON and arrays are both there).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ditree_gym._io import atomic_path, write_json
from ditree_gym.envs.dynamics import snapshot_xy

FORMAT_VERSION = 1

#: Array fields of :class:`PlanResult`, stored in the npz.
_ARRAYS = ("snapshots", "actions", "tree_xy", "tree_parent", "tree_edge_xy", "tree_edge_offsets")


class ResultLoadError(ValueError):
    """A result file that is missing, incomplete or of another format."""


def result_paths(stem) -> tuple[Path, Path]:
    """The ``(npz, json)`` paths of a result stem (a path without suffix; a given suffix is dropped)."""
    stem = Path(stem)
    if stem.suffix in (".npz", ".json"):
        stem = stem.with_suffix("")
    return stem.with_name(stem.name + ".npz"), stem.with_name(stem.name + ".json")


def result_exists(stem) -> bool:
    npz, js = result_paths(stem)
    return npz.is_file() and js.is_file()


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
    kept / collided / flipped, env steps simulated), ``params`` (what produced it: agent, scenario,
    seed, dgb, rs, proposer, budget, edge_steps, batch, ...).

    Tree (for figures): ``tree_xy`` (N, 2) node xy, ``tree_parent`` (N,) parent index (-1 at the
    root), ``tree_edge_xy`` (M, 2) every edge's states' xy concatenated, edge of node i at
    ``tree_edge_xy[tree_edge_offsets[i]:tree_edge_offsets[i + 1]]``; float32 to keep files small.
    """

    success: bool
    status: str
    snapshots: np.ndarray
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

    @property
    def xy(self) -> np.ndarray:
        """(n + 1, 2) torso xy of the executed states, maze units, world."""
        return snapshot_xy(self.snapshots)

    @property
    def steps(self) -> int:
        return len(self.actions)

    @property
    def label(self) -> str:
        return candidate_label(self.params)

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
            "replay_identical": self.replay_identical, "params": _jsonable(self.params),
        }

    # ----- files -------------------------------------------------------------------------------
    def save(self, stem) -> tuple[Path, Path]:
        """Write ``stem.npz`` then ``stem.json`` atomically; returns both paths."""
        npz, js = result_paths(stem)
        with atomic_path(npz) as tmp:
            np.savez_compressed(tmp, **{k: getattr(self, k) for k in _ARRAYS})
        write_json(js, dict(self.summary(), format_version=FORMAT_VERSION, arrays=npz.name))
        return npz, js

    @classmethod
    def load(cls, stem) -> "PlanResult":
        npz, js = result_paths(stem)
        if not js.is_file() or not npz.is_file():
            raise ResultLoadError(f"no complete result at {js.with_suffix('')} (need both {npz.name} and {js.name})")
        try:
            meta = json.loads(js.read_text())
        except json.JSONDecodeError as err:
            raise ResultLoadError(f"{js} is not valid JSON: {err}") from None
        if meta.get("format_version") != FORMAT_VERSION:
            raise ResultLoadError(f"{js}: format_version {meta.get('format_version')!r}, this code reads {FORMAT_VERSION}")
        with np.load(npz) as data:
            missing = set(_ARRAYS) - set(data.files)
            if missing:
                raise ResultLoadError(f"{npz}: missing arrays {sorted(missing)}")
            arrays = {k: data[k] for k in _ARRAYS}
        fields = {k: meta[k] for k in ("success", "status", "length", "wall_time", "time_to_solution", "iterations",
                                       "tree_size", "time_breakdown", "params", "stats", "replay_identical")}
        return cls(**fields, **arrays)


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
            "successes": len(lengths), "success_rate": len(lengths) / len(self.candidates) if self.candidates else math.nan,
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
            meta = json.loads(path.read_text())
            labels = [r["label"] for r in meta["results"]]
            agent, scenario = meta["agent"], meta["scenario"]
        except (json.JSONDecodeError, KeyError, TypeError) as err:
            raise ResultLoadError(f"{path} is not a pool summary: {err!r}") from None
        return cls(agent, scenario, [PlanResult.load(folder / label) for label in labels],
                   interrupted=bool(meta.get("interrupted", False)), reference=meta.get("reference"))


def candidate_label(params: dict) -> str:
    """File-name label of a candidate, e.g. ``seed42-dgb0.85-rs1`` (rs omitted when None)."""
    parts = [f"seed{params['seed']}", f"dgb{params['dgb']:g}"]
    if params.get("rs") is not None:
        parts.append(f"rs{params['rs']:g}")
    return "-".join(parts)


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


__all__ = ["PlanResult", "PoolResult", "ResultLoadError", "candidate_label", "result_exists", "result_paths"]

"""The H-Graph: candidate states as vertices, bridges between candidates, shortest fused routes.

Every state of every candidate is a vertex; each candidate's consecutive states are joined by a
*directed* edge (forward in time: a trajectory cannot be driven backwards) weighted by their xy
distance. A virtual source joins every candidate's first state (they share the start), and every
candidate's last state (in the goal region) joins a virtual goal, both at zero cost. Bridges are
pairs of states on different candidates closer than ``delta`` in xy; each becomes two directed
edges (one each way) weighted by that distance plus a tie-breaking ``bridge_penalty``. The
candidates' first states are never bridge ends: the virtual source already joins them.

Two ways of finding bridge candidates, so that they can be compared on the same pools:

* ``"radius"``: every pair within ``delta`` (a scipy ``cKDTree`` pair query, never all pairs);
* ``"alignment"``: as in OMPL's PathHybridization, each pair of candidates is first aligned by
  dynamic programming (matching two states costs their distance, skipping one costs ``gap_cost``;
  the alignment is monotone in both paths), and bridges are tried only at matched pairs within
  ``delta``. This keeps at most one bridge per state and pair of paths instead of every pair in
  the neighbourhood.

The shortest route from the source to the goal is found with networkx (bidirectional Dijkstra).
:meth:`HGraph.search` is the lazy loop: take the shortest route, have a verifier check its bridges
(only those, and in order), remove a bridge that fails and search again, until a route passes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Protocol, Sequence

import networkx as nx
import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from ditree_gym.hybrid.params import ALIGNMENT_GAP_COST_DELTAS, BRIDGE_PENALTY, DELTA, MAX_ROUNDS

STRATEGIES = ("radius", "alignment")

State = tuple[int, int]  # (candidate index, state index)


@dataclass(frozen=True)
class Bridge:
    """A directed bridge from state ``src`` to state ``dst`` (each ``(candidate, index)``), ``distance`` apart in xy."""

    src: State
    dst: State
    distance: float


@dataclass(frozen=True)
class Segment:
    """States ``start`` .. ``stop`` (inclusive) of candidate ``candidate``, followed forward."""

    candidate: int
    start: int
    stop: int

    @property
    def key(self) -> tuple[int, int, int]:
        return (self.candidate, self.start, self.stop)


@dataclass
class FusedRoute:
    """A route through the H-Graph: ``segments`` joined by ``bridges`` (``bridges[k]`` leaves the
    end of ``segments[k]`` and enters the start of ``segments[k + 1]``); ``length`` is its graph
    length (xy, units, without the tie-breaking penalties)."""

    segments: list[Segment]
    bridges: list[Bridge]
    length: float

    def xy(self, paths: Sequence[np.ndarray]) -> np.ndarray:
        """(n, 2) the route's states, in order, from the candidates' xy ``paths``."""
        return np.concatenate([np.asarray(paths[s.candidate])[s.start : s.stop + 1] for s in self.segments])

    @property
    def n_states(self) -> int:
        return sum(s.stop - s.start + 1 for s in self.segments)

    def describe(self, labels: Sequence[str] | None = None) -> list[dict]:
        """JSON-friendly list of the segments (candidate, its label, first and last state)."""
        out = []
        for s in self.segments:
            item = {"candidate": s.candidate, "start": s.start, "stop": s.stop}
            if labels is not None:
                item["label"] = labels[s.candidate]
            out.append(item)
        return out


@dataclass
class Verdict:
    """What a verifier says about a route.

    ``ok``: the route (or a shortcut of it) is feasible; ``failed``: index into ``route.bridges`` of
    the bridge that failed (required when not ``ok``); ``verified``: how many bridges this call
    newly checked (bridges already checked and cached are not counted again); ``payload``: the
    verifier's product for a feasible route (e.g. the executed trajectory); ``reason``: why it failed.
    """

    ok: bool
    failed: int | None = None
    verified: int = 0
    payload: object = None
    reason: str = ""


class RouteVerifier(Protocol):
    """Called with the current shortest route; returns a :class:`Verdict`."""

    def __call__(self, route: FusedRoute) -> Verdict: ...


@dataclass
class SearchOutcome:
    """Result of :meth:`HGraph.search`.

    ``status``: ``"ok"`` (``route`` passed; ``verdict`` is its verdict, None for a route without
    bridges or an unverified search), ``"no_route"`` (no route left from start to goal; cannot
    happen while a candidate is intact) or ``"budget"`` (``max_rounds`` routes were verified
    without success). Counters: ``rounds`` (verifier calls), ``bridges_verified``,
    ``bridges_rejected`` (verifications that failed), ``bridges_removed`` (bridge edges taken out
    of the graph, the rejected ones and their neighbours), ``reasons`` (one per rejection).
    """

    status: str
    route: FusedRoute | None
    verdict: Verdict | None = None
    rounds: int = 0
    bridges_verified: int = 0
    bridges_rejected: int = 0
    bridges_removed: int = 0
    reasons: list[str] = field(default_factory=list)


def _as_paths(paths) -> list[np.ndarray]:
    out = []
    for i, p in enumerate(paths):
        a = np.asarray(p, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != 2 or len(a) < 2:
            raise ValueError(f"path {i}: xy must have shape (T + 1, 2) with T >= 1, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"path {i}: xy contains NaN or inf")
        out.append(a)
    if not out:
        raise ValueError("no paths: the H-Graph needs at least one")
    return out


def radius_bridges(paths: Sequence[np.ndarray], delta: float) -> np.ndarray:
    """Unordered bridge candidates: every pair of states on different paths within ``delta``.

    Returns (B, 3): global index of the first state, of the second, and their distance (the
    global index of state ``i`` of path ``c`` is ``offsets[c] + i``). First states are excluded.
    """
    pts = np.concatenate(paths)
    owner = np.concatenate([np.full(len(p), c) for c, p in enumerate(paths)])
    local = np.concatenate([np.arange(len(p)) for p in paths])
    tree = cKDTree(pts)
    pairs = tree.query_pairs(delta, output_type="ndarray")
    if len(pairs) == 0:
        return np.empty((0, 3))
    keep = (owner[pairs[:, 0]] != owner[pairs[:, 1]]) & (local[pairs[:, 0]] > 0) & (local[pairs[:, 1]] > 0)
    pairs = pairs[keep]
    d = np.linalg.norm(pts[pairs[:, 0]] - pts[pairs[:, 1]], axis=1)
    return np.column_stack([pairs, d]) if len(pairs) else np.empty((0, 3))


def align(a: np.ndarray, b: np.ndarray, gap_cost: float) -> np.ndarray:
    """Monotone alignment of two xy paths (Needleman-Wunsch with linear gaps).

    Matching ``a[i]`` with ``b[j]`` costs their distance, leaving a state unmatched costs
    ``gap_cost``. Returns (M, 2) the matched index pairs, increasing in both columns.
    The DP runs row by row; within a row the chain of gaps is a running minimum, so each row is
    a few numpy operations (time O(len(a) len(b)), memory one int8 per cell for the back-pointers).
    Only pairs closer than twice the gap cost can be matched (two gaps cost no more), so the DP is
    confined to the index box of those pairs, which is exact.
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    g = float(gap_cost)
    near = cKDTree(a).query_ball_tree(cKDTree(b), 2.0 * g)
    rows = [i for i, js in enumerate(near) if js]
    if not rows:
        return np.empty((0, 2), dtype=np.int64)
    cols = [j for i in rows for j in near[i]]
    i0, i1, j0, j1 = rows[0], rows[-1] + 1, min(cols), max(cols) + 1
    pairs = _align_dense(a[i0:i1], b[j0:j1], g)
    return pairs + np.array([i0, j0], dtype=np.int64)


def _align_dense(a: np.ndarray, b: np.ndarray, g: float) -> np.ndarray:
    n, m = len(a), len(b)
    cost = cdist(a, b)
    ramp = g * np.arange(m + 1, dtype=np.float64)
    prev = ramp.copy()
    back = np.empty((n + 1, m + 1), dtype=np.int8)  # 0 match, 1 skip a[i], 2 skip b[j]
    back[0, :] = 2
    e = np.empty(m + 1)
    for i in range(1, n + 1):
        diag = prev[:-1] + cost[i - 1]
        up = prev[1:] + g
        e[0] = prev[0] + g
        np.minimum(diag, up, out=e[1:])
        row = ramp + np.minimum.accumulate(e - ramp)
        back[i, 0] = 1
        back[i, 1:] = np.where(row[1:] < e[1:] - 1e-12, 2, np.where(diag <= up, 0, 1))
        prev = row
    pairs = []
    i, j = n, m
    while i > 0 and j > 0:
        step = back[i, j]
        if step == 0:
            pairs.append((i - 1, j - 1))
            i, j = i - 1, j - 1
        elif step == 1:
            i -= 1
        else:
            j -= 1
    return np.array(pairs[::-1], dtype=np.int64).reshape(-1, 2)


def alignment_bridges(paths: Sequence[np.ndarray], delta: float, gap_cost: float) -> np.ndarray:
    """Unordered bridge candidates at the matched states of each pairwise alignment within ``delta``.

    Same format as :func:`radius_bridges`; first states are left out of the alignment.
    """
    offsets = np.concatenate([[0], np.cumsum([len(p) for p in paths])])
    rows = []
    for c1 in range(len(paths)):
        for c2 in range(c1 + 1, len(paths)):
            a, b = paths[c1][1:], paths[c2][1:]
            pairs = align(a, b, gap_cost)
            if not len(pairs):
                continue
            d = np.linalg.norm(a[pairs[:, 0]] - b[pairs[:, 1]], axis=1)
            near = d <= delta
            if near.any():
                rows.append(np.column_stack([offsets[c1] + 1 + pairs[near, 0], offsets[c2] + 1 + pairs[near, 1], d[near]]))
    return np.concatenate(rows) if rows else np.empty((0, 3))


class HGraph:
    """The hybrid graph of a pool of xy paths (see the module docstring).

    ``paths``: sequence of (T_c + 1, 2) xy arrays, all from the same start, each ending in the goal
    region; ``delta``: bridge neighbourhood (units); ``strategy``: ``"radius"`` or ``"alignment"``;
    ``gap_cost``: the alignment's gap cost (default ``ALIGNMENT_GAP_COST_DELTAS * delta``);
    ``bridge_penalty``: added to each bridge edge's weight (tie-breaking).
    """

    SOURCE = "source"
    GOAL = "goal"

    def __init__(self, paths, delta: float = DELTA, strategy: str = "radius", gap_cost: float | None = None,
                 bridge_penalty: float = BRIDGE_PENALTY):
        if strategy not in STRATEGIES:
            raise ValueError(f"unknown bridge strategy {strategy!r}; choose one of {STRATEGIES}")
        if not (math.isfinite(delta) and delta > 0):
            raise ValueError(f"delta must be a positive number of units, got {delta!r}")
        self.paths = _as_paths(paths)
        self.delta, self.strategy = float(delta), strategy
        self.gap_cost = float(gap_cost) if gap_cost is not None else ALIGNMENT_GAP_COST_DELTAS * self.delta
        self.bridge_penalty = float(bridge_penalty)
        self.offsets = np.concatenate([[0], np.cumsum([len(p) for p in self.paths])]).astype(np.int64)
        if strategy == "radius":
            pairs = radius_bridges(self.paths, self.delta)
        else:
            pairs = alignment_bridges(self.paths, self.delta, self.gap_cost)
        self.bridge_pairs = pairs
        self.graph = self._build(pairs)

    # ----- structure ----------------------------------------------------------------------------
    @property
    def n_states(self) -> int:
        return int(self.offsets[-1])

    @property
    def n_candidate_bridges(self) -> int:
        """Unordered pairs of states found as bridge candidates (each is two directed bridge edges)."""
        return int(len(self.bridge_pairs))

    @property
    def n_bridge_edges(self) -> int:
        """Directed bridge edges still in the graph."""
        return self.graph.number_of_edges() - self._chain_edges

    def state(self, node: int) -> State:
        c = int(np.searchsorted(self.offsets, node, side="right") - 1)
        return c, int(node - self.offsets[c])

    def node(self, state: State) -> int:
        c, i = state
        return int(self.offsets[c] + i)

    def _build(self, pairs: np.ndarray) -> nx.DiGraph:
        g = nx.DiGraph()
        chain = 0
        for c, p in enumerate(self.paths):
            base = int(self.offsets[c])
            w = np.linalg.norm(np.diff(p, axis=0), axis=1)
            g.add_weighted_edges_from(((base + i, base + i + 1, float(w[i])) for i in range(len(w))), bridge=False)
            g.add_edge(self.SOURCE, base, weight=0.0, bridge=False)
            g.add_edge(base + len(p) - 1, self.GOAL, weight=0.0, bridge=False)
            chain += len(w) + 2
        self._chain_edges = chain
        pen = self.bridge_penalty
        for u, v, d in pairs:
            u, v, d = int(u), int(v), float(d)
            g.add_edge(u, v, weight=d + pen, bridge=True, distance=d)
            g.add_edge(v, u, weight=d + pen, bridge=True, distance=d)
        return g

    # ----- routes ---------------------------------------------------------------------------------
    def shortest_route(self) -> FusedRoute | None:
        """The shortest source-to-goal route, or None if the goal cannot be reached."""
        try:
            _, nodes = nx.bidirectional_dijkstra(self.graph, self.SOURCE, self.GOAL, weight="weight")
        except nx.NetworkXNoPath:
            return None
        return self._route(nodes[1:-1])

    def _route(self, nodes: list[int]) -> FusedRoute:
        segments, bridges, length = [], [], 0.0
        c0, i0 = self.state(nodes[0])
        start = i0
        for u, v in zip(nodes[:-1], nodes[1:]):
            data = self.graph.edges[u, v]
            if data["bridge"]:
                cu, iu = self.state(u)
                cv, iv = self.state(v)
                segments.append(Segment(cu, start, iu))
                bridges.append(Bridge((cu, iu), (cv, iv), data["distance"]))
                length += data["distance"]
                start = iv
            else:
                length += data["weight"]
        cl, il = self.state(nodes[-1])
        segments.append(Segment(cl, start, il))
        return FusedRoute(segments, bridges, length)

    def remove_bridge(self, bridge: Bridge, window: int = 0) -> int:
        """Take the directed bridge out of the graph, with every bridge from the same source candidate
        to the same target candidate whose ends both lie within ``window`` states of its ends.
        Returns how many directed bridge edges were removed."""
        (cu, iu), (cv, iv) = bridge.src, bridge.dst
        removed = 0
        lo_u, hi_u = max(iu - window, 0), min(iu + window, len(self.paths[cu]) - 1)
        lo_v, hi_v = max(iv - window, 0), min(iv + window, len(self.paths[cv]) - 1)
        targets = range(self.node((cv, lo_v)), self.node((cv, hi_v)) + 1)
        for u in range(self.node((cu, lo_u)), self.node((cu, hi_u)) + 1):
            for v in targets:
                if self.graph.has_edge(u, v) and self.graph.edges[u, v]["bridge"]:
                    self.graph.remove_edge(u, v)
                    removed += 1
        return removed

    def search(self, verify: RouteVerifier | Callable[[FusedRoute], Verdict] | None = None, *,
               max_rounds: int = MAX_ROUNDS, reject_window: int = 0) -> SearchOutcome:
        """Lazy search: the shortest route whose bridges ``verify`` accepts.

        Without ``verify`` the first shortest route is returned (the geometric H-Graph). A route
        without bridges (a candidate followed from start to goal) needs no verification. Each
        failed verification removes the failed bridge (and its ``reject_window`` neighbours, see
        :meth:`remove_bridge`) before the next search. Only the bridges on the routes searched are
        ever verified.
        """
        out = SearchOutcome("ok", None)
        while True:
            route = self.shortest_route()
            if route is None:
                out.status, out.route = "no_route", None
                return out
            out.route = route
            if verify is None or not route.bridges:
                return out
            if out.rounds >= max_rounds:
                out.status = "budget"
                return out
            verdict = verify(route)
            out.rounds += 1
            out.bridges_verified += int(verdict.verified)
            if verdict.ok:
                out.verdict = verdict
                return out
            if verdict.failed is None or not 0 <= verdict.failed < len(route.bridges):
                raise RuntimeError(f"verifier rejected a route without naming one of its {len(route.bridges)} "
                                   f"bridges (failed={verdict.failed!r}, reason {verdict.reason!r})")
            out.bridges_rejected += 1
            out.reasons.append(verdict.reason)
            out.bridges_removed += self.remove_bridge(route.bridges[verdict.failed], reject_window)


@dataclass
class GeometricResult:
    """Purely geometric H-Graph result: the route (candidate indices count the kept paths, named by
    ``labels``), its xy, its length (units), the number of bridge candidates, the states of the
    route, and the inputs ``dropped`` (label, reason)."""

    route: FusedRoute
    xy: np.ndarray
    length: float
    candidate_bridges: int
    n_states: int
    labels: list = field(default_factory=list)
    dropped: list = field(default_factory=list)


def hybridize_xy(paths, delta: float = DELTA, strategy: str = "radius", **graph_kwargs) -> GeometricResult:
    """Geometric H-Graph (no dynamics, no verification): the shortest fused route through ``paths``.

    ``paths``: sequence of (T + 1, 2) xy arrays, or of candidates (anything with ``xy`` and
    optionally ``success``; unsuccessful ones are dropped as in
    :func:`~ditree_gym.hybrid.pool.prepare_pool`), sharing their first point and ending in the
    goal region. ``graph_kwargs`` go to :class:`HGraph` (``gap_cost``, ``bridge_penalty``).
    Raises :class:`~ditree_gym.hybrid.pool.PoolError` for an empty pool or nothing successful.
    """
    from ditree_gym.hybrid.pool import prepare_pool

    prepared = prepare_pool(paths, geometric=True)
    g = HGraph([c.xy for c in prepared.candidates], delta=delta, strategy=strategy, **graph_kwargs)
    route = g.shortest_route()
    assert route is not None  # every path is intact, so a route always exists
    xy = route.xy(g.paths)
    return GeometricResult(route, xy, route.length, g.n_candidate_bridges, len(xy),
                           [c.label for c in prepared.candidates], prepared.dropped)

"""H-Graph hybridization: fuse a pool of planned trajectories into one shorter executable trajectory.

    from ditree_gym.hybrid import hybridize
    result = hybridize(pool, "Shapes2")            # pool: objects with actions, snapshots, xy, success
    result.length, result.gain_vs_best_pct, result.fallback
    result.save("runs/hgraph/shapes2")             # .npz + .json

Modules: :mod:`~ditree_gym.hybrid.pool` (the input protocol, cleaning, pool files),
:mod:`~ditree_gym.hybrid.graph` (the H-Graph, bridge candidates by radius or by DP alignment, the
lazy shortest-route search, the geometric :func:`hybridize_xy`), :mod:`~ditree_gym.hybrid.bridges`
(kinodynamic verification: replay, re-tracking with the robot's pluggable tracker,
:mod:`ditree_gym.robots.tracking`), :mod:`~ditree_gym.hybrid.core`
(:func:`hybridize`, :class:`HybridConfig`), :mod:`~ditree_gym.hybrid.shortcut` (kinodynamic
shortcutting of one trajectory, alone or after H-Graph), :mod:`~ditree_gym.hybrid.result` (:class:`HybridResult`),
:mod:`~ditree_gym.hybrid.params` (tuning constants), :mod:`~ditree_gym.hybrid.plots` (the
paper-style figure and the files ``ditree-gym plan`` writes for a fused result). The H-Graph agents,
which plan a pool and fuse it, are one floor up: :mod:`ditree_gym.agents.hgraph`
(``ditree_gym.agents.make_agent("hgraph-rs")``).
"""

from ditree_gym.hybrid.bridges import ExecutedRoute, KinodynamicVerifier
from ditree_gym.hybrid.core import HybridConfig, hybridize
from ditree_gym.hybrid.graph import (STRATEGIES, Bridge, FusedRoute, GeometricResult, HGraph, RouteVerifier,
                                     SearchOutcome, Segment, Verdict, align, alignment_bridges, hybridize_xy,
                                     radius_bridges)
from ditree_gym.hybrid.pool import (CandidateLike, PoolError, PoolTrajectory, PreparedPool, load_trajectories, prepare_pool,
                                    save_pool)
from ditree_gym.hybrid.result import HybridResult, gain_pct
from ditree_gym.hybrid.shortcut import ShortcutConfig, shortcut, track_route
# The trackers live with the robots (ditree_gym.robots); re-exported here for the users of H-Graph.
from ditree_gym.robots.ant import ExpertTracker
from ditree_gym.robots.tracking import RouteFollower, Tracker

__all__ = [
    "STRATEGIES", "Bridge", "CandidateLike", "ExecutedRoute", "ExpertTracker", "FusedRoute",
    "GeometricResult", "HGraph", "HybridConfig", "HybridResult", "KinodynamicVerifier", "PoolError", "PoolTrajectory", "PreparedPool",
    "RouteFollower", "RouteVerifier", "SearchOutcome", "Segment", "Tracker", "Verdict", "align", "alignment_bridges",
    "ShortcutConfig", "gain_pct", "hybridize", "hybridize_xy", "load_trajectories", "prepare_pool", "radius_bridges",
    "save_pool", "shortcut", "track_route",
]

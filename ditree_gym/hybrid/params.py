"""Tuning constants of H-Graph hybridization, each with the reason for its value.

Units: lengths are AntMaze units, times are env steps of ``ditree_gym.params.CONTROL_DT`` (0.05 s).
Every one of them is a field of :class:`ditree_gym.hybrid.HybridConfig`, so a study can vary it.
In a maze of another scale (the car's 1 m cells against the Ant's 4 units) the lengths and speeds
named in :data:`SCALED_FIELDS` are taken as fractions of a cell (``HybridConfig.for_scale`` /
``ShortcutConfig.for_scale``, what :func:`~ditree_gym.hybrid.hybridize` and
:func:`~ditree_gym.hybrid.shortcut` use without a config): the value times ``scale / MAZE_SCALE``;
at the Ant's scale nothing is computed, the constants below are the fields, bit for bit.
"""

from __future__ import annotations

from ditree_gym.params import MAZE_SCALE
# The Ant's tracker constants live with the Ant (ditree_gym/params.py); re-exported for HybridConfig's defaults.
from ditree_gym.params import STALL_DISTANCE, STALL_NOISE, STALL_STEPS, TRACK_LOOKAHEAD, TRACK_WALL_MARGINS  # noqa: F401
from ditree_gym.planners.params import EDGE_STEPS  # noqa: F401  (re-exported: HybridConfig's default)

#: Revision of the post-processing code's behaviour (H-Graph fusion and shortcutting). Bump it with
#: any change that alters a result for the same inputs and configuration: a saved fused or shortcut
#: result is reused only when it was made by the same revision, configuration and MuJoCo version
#: (:func:`ditree_gym.hybrid.core.made_with`), never on its inputs' checksums alone.
#: Revision 2: the shortcutter's tracker retries with its carrot held off the walls (``TRACK_WALL_MARGINS``).
#: Revision 3: the tracker's expert runs in portable numerics (``ExpertPolicy.load(numerics="portable")``):
#: the same fused and shortcut trajectories on every machine; revision 2's followed the CPU.
POSTPROCESS_REVISION: int = 3

#: Bridge neighbourhood as a fraction of the maze scale: the paper's delta = 0.03 x s, so that it is
#: a fixed fraction of a cell (0.12 units at s = 4) rather than a fixed distance.
DELTA_CELLS: float = 0.03
DELTA: float = DELTA_CELLS * MAZE_SCALE  # 0.12 units

#: The per-edge budget of the planner is ``EDGE_STEPS`` env steps (the planner's own constant, 64).
#: The paper gives the bridge local planner 10 % of it; we read the budget as simulated steps, not
#: wall-clock seconds, so that a result does not depend on the machine's load. 0.1 x 64 = 6.4 -> 7
#: steps, 0.35 s, about 0.4 units of walking.
BRIDGE_BUDGET_FRACTION: float = 0.1

#: How far (units) the torso may stray from the route it re-tracks after a bridge, outside the
#: bridge window. Both the candidate's torso path and the tracker's sway by 0.2-0.3 units while
#: walking, independently, so steady tracking measured up to 0.56 units from the candidate's xy
#: (14 bridges on a crossing expert pool, after the turn-in). 0.8 is the play a 4-unit corridor
#: leaves the 1.2 disk on either side of its centre line: the executed path stays in the candidate's
#: corridor, so its collision-free neighbourhood and its length carry over. Collisions themselves
#: are always checked exactly; this only stops tracking that has lost the route.
DRIFT_TOLERANCE: float = 0.8

#: The same during the bridge window (the first ``bridge_steps`` steps after a bridge). There the
#: robot still carries the source candidate's velocity and heading: where two candidates cross at
#: about 50 degrees the ant swung out 0.38-0.63 units within those 7 steps (same 14 bridges).
#: 1.2 = 1.5 x the steady tolerance; a bridge that needs more than that is not a local connection.
BRIDGE_DRIFT_TOLERANCE: float = 1.2

#: The bridge verifier's tracker keeps the carrot on the route (no fallback). H-Graph executes the
#: geometrically shortest fused route and keeps the first that verifies; with the fallback the first
#: one verified more often (0 bridges rejected instead of 10-18 on RaceTrack, Boxes3, RandXLarge3)
#: but its wider turns made the result longer on two of the three (RaceTrack 1.117 -> 1.124 x the
#: bound, RandXLarge3 1.093 -> 1.111; Boxes3 1.066 either way), where rejecting such a bridge lets
#: the search find a route that executes shorter.
VERIFIER_WALL_MARGINS: tuple = (None,)

#: Step budget of a re-tracked segment: ``bridge_steps + length / (MIN_TRACK_SPEED * CONTROL_DT)
#: + TRACK_GRACE_STEPS``. The expert walks 1.2-1.4 units/s; a third of that still counts as
#: following the route, slower means it is stuck (turning on the spot, wedged against the route).
MIN_TRACK_SPEED: float = 0.4
TRACK_GRACE_STEPS: int = 20

#: Added to the weight of every bridge edge: a bridge must save at least this much length to be
#: taken. Geometrically a bridge is free, kinodynamically it is not: it hands the rest of the route
#: from exact replay to re-tracking, which turns and sways on its own (on a crossing expert pool the
#: re-tracked part executed 0.6 units longer than its graph length), and the start of every pool is
#: a cluster of near-identical states (the ant at rest) where hopping between candidates saves
#: hundredths of a unit. One delta (0.12 at scale 4) makes the search ignore savings below the
#: neighbourhood size itself; reported graph lengths never include it.
BRIDGE_PENALTY: float = DELTA
#: The same as a multiple of delta, for mazes of another scale (1 delta: the reason above).
BRIDGE_PENALTY_DELTAS: float = 1.0

#: Gap cost of the dynamic-programming alignment (``strategy="alignment"``), as a multiple of delta.
#: Matching two states costs their distance, skipping one costs this: a pair closer than twice the
#: gap cost is matched rather than skipped, so 1.0 x delta aligns exactly the pairs that could be
#: bridges (d <= delta) and leaves the detours of one path unmatched against the other.
ALIGNMENT_GAP_COST_DELTAS: float = 1.0

#: When a bridge fails verification, the bridges between the same two candidates within this many
#: states of both of its ends go with it. Neighbouring states are 0.05 s apart (about 0.06 units at
#: walking speed, half of delta), so those bridges are the same connection shifted by a step and
#: fail for the same reason; without this the lazy search walks through them one simulation at a
#: time. 2 states removes about the 5 x 5 block around the failure, under a quarter unit each way.
REJECT_WINDOW: int = 2

#: Most bridged routes simulated per hybridization before giving up and keeping the best candidate.
#: A round costs one shortest-path search and at most one re-tracked segment (a few hundred steps,
#: well under a second); 200 rounds bounds a pathological pool to a few minutes.
MAX_ROUNDS: int = 200

#: Tolerance (qpos/qvel units) within which all candidates must share the start state: they are
#: replayed from one start, and every planner run starts from the scenario's exact reset state.
START_TOLERANCE: float = 1e-6

# ----- kinodynamic shortcutting (ditree_gym.hybrid.shortcut) -------------------------------------

#: Shortcut attempts per trajectory. An attempt re-executes the trajectory from its first state to
#: the goal (a few hundred to 2,000 steps, 1-10 s here), so the budget is counted in attempts, not
#: seconds: a result then does not depend on the machine's load. Most of the gain comes from the
#: first attempts (measured on the best factorial candidates: Narrow saved 0.79 units on the
#: whole-path attempt, then 0.07, 0.04 and 0.09 on random pairs; RaceTrack 4.88, then 0.52 and
#: 0.14), so a handful of attempts is enough; 8 keeps a 15-scenario comparison within an hour here.
SHORTCUT_ROUNDS: int = 8

#: Of those, the attempts after the first that keep a prefix (up to 1/4, 1/2, 3/4 of the length)
#: and re-route the rest to the end: where the whole-path attempt fails at one tight spot (the
#: tracker collides at a corner near the start), a later start skips it.
SHORTCUT_SUFFIX_ATTEMPTS: int = 3

#: Extra clearance (units, beyond the 1.2 collision disk) of the route a shortcut tracks, tried in
#: this order. The tracker's pure pursuit cuts corners by up to its look-ahead and the torso sways
#: 0.2-0.3 units, so a route at exactly 1.2 from a corner collides; measured on the best candidates
#: of Narrow, Shapes, RandHugeMedium2 and RaceTrack, tracking the inflated geodesic reached the goal
#: on 3 of 4 at +0.3 and 4 of 4 at +0.6 (and +0.3 is the shorter where both work).
SHORTCUT_MARGINS: tuple = (0.3, 0.6)

#: Two states closer than this many steps (1 s of walking, about 1.3 units) are not worth a
#: shortcut: the ant's sway alone changes a re-executed path by more than such a connection saves.
SHORTCUT_MIN_GAP: int = 20

#: A pair is simulated only when its local route is at least this much (units) shorter than the
#: trajectory between the two states; below it the tracking noise (the executed length of a re-tracked
#: route differs from the route's own by about +-0.5 %) decides, not the shortcut. Half a delta.
SHORTCUT_MIN_SAVING_DELTAS: float = 0.5
SHORTCUT_MIN_SAVING: float = SHORTCUT_MIN_SAVING_DELTAS * DELTA

#: Steps after the shortcut's first state during which the wider ``BRIDGE_DRIFT_TOLERANCE`` applies:
#: the ant still carries its old heading and speed, as after a bridge; the bridge window's length,
#: ceil(BRIDGE_BUDGET_FRACTION x EDGE_STEPS) = 7 steps.
SHORTCUT_TURN_STEPS: int = 7

#: Random pairs drawn per attempt to find one with a clear, shorter local route (geometry only, cheap).
SHORTCUT_PAIR_DRAWS: int = 200

# ----- other maze scales ---------------------------------------------------------------------------

#: The fields of :class:`~ditree_gym.hybrid.HybridConfig` (``"hgraph"``) and
#: :class:`~ditree_gym.hybrid.ShortcutConfig` (``"shortcut"``) whose defaults above are Ant lengths
#: (units) or speeds (units/s): in a maze of cell side ``scale`` their defaults are the same fraction
#: of a cell (times ``scale / MAZE_SCALE``), because each was chosen against the Ant's corridor, cell
#: and sway, which scale with the maze. The penalty and the minimal saving are taken as their
#: multiples of delta (``BRIDGE_PENALTY_DELTAS``, ``SHORTCUT_MIN_SAVING_DELTAS``) times
#: ``DELTA_CELLS * scale``. Step counts (grace, gap, turn, bridge budget) are not scaled: they are
#: the planner's steps, which every robot counts the same way (64 per edge). Measured on the car only
#: as far as ``tests/test_car_agents.py`` goes (its pools fuse and shortcut to the goal).
SCALED_FIELDS: dict = {
    "hgraph": ("drift_tolerance", "bridge_drift_tolerance", "min_track_speed"),
    "shortcut": ("margins", "drift_tolerance", "turn_tolerance", "min_track_speed"),
}


def scaled_defaults(kind: str, scale: float) -> dict:
    """The defaults of ``kind``'s (``"hgraph"`` / ``"shortcut"``) Ant-length fields in a maze of cell
    side ``scale``; empty at the Ant's ``MAZE_SCALE`` (the constants themselves apply)."""
    scale = float(scale)
    if scale == MAZE_SCALE:
        return {}
    f = scale / MAZE_SCALE
    ant = {"drift_tolerance": DRIFT_TOLERANCE, "bridge_drift_tolerance": BRIDGE_DRIFT_TOLERANCE,
           "turn_tolerance": BRIDGE_DRIFT_TOLERANCE, "min_track_speed": MIN_TRACK_SPEED, "margins": SHORTCUT_MARGINS}
    out = {k: (tuple(m * f for m in ant[k]) if k == "margins" else ant[k] * f) for k in SCALED_FIELDS[kind]}
    delta = DELTA_CELLS * scale
    if kind == "hgraph":
        out["bridge_penalty"] = BRIDGE_PENALTY_DELTAS * delta
    else:
        out["min_saving"] = SHORTCUT_MIN_SAVING_DELTAS * delta
    return out

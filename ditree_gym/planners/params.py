"""Every tuning constant of the planner layer, each with the reason for its value.

Lengths are maze units, times wall-clock seconds unless a name says steps (env steps of
``ditree_gym.params.CONTROL_DT`` = 0.05 s). Agents' inference-time parameters (seed, DGB, RS,
budget) are not here: they live in the TOML presets of the top-level ``planners/`` folder.
"""

from __future__ import annotations

#: Env steps per RRT edge: the robot's own (``RobotSpec.edge_steps``); the Ant's, with its reason, is in
#: ``ditree_gym/params.py``.
from ditree_gym.params import EDGE_STEPS  # noqa: F401  (re-exported)

#: Edges grown side by side. Proposer queries of all live edges go to the sampler as one batch and
#: the learned sampler's cost per query falls about 2.5x from batch 1 to batch 64 (see DESIGN.md),
#: while a larger batch lets more edges start from a tree that does not yet hold the edges still
#: in flight (at most ``EDGE_BATCH - 1`` of them). 16 takes most of the batching gain while the
#: in-flight edges stay a small fraction of a tree of hundreds to thousands of nodes.
EDGE_BATCH: int = 16

#: Side of a cell of the nearest-neighbour grid hash over tree xy. Half a maze cell: an edge moves
#: the torso about 3.5 units, so consecutive nodes land one or two grid cells apart, and a query
#: near the tree finishes within the first ring or two (a ring costs 8 r Python dict lookups);
#: a query far from a sparse tree falls back to a vectorised scan (see ``nearest.GridNearest``).
NN_CELL: float = 2.0

#: The classical peer's control: one uniform draw in [-1, 1]^8 held for this many env steps
#: (0.4 s), then the next (OMPL's control planners hold a sampled control for a duration). Measured
#: with 240 edges at DGB 0 from the centre of an open 7 x 7-cell room, 2 seeds: a new draw every
#: step reached 78-81 one-unit cells but flipped so often that only 111-113 edges survived; holding
#: 8 steps reached 73-80 cells with 140-151 surviving edges; 16 and 32 steps flip less but the ant
#: covers less ground (61-62 and 35-37 cells), and one torque held for a whole edge only folds
#: the legs into a fixed pose. 8 keeps the coverage of per-step draws with a quarter fewer
#: discarded edges.
UNIFORM_HOLD_STEPS: int = 8

#: Absolute tolerance on replayed states when the replay is not bit-identical to the planner's
#: states. The propagation model is exact (identical states are expected and recorded as
#: ``replay_identical``); anything beyond 1e-9 units / rad would be a real divergence, far above
#: float64 rounding over thousands of steps (about 1e-12) and far below any physical effect.
REPLAY_ATOL: float = 1e-9

#: Planner revisions (``KinodynamicRRT(revision=...)``): what a seed means. A revision changes which
#: trajectory a seed gives, so it is part of a run's identity (``params["planner_revision"]``,
#: recorded from revision 2 on; a run without the key, every committed result, is revision 1).
#:
#: 1. The committed study's planner: ``EDGE_BATCH`` edges in flight, each refilled slot choosing its
#:    node from the tree as it stands (edges still in flight are not in it); a node stays a
#:    candidate of the nearest-node search forever.
#: 2. The tree grows one edge at a time (batch 1): every iteration's nearest node is chosen from a
#:    tree that holds the outcome of every earlier iteration (the textbook RRT's one extension per
#:    iteration; the paper does not say how many edges grow side by side); and, beyond the paper,
#:    a node from which ``RETIRE_AFTER_FAILURES`` edges collided or flipped leaves the nearest-node
#:    search (it stays in the tree).
#:
#: Why revision 2 (issue 22; seed 42, DGB 0.85, RS 1, portable sampler; each comparison side by side
#: in one run of ``benchmarks/speed.py``): at DGB 0.85 about 13 of every 16 refills of revision 1
#: start from the same node toward the goal, so its tree grows in generations of 16 near-duplicate
#: edges, and the depth of the tree, not the number of edges, sets the time to a solution.
#: Narrow, Shapes2, Boxes2 and RandLarge2 grown one edge at a time simulated 9-10x fewer env steps
#: and reached the goal in 0.45-0.5x the CPU time (1.6-1.9x the sampler calls, each about a third of
#: the cost of a call at batch 16). Alone, one edge at a time can stall where the node nearest the
#: goal sits against a wall: Narrow, seed 142, 208 of 223 edges collided, most within a few steps,
#: every goal-biased iteration starting from that node again (1197 sampler calls); retiring a node
#: after 3 failed edges: 570 calls (after 2: 565, but Narrow seed 42 went from 490 to 621 as useful
#: nodes were retired; after 5: 614), the other five problems tried unchanged. Revision 2 against
#: revision 1 at seed 142 (Narrow, Shapes2, Boxes2, RandLarge2, RandHugeEasy; 60 CPU-s): 5 of 5
#: solved against 4, median time to the first solution 6.9 against 24.9 CPU-s, 1,301 env steps
#: per solution against 17,880; its paths are 3% shorter to 17% longer (one candidate edge per iteration
#: instead of the best of about 13 near-duplicates).
#: On the whole benchmark (15 scenarios x seeds 42/142/242, 120 CPU-s, ``results/speed/speed.md``) it
#: solves fewer: 27/45 against revision 1's 41/45 (median TTS 11.7 against 29.3 CPU-s); it stalls
#: where the node nearest the goal sits in a large maze's dead end. Hence opt-in, not the default.
#: Tried and dropped: 4 edges in flight (0.6-0.8x the CPU time of 16, above one edge at a time on all four), and keeping
#: the valid prefix of a colliding edge as a node, as OMPL's control planners do (Boxes2: 2.5x the
#: CPU time: the prefixes end near walls, where the goal-biased queries keep starting edges that
#: collide).
PLANNER_REVISIONS: tuple[int, ...] = (1, 2)
#: The revision a planner gets when none is named: 1, the one the committed study, the presets and
#: the digest table were planned with (a new revision is chosen explicitly, and recorded).
DEFAULT_PLANNER_REVISION: int = 1

#: Revision 2: failed edges (collision or flip) from one node after which the node leaves the
#: nearest-node search (measured above: 3).
RETIRE_AFTER_FAILURES: int = 3

#: Guided planning's lead (``planners/guidance.py``): its grid spacing ``LEAD_RESOLUTION`` and its
#: look-ahead ``LEAD_LOOKAHEAD`` are lengths of the robot's workspace, so each robot has its own
#: (``RobotSpec.lead_resolution`` / ``lead_lookahead``); the Ant's, measured, are in ``ditree_gym/params.py``.
from ditree_gym.params import LEAD_LOOKAHEAD, LEAD_RESOLUTION  # noqa: E402,F401  (re-exported: the Ant's)

#: Guided planning: greedy edges grown from one node (the node of least cost-to-go) before it leaves
#: the greedy choice, as ``RETIRE_AFTER_FAILURES`` counts failed edges: without it a node whose
#: edges succeed but end farther from the goal would be chosen forever. Not tuned.
GUIDED_TRIES: int = 3

#: Guided planning: Euler steps of the flow sampler's generation in the guided agents (``guided``,
#: ``guided-seeds``; :func:`~ditree_gym.planners.proposer.with_euler_steps`, applied by the agents'
#: planner builder), against the sampler's own 2 (``sampler/params.py``, chosen in closed loop
#: without a tree, where one step lost corridors: 62% against 73%). With a lead the corridor is the
#: lead's job, and one step halves each query's network cost; it is also DiTree's own AntMaze setting
#: (one flow-matching step at planning time). Measured on the 15 scenarios at 60 CPU-s, one
#: process, median CPU seconds to the first solution and length / bound, 2 steps -> 1 step: seed 42
#: with ``flow-torch`` 2.73 -> 1.98 and 1.232 -> 1.192; seed 142 with the portable ``flow`` on the
#: first 10 scenarios, faster on 9 of 10 and shorter on 10 of 10 (Shapes 5.34 -> 3.96 CPU-s, RandLarge3
#: 6.32 -> 2.22). Executing 4 actions per query instead of 2 was faster again (1.59 CPU-s) but
#: longer (1.264), and the paper's action horizon stays (``GUIDED_ACTION_HORIZON``).
GUIDED_EULER_STEPS: int = 1

#: Guided planning: actions of each predicted chunk (64) that the guided agents execute before the next
#: sampler call (:func:`~ditree_gym.planners.proposer.with_action_horizon`, applied by the agents'
#: planner builder; a value other than the sampler's own ``ACTION_HORIZON``, ``sampler/params.py``, is
#: recorded in the proposer's identity). Kept at the sampler's 2: a longer horizon saves sampler calls
#: only at the cost of longer first solutions. Measured (issue 31) with ``benchmarks/speed.py`` arms
#: ``guided-h<k>``, 15 scenarios x seeds 42/142/242, 120 CPU-s, one process per run, side by side on
#: a shared 2-core machine; per-problem medians against horizon 2: 3 actions 45/45 solved, 0.96x the
#: CPU time to the first solution, 1.021x the length (longer on 31 of 45; length / goal-region bound
#: 1.213 against 1.192); 4 actions 45/45, 0.81x the time (calls per solution 622 against 829) but
#: 1.047x the length (longer on 39 of 45; 1.253). Longer open-loop stretches steer worse: about twice
#: the collided edges (a mean of 21 and 18 per plan against 9) and paths of more env steps (1,280 and
#: 1,480 per solution against 1,170). On Narrow and Shapes2 (seed 42) 6 actions took 1.5x the time for
#: 1.34x the length, and 8 solved neither in 120 CPU-s (Narrow: 1,532 of 2,443 edges
#: collided), nor did 16 on Narrow (its edges survive, but the ant hardly advances: a path of 10
#: units after 2,634 edges).
from ditree_gym.params import GUIDED_ACTION_HORIZON  # noqa: E402,F401  (the Ant's, kept there: robots/ant.py reads it)

#: Policy MPC (``ditree_gym/planners/mpc.py``, agent ``policy-mpc``): env steps after which an attempt that has
#: neither reached the goal nor collided or flipped is restarted from the start (250 s of motion).
#: About twice what the policy needs on the benchmark's longest problem: the flow sampler steered to
#: the goal took 18-24 env steps per unit of the geodesic to the goal region in 10 successful
#: attempts (an open 12 x 5-cell room along both axes, 5 seeds; Narrow 2 and Shapes2 3 seeds),
#: so Shapes' 107 units take at most about 2,570 steps; an attempt still going after twice that has
#: lost its way. Timeouts are rare: over Narrow, Shapes2 and RandLarge3 (seed 42, 30 CPU-s each) all
#: 71 failed attempts ended in a collision, the longest after 616 steps, so the value only bounds
#: a policy that stalls or circles, at little cost to one that does not.
MPC_TIMEOUT_STEPS: int = 5000

"""Every tuning constant of the planner layer, each with the reason for its value.

Lengths are maze units, times wall-clock seconds unless a name says steps (env steps of
``ditree_gym.params.CONTROL_DT`` = 0.05 s). Agents' inference-time parameters (seed, DGB, RS,
budget) are not here: they live in the TOML presets of the top-level ``planners/`` folder.
"""

from __future__ import annotations

#: Env steps per RRT edge: DiTree's AntMaze configuration grows edges of 64 steps, equal to the
#: paper's 64-action prediction horizon, so one learned proposal could cover a whole edge. At the
#: ant's 1.1-1.2 units/s an edge walks about 3.5 units, a little under one 4-unit maze cell, short
#: enough that a corridor corner is never skipped inside one edge.
EDGE_STEPS: int = 64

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

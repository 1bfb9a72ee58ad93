"""Tuning constants of the flow-matching sampler, each with the reason for its value.

The model architecture itself is recorded in the checkpoint's metadata (see ``model.py``); these
are the defaults training starts from and the conventions planning relies on.
"""

from __future__ import annotations

#: Actions per proposal: the paper's prediction horizon.
CHUNK: int = 64

#: Actions executed from each proposal before the next query: the paper's action horizon.
ACTION_HORIZON: int = 2

#: Proprioceptive states the model sees (the newest and two before it), as in DiTree's AntMaze
#: configuration: three states give velocity *changes*, i.e. the phase of the gait.
HISTORY: int = 3

#: Target distance is squashed as ``tanh(d / TARGET_SCALE)``: one maze cell. Closer than a cell the
#: model sees how close; beyond two cells (0.96) all targets look "far", which is what a local
#: sampler should care about (an RRT target is often across the maze).
TARGET_SCALE: float = 4.0

#: Hindsight targets during training: the torso xy this many steps after the chunk starts, drawn
#: uniformly. 24 steps (1.2 s, about 1.4 units of walking) is the shortest offset whose direction is
#: not dominated by gait sway; 320 steps (16 s, 15-20 units) reaches around corners, so the model
#: learns that a far target behind a wall is approached along the corridor, not into the wall.
HINDSIGHT_MIN: int = 24
HINDSIGHT_MAX: int = 320

#: Euler steps of the velocity field for a full generation from noise (RS = 1). Edits from a warm
#: start integrate a fraction RS of the interval with ``ceil(RS * EULER_STEPS)`` steps. Measured with
#: the shipped model, RS = 1, 100 episodes each (``evaluate --euler-steps``): 1 / 2 / 4 steps reached
#: 100 / 100 / 100 % on open floor and 62 / 73 / 65 % in corridors, at 5,200 / 3,600 / 2,200 queries/s
#: (batch 64, one thread). Two steps are as good as four at 1.6x the throughput; one loses corridors.
EULER_STEPS: int = 2

#: Warm-start noise scale sigma_0, in units of each joint's action standard deviation in the data:
#: sigma_t = sigma_0 (1 - t / H). Half a standard deviation keeps the warm start recognisably the
#: steering command while giving RS = 0 a spread of edges to choose from (not tuned: with it the
#: warm start alone reaches 21% of open-floor goals, see docs/sampler_card.md).
WARM_START_SIGMA0: float = 0.5

#: Ridge penalty of the least-squares fits of the steering map and the proxy model, relative to
#: the mean diagonal of the normal matrix: only there to keep nearly collinear features (the joint
#: angles of a gait) from producing huge coefficients.
STEERING_RIDGE: float = 1e-3

"""Every tuning constant of the environment layer, each with the reason for its value.

Units: lengths are AntMaze units (the MuJoCo world's metres); one maze cell is
``MAZE_SCALE`` units wide. Times are simulated seconds.

Planners and later layers import these names instead of writing the numbers again;
environments accept most of them as keyword arguments so that a study can vary them.
"""

from __future__ import annotations

#: Side of one maze cell. The paper and DiTree use gymnasium-robotics' AntMaze scale ``s = 4``.
MAZE_SCALE: float = 4.0

#: Wall height as a fraction of ``MAZE_SCALE`` (gymnasium-robotics' AntMaze value, 0.5 -> walls 2 units tall).
MAZE_HEIGHT: float = 0.5

#: The goal is reached when the torso centre is within this many cells of it. DiTree counts
#: success within ``0.45 * s``; gymnasium-robotics writes a bare 0.45 *units*, which is ten
#: times tighter than the benchmark the paper uses, so we follow DiTree.
SUCCESS_RADIUS_CELLS: float = 0.45
SUCCESS_RADIUS: float = SUCCESS_RADIUS_CELLS * MAZE_SCALE  # 1.8 units
#: Environments accept a ``success_radius`` in ``(0, MAZE_SCALE / 2)`` (half a cell, 2 units): then
#: the goal region lies inside the goal cell, so "success" means reaching that cell and never a
#: neighbour of it, and the start, whose cell centre is at least a whole cell from the goal's, is
#: outside the region (a radius of 1000 would end the first step in success). ``scenario_summary``'s
#: goal-region bound relies on the same fact (the goal cell's wall faces lie half a cell away).

#: The ant is a disk of this radius against the walls (DiTree's AntMaze value). It must exceed the
#: ant's largest 3-D reach from the torso centre plus MuJoCo's contact margin (measured 1.18 + 0.01
#: within the joint limits, see ``tests/test_planning.py``): then a state whose disk is clear of
#: every wall can have no wall contact, and propagating in a model without walls is exact.
COLLISION_RADIUS: float = 1.2
#: Environments accept a ``collision_radius`` in ``(0, MAZE_SCALE / 2)``: a free cell's centre lies
#: half a cell from the faces of its wall neighbours, so a disk of half a cell or more already
#: touches the walls at the start of a one-cell corridor, leaves ``position_noise`` no room, and
#: breaks ``MazeMap.shortest_cell_path``'s promise that moving between adjacent free cell centres is
#: collision-free. A radius below the reach above is accepted (the environment simulates the walls,
#: a study may count contacts with a thinner disk), but wall-free propagation is then no longer
#: exact, so the planners refuse any environment whose radius is not ``COLLISION_RADIUS``.

#: The ant has flipped when the z-component of its torso's up axis falls below this value, i.e.
#: the torso z-axis points below the horizon. DiTree counts a flip as a collision.
FLIP_UP_Z: float = 0.0
#: Environments accept a ``flip_up_z`` in ``[-1, 1)``: it is a cosine, -1 turns the flip test off, and
#: 1 would count every state that is not perfectly level as a flip, ending the first step.

#: MuJoCo steps per action. The AntMaze Ant runs at dt = 0.01 s with frame skip 5, i.e. 20 Hz control;
#: planners, datasets and the gym environment all share this value.
FRAME_SKIP: int = 5

#: Simulated seconds per action: ant.xml's 0.01 s MuJoCo step times ``FRAME_SKIP``.
CONTROL_DT: float = 0.01 * FRAME_SKIP

#: Local occupancy map around the robot: the paper's 20 x 20 cells. At 0.5 units per cell the map
#: covers 10 x 10 units (2.5 maze cells), so a wall within 5 units ahead is visible, about 4 s of
#: walking at the ant's 1.1-1.2 units/s, and a wall face is sampled by 8 map cells.
LOCAL_MAP_SIZE: int = 20
LOCAL_MAP_RESOLUTION: float = 0.5

#: The revision of the environments' semantics (dynamics, spaces, rewards, episode ends): bumped
#: whenever they change, carried in each environment's ``metadata["revision"]`` and recorded by every
#: saved result (see ``ditree_gym/envs/registration.py`` and the CHANGELOG).
ENV_REVISION: int = 1

#: Episode limit of the registered environments (10,000 steps = 500 s simulated). Generous on
#: purpose: the longest trajectory the paper reports is about 2,300 states, and a planned
#: trajectory replayed through ``evaluate_policy`` must never be cut off by the time limit.
MAX_EPISODE_STEPS: int = 10_000

#: Arc samples per convex wall corner in the geodesic lower bound (a quarter circle of radius
#: ``COLLISION_RADIUS``). With 16 the bound sits at most (pi/2) r (1 - cos(pi/64)) = 2.3e-3 units
#: below the true geodesic per wrapped corner, while the largest maze still builds in ~0.25 s.
GEODESIC_ARC_SAMPLES: int = 16

"""Every tuning constant of the Ant and its environments, each with the reason for its value.

Units: lengths are AntMaze units (the MuJoCo world's metres); one maze cell is
``MAZE_SCALE`` units wide. Times are simulated seconds.

The environments accept most of them as keyword arguments so that a study can vary them; the
Ant's robot spec (``ditree_gym/robots/ant.py``) hands the rest to the layers above: its edge length,
its route tracker's constants and its guided lead's lengths, which another robot sets for itself.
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

# ----- the Ant's route tracker (H-Graph's bridges, the shortcut: ditree_gym/robots/ant.py) -----

#: Pure-pursuit look-ahead of the re-tracking controller, units: the maze navigator's measured
#: best (0.8: on 30 random-maze navigations 0.5 / 0.8 / 2.5 reached 22 / 25 / 11 goals).
TRACK_LOOKAHEAD: float = 0.8

#: The tracker's attempts: first the carrot on the route, then held 0.45, then 0.6 units beyond the
#: collision disk off the walls (a carrot closer is moved up the clearance gradient, as far as the
#: corridor allows); the first attempt that follows the route is kept. Candidates' routes graze the
#: walls (their disk clears by 0.05-0.1 units in the corridor mazes) and pure pursuit cuts the
#: inside of every turn: tracking each of the 15 factorial best candidates' own route from its
#: start reached the goal 6 times with the carrot on the route (mean tracked / own length 1.001),
#: 14 times with a margin of 0.45 (1.011; 1 of the 4 hardest at 0.3) and 14 with 0.6 (1.015; a
#: 4-unit corridor leaves at most 0.8), the misses differing; with the three in turn, 15 of 15
#: (1.010). A margin costs length where the route alone works, so it is the fallback, not the rule.
#: The shortcutter uses them (it keeps an execution only if it is shorter).
TRACK_WALL_MARGINS: tuple = (None, 0.45, 0.6)

#: The expert has rest points (the navigator measured 2 of 100 noise-free runs frozen beside their
#: carrot): when the torso moved less than ``STALL_DISTANCE`` in ``STALL_STEPS`` steps, Gaussian
#: action noise of ``STALL_NOISE`` is added for ``STALL_STEPS`` steps (the navigator's values).
STALL_STEPS: int = 20
STALL_DISTANCE: float = 0.05
STALL_NOISE: float = 0.1

#: Env steps per RRT edge (the Ant's ``RobotSpec.edge_steps``): DiTree's AntMaze configuration grows edges of 64 steps, equal to the
#: paper's 64-action prediction horizon, so one learned proposal could cover a whole edge. At the
#: ant's 1.1-1.2 units/s an edge walks about 3.5 units, a little under one 4-unit maze cell, short
#: enough that a corridor corner is never skipped inside one edge.
EDGE_STEPS: int = 64

#: Guided planning's lead (``KinodynamicRRT(guided=True)``, ``planners/guidance.py``; the Ant's ``RobotSpec.lead_resolution``):
#: spacing of the fine grid the lead's cost-to-go is computed on. 0.5 units, 8 points per 4-unit
#: cell: the collision disk (radius 1.2) leaves a free strip 1.6 units wide in a one-cell corridor,
#: three or four grid points across. Measured (one process, CPU seconds): building the lead takes
#: 3 ms (Narrow) to 22 ms (RandHugeEasy, 31 x 31 cells, 61,504 points), one ``lead_target`` 0.7 ms
#: (an edge costs about 0.25 CPU-s: 32 sampler calls and 64 env steps); the cost-to-go from the start is 4-6% above
#: the geodesic bound (Narrow 36.9 / 35.4, Shapes2 41.9 / 39.4, Boxes2 68.2 / 64.3: the
#: 8-connected grid's detours), close enough to rank nodes.
LEAD_RESOLUTION: float = 0.5

#: Guided planning: route length ahead of a node at which its lead target lies, then pulled back to
#: the farthest route point in line of sight. 8 units, two cells: an edge walks about 3.5 units
#: (``EDGE_STEPS``), so the target stays ahead of the whole edge, and a corner two cells ahead is
#: already seen around. Measured (seed 42, 60 CPU-s, CPU seconds to the first solution / edges):
#: RaceTrack 13.6 / 52 at 4 units, 12.7 / 42 at 8, 12.9 / 45 at 12; Boxes2 8.5 / 32, 6.2 / 23,
#: 6.6 / 25. One seed each: a first sweep, not a tuning.
LEAD_LOOKAHEAD: float = 8.0

#: Actions of each predicted chunk the guided agents execute per sampler call on the Ant (2, the
#: sampler's own): the measurement behind it is in ``ditree_gym/planners/params.py``, which
#: re-exports it; here so that the Ant's robot spec reads it without importing the planners.
GUIDED_ACTION_HORIZON: int = 2

"""ditree-gym: diffusion-guided kinodynamic planning with H-Graph hybridization on the MuJoCo AntMaze.

``import ditree_gym`` registers one Gymnasium environment per benchmark scenario::

    import gymnasium as gym
    import ditree_gym
    env = gym.make("DiTreeAntMaze-Shapes2")
"""

__version__ = "0.1.0"

import os as _os

# Offscreen rendering on headless machines: MuJoCo picks its OpenGL backend when it is first
# imported, so the default has to be in place before any submodule imports it.
if "MUJOCO_GL" not in _os.environ and not _os.environ.get("DISPLAY"):
    _os.environ["MUJOCO_GL"] = "egl"

from ditree_gym.envs import MazeError, MazeMap, Scenario, get_scenario, load_scenarios, make_scenario
from ditree_gym.envs.registration import register_all
from ditree_gym.params import ENV_REVISION

ENV_IDS = tuple(register_all())

__all__ = ["ENV_IDS", "ENV_REVISION", "MazeError", "MazeMap", "Scenario", "get_scenario", "load_scenarios",
           "make_scenario", "__version__"]

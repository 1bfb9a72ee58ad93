"""ditree-gym: diffusion-guided kinodynamic planning with H-Graph hybridization on the MuJoCo AntMaze.

``import ditree_gym`` registers one Gymnasium environment per benchmark scenario::

    import gymnasium as gym
    import ditree_gym
    env = gym.make("DiTreeAntMaze-Shapes2")
"""

__version__ = "0.1.0"

from ditree_gym.envs import MazeError, MazeMap, Scenario, get_scenario, load_scenarios, make_scenario
from ditree_gym.envs.registration import ENV_REVISION, register_all

ENV_IDS = tuple(register_all())

__all__ = ["ENV_IDS", "ENV_REVISION", "MazeError", "MazeMap", "Scenario", "get_scenario", "load_scenarios",
           "make_scenario", "__version__"]

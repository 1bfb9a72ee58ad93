"""Environment layer: maze data and geometry, scenarios, state validity, propagation, the gym env."""

from ditree_gym.envs.maze import MazeError, MazeMap
from ditree_gym.envs.scenarios import Scenario, get_scenario, load_scenarios, make_scenario

__all__ = ["MazeError", "MazeMap", "Scenario", "get_scenario", "load_scenarios", "make_scenario"]

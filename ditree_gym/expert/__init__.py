"""Goal-reaching Ant locomotion expert (stable-baselines3 PPO) for recording AntMaze demonstrations.

* :mod:`ditree_gym.expert.goal_env` -- the open-floor training environment, its tuning constants
  and :func:`expert_observation`, the policy's observation builder;
* :mod:`ditree_gym.expert.policy` -- :class:`ExpertPolicy`, loader of the shipped artifact
  (``ditree_gym/assets/expert/``);
* :mod:`ditree_gym.expert.train` and :mod:`ditree_gym.expert.evaluate` -- command-line training and
  open-floor evaluation.
"""

from ditree_gym.expert.goal_env import expert_observation
from ditree_gym.expert.policy import ExpertLoadError, ExpertPolicy

__all__ = ["ExpertLoadError", "ExpertPolicy", "expert_observation"]

"""Registration of every scenario as a Gymnasium environment, in one place.

Ids are unversioned, ``DiTreeAntMaze-<Scenario>``, so that ``gym.make("DiTreeAntMaze-Shapes2")``
resolves without a warning: Gymnasium warns when an unversioned ``make`` falls back to the latest
of several versions, and refuses to register a versioned and an unversioned id of the same name.

How versions evolve: the semantics behind the ids are numbered by ``ENV_REVISION`` (defined in
:mod:`ditree_gym.params`, below the environments that carry it, and handed on here), which the
environments carry in ``metadata["revision"]`` and saved results record. A change to dynamics,
spaces, rewards or episode ends bumps it and goes into the README's list; the previous behaviour
stays reachable through the environment's keyword arguments, never through copied classes.
"""

from __future__ import annotations

import gymnasium as gym

from ditree_gym.envs.scenarios import load_scenarios
from ditree_gym.params import ENV_REVISION, MAX_EPISODE_STEPS

ENV_PREFIX = "DiTreeAntMaze-"
ENTRY_POINT = "ditree_gym.envs.ant_maze:DiTreeAntMazeEnv"

__all__ = ["ENTRY_POINT", "ENV_PREFIX", "ENV_REVISION", "env_id", "register_all"]


def env_id(scenario_name: str) -> str:
    return f"{ENV_PREFIX}{scenario_name}"


def register_all() -> list[str]:
    """Register one id per row of ``envs/scenarios.csv`` plus ``DiTreeAntMaze-Custom``; idempotent."""
    ids = []
    for name in load_scenarios():
        ids.append(_register(env_id(name), {"scenario": name}))
    ids.append(_register(env_id("Custom"), {}))
    return ids


def _register(id_: str, kwargs: dict) -> str:
    if id_ not in gym.registry:
        gym.register(id=id_, entry_point=ENTRY_POINT, kwargs=kwargs, max_episode_steps=MAX_EPISODE_STEPS)
    return id_

"""Registration of every scenario as a Gymnasium environment of every robot, in one place.

Ids are unversioned, ``DiTreeAntMaze-<Scenario>`` (the Ant) and ``DiTreeCarMaze-<Scenario>`` (the car), so that ``gym.make("DiTreeAntMaze-Shapes2")``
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

#: The car's episode limit: the Ant's in simulated time (10,000 steps of 0.05 s = 500 s) at the
#: car's 0.02 s per step. A literal, so that ``import ditree_gym`` does not import the car (nor
#: MuJoCo); ``tests/test_car_env.py`` checks it against both robots' step times.
CAR_MAX_EPISODE_STEPS: int = 25_000

#: Every robot's environments: robot name -> (id prefix, entry point, max episode steps). Each
#: robot gets one id per row of ``envs/scenarios.csv`` plus ``<prefix>Custom``.
ROBOT_ENVS: dict[str, tuple[str, str, int]] = {
    "ant": ("DiTreeAntMaze-", "ditree_gym.envs.ant_maze:DiTreeAntMazeEnv", MAX_EPISODE_STEPS),
    "car": ("DiTreeCarMaze-", "ditree_gym.envs.car_maze:DiTreeCarMazeEnv", CAR_MAX_EPISODE_STEPS),
}

ENV_PREFIX, ENTRY_POINT, _ = ROBOT_ENVS["ant"]

__all__ = ["CAR_MAX_EPISODE_STEPS", "ENTRY_POINT", "ENV_PREFIX", "ENV_REVISION", "ROBOT_ENVS", "env_id",
           "register_all"]


def env_id(scenario_name: str, robot: str = "ant") -> str:
    return f"{ROBOT_ENVS[robot][0]}{scenario_name}"


def register_all() -> list[str]:
    """Register, for every robot of :data:`ROBOT_ENVS`, one id per row of ``envs/scenarios.csv``
    plus ``<prefix>Custom`` (``DiTreeAntMaze-Custom``, ``DiTreeCarMaze-Custom``); idempotent."""
    ids = []
    for robot, (_, entry_point, max_steps) in ROBOT_ENVS.items():
        for name in [*load_scenarios(), "Custom"]:
            kwargs = {} if name == "Custom" else {"scenario": name}
            ids.append(_register(env_id(name, robot), entry_point, kwargs, max_steps))
    return ids


def _register(id_: str, entry_point: str, kwargs: dict, max_episode_steps: int) -> str:
    if id_ not in gym.registry:
        gym.register(id=id_, entry_point=entry_point, kwargs=kwargs, max_episode_steps=max_episode_steps)
    return id_

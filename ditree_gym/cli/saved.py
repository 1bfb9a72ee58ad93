"""Saved results read back by name: what ``ditree-gym video`` shows, without planning.

:func:`saved_results` finds the results that paths name (stems, files or folders), :func:`load_saved`
reads one (a :class:`~ditree_gym.planners.results.PlanResult` or an H-Graph
:class:`~ditree_gym.hybrid.HybridResult`, by its sidecar), :func:`scenario_of` names the scenario it
was planned in and :func:`robot_of` the robot that planned it.
"""

from __future__ import annotations

from pathlib import Path

from ditree_gym import store
from ditree_gym.envs.scenarios import get_scenario
from ditree_gym.hybrid.result import FORMAT as HYBRID_FORMAT
from ditree_gym.hybrid.result import HybridResult
from ditree_gym.planners.results import PlanResult, ResultLoadError
from ditree_gym.store import Stem
from ditree_gym.study.catalogue import MANIFEST

#: Sidecars in a result folder that are not results: a pool's summary, a study's manifest.
_NOT_RESULTS = {"summary.json", MANIFEST}


def load_saved(path, replay: bool = True):
    """A saved result by its stem or either file: a PlanResult or, for a H-Graph sidecar, a
    HybridResult (its pair read and verified once, :func:`ditree_gym.store.read`, then handed to the
    owner's ``from_saved``). Compact files rebuild their states (and xy) by replay; ``replay=False``
    gives PlanResults without snapshots, and without xy unless the file holds it."""
    saved = store.read(path, "result", ResultLoadError)
    if saved.sidecar.get("format") == HYBRID_FORMAT:
        return HybridResult.from_saved(saved)
    return PlanResult.from_saved(saved, replay=replay)


def saved_results(paths) -> list[tuple[str, Path]]:
    """(label, stem) of every saved result named by ``paths``: result stems or files, or folders
    (every ``<label>.json`` with its ``.npz`` beside it), in order, each once."""
    out: list[tuple[str, Path]] = []
    for p in map(Path, paths):
        if p.is_dir():
            stems = sorted(j.with_suffix("") for j in p.glob("*.json")
                           if j.name not in _NOT_RESULTS and j.with_suffix(".npz").is_file())
            if not stems:
                raise ValueError(f"{p}: no saved results (<label>.json with <label>.npz) in this folder")
        else:
            stem = Stem.of(p)
            if not (stem.json.is_file() and stem.npz.is_file()):
                raise ValueError(f"{p}: no saved result there (need {stem.name}.json and {stem.name}.npz)")
            stems = [stem.path]
        for s in stems:
            if s not in [t for _, t in out]:
                out.append((s.name, s))
    return out


def scenario_of(result):
    """The Scenario a loaded PlanResult or HybridResult was planned in (a registered one)."""
    name = getattr(result, "scenario", None) if not hasattr(result, "params") else result.params.get("scenario")
    if not name:
        raise ValueError("the result does not name its scenario")
    return get_scenario(name)


def robot_of(result):
    """The live robot that planned a loaded PlanResult or HybridResult (its ``params["robot"]``, a
    HybridResult's ``robot``; none: the Ant), in :func:`scenario_of` as that robot plans it (the car's
    maze at 1 m cells): what a video of it draws."""
    from ditree_gym.robots.base import as_robot, robot_spec

    return as_robot(scenario_of(result), robot_spec(result.robot))

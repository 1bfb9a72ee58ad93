"""H-Graph agents: a pool agent's candidates, fused into one trajectory by H-Graph hybridization.

    agent = make_hgraph_agent("hgraph-factorial", proposer="uniform", budget=60)   # planners/hgraph-factorial.toml
    result = agent.plan("Shapes2", out="runs/hgraph")   # -> HybridResult; the pool is agent.pool_result
    agent.predict(obs)                                   # the fused actions, stable-baselines3 style

The same agents come from the one entry point, ``ditree_gym.agents.make_agent("hgraph-rs", ...)``,
and the command line, ``ditree-gym plan --agent hgraph-rs`` (which also writes the figure and the
video of :mod:`ditree_gym.hybrid.plots`).

:class:`HGraphAgent` wraps any pool agent of :mod:`ditree_gym.agents.ditree` (factorial, seed-only,
DGB-only, RS sweep): it plans the pool with it (same budgets, same files, resumable), then calls
:func:`~ditree_gym.hybrid.hybridize` with the pool's single-run reference (the paper's baseline) as
``baseline_length``, and the pool agent's edge length as the per-edge budget the bridge local
planner gets a fraction of. Presets ``planners/hgraph-<name>.toml`` name the pool agent
(``pool_agent``, whose own preset supplies the runs) and the hybridization parameters
(``[params.hgraph]``, fields of :class:`~ditree_gym.hybrid.HybridConfig`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, fields
from pathlib import Path

import numpy as np

from ditree_gym._io import sha256_file
from ditree_gym.agents.base import Agent, agent_from_preset, resolve_problem
from ditree_gym.agents.ditree import POOL_AGENTS
from ditree_gym.hybrid.core import HybridConfig, hybridize, made_with
from ditree_gym.hybrid.pool import PoolError
from ditree_gym.hybrid.result import HybridResult, saved_hybrid
from ditree_gym.planners.presets import PresetError, load_preset
from ditree_gym.robots.base import as_robot, robot_spec
from ditree_gym.store import Stem


class HGraphAgent(Agent):
    """A pool agent followed by H-Graph hybridization (see the module docstring).

    ``pool_agent``: a pool agent instance, or the name of its preset (then ``pool_overrides`` are
    its constructor arguments: ``proposer``, ``budget``, ``seeds``, ...); ``hgraph``: a
    :class:`HybridConfig` or a dict of its fields (``edge_steps`` defaults to the pool agent's);
    ``tracker``: the re-tracking controller (default: the robot's, for the Ant the shipped expert);
    ``name``: the agent's name (default ``hgraph-<pool agent>``). The robot is the pool agent's
    (``robot``): it plans the pool, executes the fused route and replays it.

    :meth:`plan` returns a :class:`HybridResult`. When the pool has no successful candidate there is
    nothing to fuse: the result then has ``status="no_pool"``, no actions and a NaN length. The
    pools planned are kept: ``pool_result`` (the last) and ``pool_results`` (by scenario name).
    Ctrl-C while the pool plans keeps its finished candidates (and its ``summary.json``, marked
    interrupted) and is raised again: a partial pool is not hybridized (a rerun resumes it).
    """

    name = "hgraph"
    pool = False

    def __init__(self, pool_agent: "str | Agent" = "factorial", hgraph: "HybridConfig | dict | None" = None, *,
                 tracker=None, name: str | None = None, **pool_overrides):
        if isinstance(pool_agent, str):
            inner = pool_agent_from_preset(pool_agent, **pool_overrides)
        elif pool_overrides:
            raise TypeError(f"pool agent given as an instance: pass its parameters to it, not {sorted(pool_overrides)}")
        else:
            inner = pool_agent
        if not isinstance(inner, Agent) or not inner.pool:
            raise ValueError(f"H-Graph needs a pool agent ({', '.join(POOL_AGENTS)}); "
                             f"{getattr(inner, 'name', inner)!r} plans a single run")
        self._given = None  # the fields given (a dict agent): the others follow each scenario's maze scale
        if isinstance(hgraph, HybridConfig):
            cfg = hgraph
        else:
            given = dict(hgraph or {})
            known = {f.name for f in fields(HybridConfig)}
            unknown = set(given) - known
            if unknown:
                raise ValueError(f"unknown H-Graph parameters {sorted(unknown)}; known: {sorted(known)}")
            cfg = HybridConfig(**{"edge_steps": inner.edge_steps, **given})
            self._given = {"edge_steps": inner.edge_steps, **given}
        self.inner, self.hybrid_config, self.tracker = inner, cfg, tracker
        self.name = name or f"hgraph-{inner.name}"
        # Proposer, budget, edge length, batch, robot and progress are the pool agent's (planning is delegated to it).
        super().__init__(proposer=inner.make_proposer, budget=inner.budget, edge_steps=inner.edge_steps, batch=inner.batch,
                         revision=inner.revision, physics_threads=inner.physics_threads, robot=inner.robot,
                         progress=inner.progress)
        self.proposer_name = inner.proposer_name
        self._robot_given, self._edge_steps_arg = inner._robot_given, inner._edge_steps_arg  # the pool agent's, given or not
        self.pool_result = None
        self.pool_results: dict = {}

    def candidates(self):
        return self.inner.candidates()

    def reference(self) -> str | None:
        return self.inner.reference()

    def config(self) -> dict:
        return dict(self.inner.config(), agent=self.name, pool_agent=self.inner.name, hgraph=asdict(self.hybrid_config))

    def plan(self, problem, budget=None, *, iterations: int | None = None, out=None,
             progress: bool | None = None) -> HybridResult:
        """Plan the pool (as the pool agent would: ``out/<scenario>/<label>.{npz,json}``, resumable),
        then hybridize it; with ``out`` the result is saved as ``out/<scenario>/<agent name>.{npz,json}``."""
        self.inner._take_robot(problem)  # an environment of another robot: both plan it (or refuse it)
        self._take_robot(problem)
        scenario = resolve_problem(problem)
        cfg = self.config_for(scenario)
        pool = self.inner.plan(scenario, budget, iterations=iterations, out=out, progress=progress)
        self.pool_result = self.pool_results[scenario.name] = pool
        if pool.interrupted:
            raise KeyboardInterrupt
        baseline = pool.statistics()["reference_length"]
        stem = None if out is None else Path(out) / scenario.name / self.name
        identity = self._made_from(pool, Path(out) / scenario.name, cfg) if out is not None else None
        # A fused result saved by the same code from the same candidates is reused, as planning resumes.
        result = None if identity is None else saved_hybrid(
            stem, identity, scenario=scenario, candidate_lengths={c.label: c.length for c in pool.candidates if c.success})
        if result is None:
            try:
                result = hybridize(pool.candidates, scenario, cfg, baseline_length=baseline,
                                   tracker=self.tracker, robot=self.robot)
            except PoolError as err:
                result = _no_pool(as_robot(scenario, self.robot), pool, cfg, baseline, str(err))
            if stem is not None:
                result.save(stem, extra=identity)
        self.result = result
        self._cursor = None
        return result


    def config_for(self, scenario) -> HybridConfig:
        """The :class:`HybridConfig` this agent fuses ``scenario``'s pool with: the one it was given,
        or (given as a dict) its fields with the others at the defaults of the robot's maze scale
        (:meth:`HybridConfig.for_scale`: ``hybrid_config`` itself at the Ant's scale)."""
        if self._given is None or self.robot == robot_spec():  # the Ant plans its 4-unit mazes only
            return self.hybrid_config
        scale = as_robot(scenario, self.robot).maze.scale
        return HybridConfig.for_scale(scale, **self._given)

    def _made_from(self, pool, folder: Path, cfg: HybridConfig | None = None) -> dict | None:
        """What a saved fused result must record to be reused: its candidates' array files' SHA-256, the
        code and config that fused them (:func:`~ditree_gym.hybrid.result.saved_hybrid` also checks its
        candidates' labels and lengths against the pool's); None (never reused) with a caller's own
        tracker, which no record can name, without a successful candidate, or while one has no saved files."""
        if self.tracker is not None:
            return None
        ok = [c for c in pool.candidates if c.success]
        npz = [Stem(folder / c.label).npz for c in ok]
        if not ok or not all(p.is_file() for p in npz):  # nothing fused (no_pool) costs nothing to make again
            return None
        inputs = {c.label: sha256_file(p) for c, p in zip(ok, npz)}
        return {"inputs": inputs, "made_with": made_with(self.hybrid_config if cfg is None else cfg)}


def _no_pool(robot, pool, cfg: HybridConfig, baseline, reason: str) -> HybridResult:
    """The result of a pool with nothing to fuse (``robot``: the live robot of its scenario): no
    actions, the robot's start state, a NaN length."""
    scenario = robot.scenario
    return HybridResult(actions=np.zeros((0, robot.action_dim)), snapshots=robot.start_state()[None], length=math.nan,
                        status="no_pool", fallback=True, fallback_reason=reason, source="", scenario=scenario.name,
                        strategy=cfg.strategy, delta=cfg.delta_for(scenario), bridge_steps=cfg.bridge_steps, n_candidates=len(pool.candidates),
                        labels=[c.label for c in pool.candidates], baseline_length=baseline,
                        robot=robot.record().get("robot"))


def pool_agent_from_preset(name: str, preset_folder=None, **overrides) -> Agent:
    """The pool agent ``name`` (one of :data:`~ditree_gym.agents.ditree.POOL_AGENTS`) with the parameters of
    its preset, then ``overrides``; any other name is a ValueError (H-Graph fuses pools only)."""
    if name not in POOL_AGENTS:
        raise ValueError(f"H-Graph needs a pool agent ({', '.join(POOL_AGENTS)}); {name!r} is not one "
                         f"(a single run, or no agent of that name)")
    return agent_from_preset(POOL_AGENTS[name], name, preset_folder, **overrides)


def make_hgraph_agent(name: str = "hgraph-factorial", *, preset_folder=None, hgraph: dict | None = None,
                      tracker=None, **pool_overrides) -> HGraphAgent:
    """The H-Graph agent of preset ``planners/<name>.toml``; ``hgraph`` entries replace the preset's
    ``[params.hgraph]`` ones, other keyword arguments go to the pool agent (``proposer``, ``budget``, ...)."""
    preset = load_preset(name, preset_folder)
    params = dict(preset["params"])
    pool_agent = params.pop("pool_agent", None)
    if not isinstance(pool_agent, str):
        raise PresetError(f"preset {name!r}: [params] must name the pool agent, e.g. pool_agent = \"factorial\"")
    merged = dict(params.pop("hgraph", {}) or {}, **(hgraph or {}))
    inner = pool_agent_from_preset(pool_agent, preset_folder, **dict(params, **pool_overrides))
    return HGraphAgent(inner, merged, tracker=tracker, name=name)

"""H-Graph agents: a pool agent's candidates, fused into one trajectory by H-Graph hybridization.

    agent = make_hgraph_agent("hgraph-factorial", proposer="uniform", budget=60)   # planners/hgraph-factorial.toml
    result = agent.plan("Shapes2", out="runs/hgraph")   # -> HybridResult; the pool is agent.pool_result
    agent.predict(obs)                                   # the fused actions, stable-baselines3 style

The same agents come from the one entry point, ``ditree_gym.planners.make_agent("hgraph-rs", ...)``,
and the command line, ``ditree-gym plan --agent hgraph-rs`` (which also writes the figure and the
video of :mod:`ditree_gym.hybrid.plots`).

:class:`HGraphAgent` wraps any pool agent of :mod:`ditree_gym.planners.agents` (factorial, seed-only,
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

from ditree_gym.hybrid.core import HybridConfig, hybridize
from ditree_gym.hybrid.pool import PoolError
from ditree_gym.hybrid.result import HybridResult
from ditree_gym.planners.agents import Agent, make_agent, resolve_problem
from ditree_gym.planners.presets import PresetError, load_preset


class HGraphAgent(Agent):
    """A pool agent followed by H-Graph hybridization (see the module docstring).

    ``pool_agent``: a pool agent instance, or the name of its preset (then ``pool_overrides`` are
    its constructor arguments: ``proposer``, ``budget``, ``seeds``, ...); ``hgraph``: a
    :class:`HybridConfig` or a dict of its fields (``edge_steps`` defaults to the pool agent's);
    ``tracker``: the re-tracking controller (default: the shipped expert); ``name``: the agent's
    name (default ``hgraph-<pool agent>``).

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
            inner = make_agent(pool_agent, **pool_overrides)
        elif pool_overrides:
            raise TypeError(f"pool agent given as an instance: pass its parameters to it, not {sorted(pool_overrides)}")
        else:
            inner = pool_agent
        if not isinstance(inner, Agent) or not inner.pool:
            raise ValueError(f"H-Graph needs a pool agent (factorial, seed-only, dgb-only, rs-sweep); "
                             f"{getattr(inner, 'name', inner)!r} plans a single run")
        if isinstance(hgraph, HybridConfig):
            cfg = hgraph
        else:
            given = dict(hgraph or {})
            known = {f.name for f in fields(HybridConfig)}
            unknown = set(given) - known
            if unknown:
                raise ValueError(f"unknown H-Graph parameters {sorted(unknown)}; known: {sorted(known)}")
            cfg = HybridConfig(**{"edge_steps": inner.edge_steps, **given})
        self.inner, self.hybrid_config, self.tracker = inner, cfg, tracker
        self.name = name or f"hgraph-{inner.name}"
        # What Agent.__init__ sets, shared with the pool agent (planning is delegated to it).
        self.proposer_name, self.make_proposer = inner.proposer_name, inner.make_proposer
        self.budget, self.edge_steps, self.batch, self.progress = inner.budget, inner.edge_steps, inner.batch, inner.progress
        self.result = None
        self.pool_result = None
        self.pool_results: dict = {}
        self._cursor = None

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
        scenario = resolve_problem(problem)
        pool = self.inner.plan(scenario, budget, iterations=iterations, out=out, progress=progress)
        self.pool_result = self.pool_results[scenario.name] = pool
        if pool.interrupted:
            raise KeyboardInterrupt
        baseline = pool.statistics()["reference_length"]
        try:
            result = hybridize(pool.candidates, scenario, self.hybrid_config, baseline_length=baseline, tracker=self.tracker)
        except PoolError as err:
            result = _no_pool(scenario, pool, self.hybrid_config, baseline, str(err))
        if out is not None:
            result.save(Path(out) / scenario.name / self.name)
        self.result = result
        self._cursor = None
        return result


def _no_pool(scenario, pool, cfg: HybridConfig, baseline, reason: str) -> HybridResult:
    from ditree_gym.envs.dynamics import AntDynamics

    start = AntDynamics().initial_snapshot(scenario.start_xy)
    return HybridResult(actions=np.zeros((0, 8)), snapshots=start[None], length=math.nan, status="no_pool",
                        fallback=True, fallback_reason=reason, source="", scenario=scenario.name, strategy=cfg.strategy,
                        delta=cfg.delta_for(scenario), bridge_steps=cfg.bridge_steps, n_candidates=len(pool.candidates),
                        labels=[c.label for c in pool.candidates], baseline_length=baseline)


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
    inner = make_agent(pool_agent, preset_folder=preset_folder, **dict(params, **pool_overrides))
    return HGraphAgent(inner, merged, tracker=tracker, name=name)

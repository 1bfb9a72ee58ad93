"""The benchmarks' logic (``benchmarks/*.py`` are thin scripts over it), one module per benchmark family,
and what they share: the table order and number formatting.

A benchmark's runs are plan jobs of the one runner (:mod:`ditree_gym.runner`;
:func:`~ditree_gym.agents.registry.plan_job_of`, reused by the agents' rule,
:func:`~ditree_gym.agents.registry.reuse_plan`), their rows computed on the driver from each run's
sidecar; its derived rows are JSON-only jobs (``Product(None, {...})``) whose identity records what
they were made from, made again when that changed (``stale="redo"``).

Modules: :mod:`~ditree_gym.bench.peers` (DiTree against OMPL's planners), :mod:`~ditree_gym.bench.ompl_steps`
(where OMPL's propagations go), :mod:`~ditree_gym.bench.peer_pools` (H-Graph on the peers' pools),
:mod:`~ditree_gym.bench.equal_compute` (a pool and H-Graph against one long run) and
:mod:`~ditree_gym.bench.postprocess` (shortcut and H-Graph against the bound).

Row jobs that read saved results (the study's pools, the peers' runs, the plan jobs' products just
written) read them from disk, where the driver wrote or found them: they run on the local backend
(this machine's processes), not on a Ray cluster without shared storage.
"""

from __future__ import annotations

import math

from ditree_gym.envs.scenarios import load_scenarios


def table_scenarios() -> list[str]:
    """The 15 benchmark scenarios in the paper's table order (the registry's order)."""
    return list(load_scenarios())


def fmt(x, digits: int = 3, *, missing: str = "-", infinite: str | None = None) -> str:
    """``x`` with ``digits`` decimals; ``missing`` for None or NaN, ``infinite`` for +-inf (default: ``missing``)."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return missing
    if isinstance(x, float) and math.isinf(x):
        return missing if infinite is None else infinite
    return f"{x:.{digits}f}"

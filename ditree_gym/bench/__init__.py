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

:func:`check_run_settings` refuses a ``--workers`` or ``--out`` the runner could not use as a
command-line error, before any work, instead of a traceback from the runner; :func:`at_least_one`
is the argparse type of a count that must not be zero.
"""

from __future__ import annotations

import argparse
import math

from ditree_gym.envs.scenarios import load_scenarios


def table_scenarios() -> list[str]:
    """The 15 benchmark scenarios in the paper's table order (the registry's order)."""
    return list(load_scenarios())


def at_least_one(text: str) -> int:
    """An argparse ``type``: an integer of at least 1 (a count of repeats, plans, rows), else a usage error."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer of at least 1, got {text!r}")
    return value


def check_run_settings(parser, workers, out) -> None:
    """``parser.error`` (exit 2, with the usage) for a ``--workers`` this machine cannot run side by side
    (:func:`ditree_gym.runner.check_settings`' rule) or an ``--out`` that is not a folder that can be
    written (created if missing). Called after the benchmark's other checks, before anything runs."""
    from ditree_gym import runner
    from ditree_gym._io import check_out_folder

    try:
        runner.check_settings([], workers, "local", None)
    except runner.RunnerError as err:
        parser.error(f"--workers {workers}: {err}")
    try:
        check_out_folder(out)
    except (TypeError, ValueError) as err:
        parser.error(f"--out {out}: {err}")


def fmt(x, digits: int = 3, *, missing: str = "-", infinite: str | None = None) -> str:
    """``x`` with ``digits`` decimals; ``missing`` for None or NaN, ``infinite`` for +-inf (default: ``missing``)."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return missing
    if isinstance(x, float) and math.isinf(x):
        return missing if infinite is None else infinite
    return f"{x:.{digits}f}"

"""Checking a study folder against its own files: candidates planned again from scratch, pools fused again.

A committed study is a claim that its candidates are what this code plans. :func:`verify_study`
tests the claim on a sample: each chosen candidate is planned again in a fresh process, full length,
from nothing but its run settings (the study's preset, its seed, DGB, RS), and compared bit for bit
with the saved one (actions, status, iterations, tree size and every count of the search); each
chosen pool is fused again from the saved candidates and compared with the saved fused result.
``ditree-gym study verify`` is the command line.

**Why the budget is replaced by a recorded cut.** A candidate is planned under CPU seconds (the
paper's budget), and a CPU-second budget stops a run at a point that depends on the machine: a
candidate that found the goal after 118 of 120 CPU-s here may run out of time on a slower machine,
and one that ran out here may find the goal on a faster one. Every run records how many times it
asked its clock whether its time was spent (``time_polls``); the replan gets
:func:`~ditree_gym.budget.reproduction_budget`, whose clock runs out at exactly that poll (a run
that ended otherwise gets one poll more than it made, which it never reaches). With portable
numerics (:mod:`ditree_gym.numerics`) nothing else about a run depends on the machine, so the replan
is the same run cut at the same point, on any CPU. What the clock would have done here is reported
beside it, not hidden: ``budget_here`` says when this machine, under the study's own CPU budget,
would have cut the candidate elsewhere (a success whose replan needed more CPU seconds than the
budget, a time-out whose replan reached its cut in fewer).

:func:`compare_candidate` is also the comparison of two study folders (a study planned from scratch
against the committed one: ``tests/test_study_reproduction.py``).
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ditree_gym import runner, store
from ditree_gym._io import check_out_folder, write_json
from ditree_gym.budget import reproduction_budget
from ditree_gym.planners.results import (PlanResult, ResultLoadError, describe_mismatch, identity_mismatch,
                                         read_sidecar)
from ditree_gym.study.catalogue import MANIFEST, PLANNED_STUDIES, POOLS, VERIFY_OUT, VERIFY_POOLS, VERIFY_SAMPLE

#: What a candidate planned again must reproduce exactly: the summary fields a seed fixes, and the
#: counts of the search that a seed fixes too (``time_polls``: where its clock was asked; the rest
#: of ``stats``, and every time, depend on the machine).
SAME_FIELDS = ("success", "status", "steps", "iterations", "tree_size")
SAME_STATS = ("rounds", "proposer_calls", "edges_kept", "edges_collided", "edges_flipped", "edges_abandoned",
              "nodes_retired", "env_steps", "time_polls")
#: The report ``verify_study`` writes into its output folder.
REPORT = "verify.json"


class VerifyError(ValueError):
    """A verification that cannot run as asked (no such study folder, a candidate the code no longer plans)."""


def actions_sha256(actions: np.ndarray) -> str:
    """sha256 of ``actions`` (T, A) as little-endian float64, C order (the digest table's, :mod:`ditree_gym.digests`)."""
    return hashlib.sha256(np.ascontiguousarray(np.asarray(actions, dtype="<f8")).tobytes()).hexdigest()


@dataclass(frozen=True)
class Candidate:
    """One saved candidate of a study folder: ``<root>/<study>/<scenario>/<label>``."""

    study: str
    scenario: str
    label: str

    @property
    def key(self) -> str:
        return f"{self.study}/{self.scenario}/{self.label}"


def saved_candidates(root, studies: Iterable[str], scenarios: Iterable[str], robot=None) -> list[Candidate]:
    """The candidates of ``studies`` on ``scenarios`` saved under ``root``, in the manifests' order
    (scenario-major); a :class:`VerifyError` naming a study without its folder, or one planned for
    another robot than ``robot`` (a name or spec; None: any)."""
    from ditree_gym.study.analysis import StudyFolderError, read_manifest

    out = []
    for study in studies:
        try:
            labels = read_manifest(root, study, robot)["candidates"]
        except StudyFolderError as err:
            raise VerifyError(str(err)) from None
        out += [Candidate(study, sc, lab) for sc in scenarios for lab in labels
                if store.Stem(Path(root) / study / sc / lab).json.is_file()]
    return out


def choose(items: list, sample: int | None, seed: int) -> list:
    """``sample`` of ``items`` drawn without replacement by ``seed`` (all of them when None), in their own order."""
    if sample is None or sample >= len(items):
        return list(items)
    picked = np.random.default_rng(seed).choice(len(items), size=sample, replace=False)
    return [items[i] for i in sorted(picked)]


def compare_candidate(mine, ref) -> list[str]:
    """What differs between two saved candidates (stems; read and checked, not replayed): one line each
    of :data:`SAME_FIELDS`, :data:`SAME_STATS` and the actions' bits (empty: the same run to the bit)."""
    a, b = (PlanResult.load(stem, replay=False) for stem in (mine, ref))
    out = [f"{k}: {getattr(a, k)!r}, saved {getattr(b, k)!r}" for k in SAME_FIELDS if getattr(a, k) != getattr(b, k)]
    out += [f"stats.{k}: {a.stats.get(k)!r}, saved {b.stats.get(k)!r}" for k in SAME_STATS
            if k in b.stats and a.stats.get(k) != b.stats.get(k)]
    da, db = actions_sha256(a.actions), actions_sha256(b.actions)
    if da != db:
        out.append(f"actions: sha256 {da[:16]} ({len(a.actions)} steps), saved {db[:16]} ({len(b.actions)} steps)")
    return out


def budget_here(sidecar: dict, budget_seconds: float | None) -> str | None:
    """Where this machine's CPU clock, under the study's own budget, would have cut a replanned candidate
    otherwise (``sidecar``: the replan's): None when it would not have (or the study had no time budget)."""
    if budget_seconds is None:
        return None
    stats = sidecar["stats"]
    if sidecar["status"] == "goal" and stats["cpu_time_to_solution"] > budget_seconds:
        return (f"found the goal after {stats['cpu_time_to_solution']:.1f} CPU-s here: under the study's "
                f"{budget_seconds:g} CPU-s it would have run out of time on this machine")
    if sidecar["status"] == "time" and stats["cpu_time"] < budget_seconds:
        return (f"reached its recorded cut after {stats['cpu_time']:.1f} CPU-s here: under the study's "
                f"{budget_seconds:g} CPU-s it would have planned on on this machine")
    return None


def reproduction_job(root, cand: Candidate, robot=None) -> runner.Job:
    """The plan job that plans ``cand`` again to its recorded cut (key: its own ``study/scenario/label``).

    The run is rebuilt from the study's preset and robot (``robot``: the study's, as its manifest
    names it; None: the Ant), never from the saved file; its identity under the study's budget must
    be the saved one (else this code plans another run, and a comparison would say nothing): a
    :class:`VerifyError` naming what differs."""
    from ditree_gym.agents.registry import plan_job_of
    from ditree_gym.envs.scenarios import get_scenario
    from ditree_gym.study.planning import study_agent

    stem = Path(root) / cand.key
    try:
        saved = read_sidecar(stem)
    except ResultLoadError as err:
        raise VerifyError(str(err)) from None
    agent = study_agent(cand.study, robot)
    spec = next((c for c in agent.candidates() if c.label == cand.label), None)
    if spec is None:
        raise VerifyError(f"{stem}: the preset of study {cand.study!r} has no candidate {cand.label!r}")
    params, stats = saved["params"], saved["stats"]
    if "time_polls" not in stats:
        raise VerifyError(f"{stem} records no time polls (planned before they were recorded): where its clock cut it "
                          f"cannot be replayed")
    cut = reproduction_budget(params, saved["status"], stats["time_polls"])
    job = plan_job_of(agent, get_scenario(cand.scenario), spec, cut, cand.key)
    differ = identity_mismatch({**params, **cut.record()}, job.identity["params"])
    if differ:
        raise VerifyError(f"{stem} is not the run this code plans for it ({describe_mismatch(differ)}): it was planned "
                          f"by another version of the sampler, planner or MuJoCo")
    return job


def _saved_fused(root, pool: str, scenario: str) -> Path:
    return Path(root) / POOLS[pool].study / scenario / POOLS[pool].fused


def saved_pools(root, studies: Iterable[str], scenarios: Iterable[str]) -> list[tuple[str, str]]:
    """``(pool, scenario)`` of every fused result saved under ``root`` for the pools of ``studies``."""
    return [(pool, sc) for pool, p in POOLS.items() if p.study in studies for sc in scenarios
            if store.Stem(_saved_fused(root, pool, sc)).json.is_file()]


def compare_fused(mine, ref) -> list[str]:
    """What differs between two saved fused results (stems, replayed on loading): length and actions' bits."""
    from ditree_gym.hybrid.result import HybridResult

    a, b = HybridResult.load(mine), HybridResult.load(ref)
    out = [] if a.length == b.length else [f"length: {a.length!r}, saved {b.length!r}"]
    da, db = actions_sha256(a.actions), actions_sha256(b.actions)
    if da != db:
        out.append(f"actions: sha256 {da[:16]} ({len(a.actions)} steps), saved {db[:16]} ({len(b.actions)} steps)")
    return out


def verify_study(root, out=VERIFY_OUT, *, studies: Iterable[str] | None = None,
                 scenarios: Iterable[str] | None = None, sample: int | None = VERIFY_SAMPLE,
                 pools: int | None = VERIFY_POOLS,
                 seed: int = 0, max_cpu: float | None = None, workers: int = 1, progress: bool | None = None,
                 robot=None) -> dict:
    """Plan a sample of ``root``'s candidates again from scratch and fuse a sample of its pools again; compare.

    ``studies``: planned studies to draw from (default: every one the folder holds); ``robot`` (a
    name or spec; None: the folder's own): the robot they must have been planned for, a
    :class:`VerifyError` otherwise (the replans plan the robot the manifests name);
    ``scenarios``: names (default all 15); ``sample``: candidates drawn by ``seed`` (None: every one),
    among those that took at most ``max_cpu`` CPU seconds when planned (None: any); ``pools``: fused
    results drawn by ``seed`` (None: every one; 0: none); ``workers``: processes planning side by side.
    The replans go to ``<out>/<study>/<scenario>/<label>`` (a rerun reuses them), the fused results to
    ``<out>/fused/``, the report to ``<out>/verify.json``. Returns the report: ``candidates`` and ``pools``
    (one row each: key, ``same`` and what ``differ``s; a candidate's CPU seconds saved and here, and
    :func:`budget_here`), ``identical`` (every row the same).
    """
    from ditree_gym.agents.registry import reuse_plan
    from ditree_gym.envs.scenarios import get_scenario
    from ditree_gym.study.analysis import StudyFolderError, fuse, read_manifest, study_robot
    from ditree_gym.study.planning import resolve_scenarios

    if not Path(root).is_dir():
        raise VerifyError(f"{root}: no such study folder")
    if studies is None:  # the planned studies the folder holds
        studies = [s for s in PLANNED_STUDIES if (Path(root) / s / MANIFEST).is_file()]
        if not studies:
            raise VerifyError(f"{root} is not a study folder: it holds none of {', '.join(f'{s}/{MANIFEST}' for s in PLANNED_STUDIES)}")
    studies = list(dict.fromkeys(studies))
    unknown = [s for s in studies if s not in PLANNED_STUDIES]
    if unknown or not studies:
        raise VerifyError(f"unknown planned study {', '.join(map(repr, unknown)) or '(none given)'}; known: "
                          f"{', '.join(PLANNED_STUDIES)}")
    for name, value in (("sample", sample), ("pools", pools)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 0):
            raise VerifyError(f"{name} must be a count (0 or more) or None for every one, got {value!r}")
    if max_cpu is not None and not (isinstance(max_cpu, (int, float)) and max_cpu > 0):
        raise VerifyError(f"max_cpu must be a positive number of CPU seconds, got {max_cpu!r}")
    names = [s.name for s in resolve_scenarios(scenarios)]
    out = check_out_folder(out)
    if out.resolve() == Path(root).resolve():
        raise VerifyError(f"--out {out} is the study folder verified: the replans would replace its candidates")

    pool = saved_candidates(root, studies, names, robot)
    try:  # the one robot of the studies verified (a manifest each, read and checked by saved_candidates)
        spec = study_robot({st: read_manifest(root, st) for st in studies})
    except StudyFolderError as err:
        raise VerifyError(str(err)) from None
    if max_cpu is not None:
        pool = [c for c in pool if read_sidecar(Path(root) / c.key)["stats"]["cpu_time"] <= max_cpu]
    chosen = choose(pool, sample, seed)
    jobs = [reproduction_job(root, c, spec) for c in chosen]  # every one checked before the first is planned
    fused_pools = choose(saved_pools(root, studies, names), pools, seed)

    rows = []
    if jobs:
        res = runner.run_all(jobs, out, workers=workers, reuse=reuse_plan, progress=progress, desc="verify")
        if res["interrupted"]:
            raise KeyboardInterrupt
        for done in res["done"]:
            key = done.job.key
            saved = read_sidecar(Path(root) / key)
            differ = compare_candidate(out / key, Path(root) / key)
            rows.append({"key": key, "same": not differ, "differ": differ, "status": done.sidecar["status"],
                         "cpu_saved": saved["stats"]["cpu_time"], "cpu_here": done.sidecar["stats"]["cpu_time"],
                         "budget_here": budget_here(done.sidecar, saved["params"]["budget_seconds"])})
        order = {c.key: i for i, c in enumerate(chosen)}
        rows.sort(key=lambda r: order[r["key"]])
    fused_rows = []
    for name, sc in fused_pools:
        result = fuse(root, name, get_scenario(sc), force=True, into=out / "fused")
        key = f"{name}/{sc}"
        differ = (["the pool has no fused result here (incomplete, or no successful candidate)"] if result is None
                  else compare_fused(_saved_fused(out / "fused", name, sc), _saved_fused(root, name, sc)))
        fused_rows.append({"key": key, "same": not differ, "differ": differ})
    report = {"root": str(root), "studies": studies, "scenarios": names, "sample_seed": seed,
              "candidates": rows, "pools": fused_rows,
              "identical": all(r["same"] for r in rows + fused_rows)}
    write_json(out / REPORT, report)
    return report


def summary_lines(report: dict) -> list[str]:
    """The report in a few lines for a terminal: each row that differs, each budget note, the totals."""
    lines = [f"{r['key']}: DIFFERS: {'; '.join(r['differ'])}" for r in report["candidates"] + report["pools"]
             if not r["same"]]
    lines += [f"{r['key']}: {r['budget_here']}" for r in report["candidates"] if r.get("budget_here")]
    n_c, n_p = len(report["candidates"]), len(report["pools"])
    same_c = sum(r["same"] for r in report["candidates"])
    same_p = sum(r["same"] for r in report["pools"])
    lines.append(f"{same_c}/{n_c} candidates planned again from scratch are identical to the saved ones; "
                 f"{same_p}/{n_p} pools fused again are identical")
    return lines

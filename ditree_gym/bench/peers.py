"""Peers benchmark: DiTree, guided DiTree, the policy alone, our uniform-control RRT and OMPL's control
planners, Syclop's included (a benchmark, not a test).

    python benchmarks/peers.py [--planners ditree guided policy-mpc rrt ompl-rrt ...] [--scenarios Narrow ...]
                               [--seeds 42 142 242] [--planner-seeds ompl-rrt=42 ...] [--unseen 5]
                               [--budget 120] [--clock cpu|wall] [--proposer flow|flow-torch] [--workers 2]
                               [--syclop-python .venv-ompl17/bin/python|here] [--robot ant|car]
                               [--out runs/benchmarks/peers]

Planners: ``ditree`` (the baseline agent, ``planners/baseline.toml``: the learned flow sampler, DGB
0.85, RS 1), ``guided`` (``planners/guided.toml``: the same sampler and RRT with workspace
guidance, beyond the paper), ``policy-mpc`` (``planners/policy-mpc.toml``: the sampler alone in
closed loop toward the goal, restarted on failure), ``rrt`` (``planners/rrt.toml``: uniform
controls, DGB 0.05) and the OMPL agents (``ompl-rrt``, ``ompl-kpiece``, ``ompl-est`` and the
workspace-guided ``ompl-syclop-rrt``, ``ompl-syclop-est``; ``ditree_gym/planners/ompl.py``; SST is
not reachable with ompl 2.0.1, see there). The Syclop peers plan in a side environment with ompl
1.7.0, whose bindings pass their maze-cell decomposition to C++ (2.0.1's run Syclop around one
region): ``make ompl-legacy`` makes it at ``.venv-ompl17``, ``--syclop-python`` names another
interpreter, or ``here`` for this one's ompl. Each Syclop run is then one process of that
interpreter; its identity (the ompl version and decomposition in ``proposer_identity``) is the
side environment's, stated before any work, so a run of the other wheel is never reused for it.
``--proposer`` is the learned agents' sampler (the
committed ``results/peers`` runs used ``flow-torch``). ``--unseen K`` adds the first K generated
mazes of ``benchmarks/postprocess.py`` (mazes no model saw), summarised apart from the 15
scenarios. Every planner runs each scenario x seed once with
``--budget`` seconds on ``--clock`` and stops at its first solution; every success is a trajectory
replayed from the start in a fresh environment, and the tables are made from the replays: a saved
run is loaded with its replay (one whose actions do not replay to what its sidecar says is named
and planned again), its success and length are the replayed arrays'. ``--planner-seeds`` gives a planner fewer (or
other) seeds than ``--seeds``, for planners too slow for every seed (stated in the summary). Runs
are planned planner by planner in the order given, so an interrupted benchmark has whole planners'
rows first. ``--workers`` runs side by side, one process each.

Resumable: each run is saved compact as it finishes (atomically) to
``<out>/runs/<planner>/<scenario>/<label>.{npz,json}`` (actions only; a failure keeps only its
summary), small enough to commit, so a benchmark can be split across sessions and machines; a
rerun loads every run already there that is the same run (problem, planner, seed, budget: the
agents' resume rule) and plans only the others. Ctrl-C keeps the finished runs.

Outputs in ``<out>`` (rewritten atomically after each run):

* ``peers.csv`` / ``peers.json``: one row per run (success, status, time to first solution, wall
  time, iterations, tree size, length, the goal-region geodesic bound and length / bound, env
  steps and env steps per second of search: for DiTree and the RRT the steps simulated, for the
  OMPL planners the steps their propagator served to OMPL, which is less than it simulated
  (``benchmarks/ompl_steps.py`` measures both);
* ``summary.json`` / ``summary.md``: per planner: runs, solved, success rate, time to first
  solution (quartiles over all runs, an unsolved run counting as never solved, and the median over
  solved runs), median length / bound, median env steps per second; and DiTree against each peer
  (success-rate difference in percentage points, the peer's median time to solution over DiTree's
  on the runs both solved), the measured answer to "3x faster, ~30% higher success";
* ``profile.png``: fraction of runs solved by time t, one curve per planner;
* ``ompl/<scenario>.log``: one experiment per scenario in OMPL's benchmark log format, which
  ``ompl_benchmark_statistics.py <out>/ompl/*.log -d peers.db`` (the ``ompl`` wheel ships it, as
  ``ompl.tools.readBenchmarkLog``) reads into the database Planner Arena plots.

Times (time to solution, search time, env steps per second) are on the budget's clock,
``--clock``: ``cpu`` counts each run's process CPU seconds, the same on a loaded machine as on an
idle one, so runs made beside other work compare with each other; ``wall`` counts elapsed seconds.
``wall_time`` and ``wall_time_to_solution`` are always elapsed seconds.

``--robot car`` plans DiTree's car instead of the Ant (every planner's agent made with ``robot=``;
the mazes at 1 m cells), into ``runs/benchmarks/peers-car`` by default: its rows carry ``robot``
= car, lengths and bounds are metres (the bound: the geodesic at the car's collision radius in its
own maze, less its 0.5 m success radius), env steps are the car's 0.02 s steps. The learned planners
need the car's sampler (``assets/car_sampler``): without it they are refused before anything runs
(plan ``--planners rrt ompl-rrt ...``). The Syclop peers plan the car in the side environment too.
The Ant's rows, files and defaults are as they were (its rows and config record no robot).
"""

from __future__ import annotations

import argparse
import io
import json
import math
import os
import platform
import socket
import subprocess
import sys
import tempfile
import time
import warnings
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from ditree_gym.bench.postprocess import UNSEEN_PREFIX, problem_scenario, unseen_index

#: Benchmark planner name -> (agent preset, OMPL log planner name).
PLANNERS = {"ditree": ("baseline", "ditree_flow"), "rrt": ("rrt", "ditree_RRT_uniform"),
            "ompl-rrt": ("ompl-rrt", "control_RRT"), "ompl-kpiece": ("ompl-kpiece", "control_KPIECE1"),
            "ompl-est": ("ompl-est", "control_EST"), "guided": ("guided", "ditree_guided"),
            "policy-mpc": ("policy-mpc", "ditree_policy_mpc"), "ompl-syclop-rrt": ("ompl-syclop-rrt", "control_SyclopRRT"),
            "ompl-syclop-est": ("ompl-syclop-est", "control_SyclopEST")}
#: The planners that run the learned sampler (``--proposer`` is theirs).
LEARNED = ("ditree", "guided", "policy-mpc")
#: The planners others are compared with, run for run, in the summary ("<reference> vs" tables).
REFERENCES = ("ditree", "guided")
#: The planners that plan in the side environment of ``make ompl-legacy`` (ompl 1.7.0), where Syclop's maze
#: decomposition reaches C++; with ompl 2.0.1 they would run around one region
#: (:data:`~ditree_gym.planners.ompl.SYCLOP_PROJECTION_DEFECT`). ``--syclop-python`` chooses.
SIDE_PLANNERS = ("ompl-syclop-rrt", "ompl-syclop-est")
#: The side environment's interpreter as ``make ompl-legacy`` makes it, from the repository root (where the
#: benchmark is run from, as its default ``--out``).
SIDE_PYTHON = ".venv-ompl17/bin/python"
#: ``--syclop-python`` value that plans the Syclop peers with this interpreter's own ompl instead.
HERE = "here"
COLUMNS = ["planner", "scenario", "seed", "success", "status", "time_to_solution", "wall_time_to_solution", "wall_time",
           "budget_s", "clock",
           "iterations", "tree_size", "length", "geodesic_to_goal_region", "length_over_bound", "steps", "env_steps",
           "search_s", "env_steps_per_s", "replay_identical"]


#: ``--robot``'s default and its default ``--out`` folders (the Ant's as it always was).
DEFAULT_ROBOT = "ant"
OUT_FOLDERS = {"ant": "runs/benchmarks/peers", "car": "runs/benchmarks/peers-car"}


def _agent(planner: str, seed: int, proposer: str = "flow", robot: str | None = None):
    """The agent of ``planner`` at ``seed``; ``proposer``: DiTree's sampler (``flow``, or ``flow-torch``, the
    float32 torch sampler the committed ``results/peers`` runs were planned with); ``robot``: the robot
    planned (a name; None: the Ant)."""
    from ditree_gym.agents import make_agent

    extra = {"proposer": proposer} if planner in LEARNED else {}
    return make_agent(PLANNERS[planner][0], seed=seed, progress=False, robot=robot, **extra)


def is_unseen(row: dict) -> bool:
    """Whether a row is a generated maze's (their scenarios are named ``Unseen<k>-<style>``)."""
    return unseen_index(row["scenario"]) is not None


def row_of(planner: str, scenario, seed: int, res, budget) -> dict:
    """The table row of one run, from its replayed load (a :class:`~ditree_gym.planners.PlanResult` that
    :func:`load_replayed` returned); ``scenario``: a :class:`~ditree_gym.envs.scenarios.Scenario` or a
    registered scenario's name.

    Success and length are the arrays': a success is a run whose actions replayed from the start to the
    goal region (the load refuses any other), its length that of the replayed states. A failure is
    saved without its trajectory, so nothing of it is replayed: its row is unsolved, with no length.

    The bound is the run's robot's (``res.robot``): the geodesic at its collision radius in the
    scenario as it plans it (the car's at 1 m cells), less its success radius; for the Ant exactly
    the scenario's default bound less ``params.SUCCESS_RADIUS``. A robot other than the Ant adds
    ``robot`` (its name) to the row.
    """
    from ditree_gym.envs.scenarios import get_scenario
    from ditree_gym.metrics import path_length
    from ditree_gym.planners.results import clock_times
    from ditree_gym.robots.base import robot_spec

    scenario = get_scenario(scenario) if isinstance(scenario, str) else scenario
    robot = res.robot.build(scenario)
    bound = robot.scenario.geodesic_lower_bound(robot.collision_radius)
    bound = max(0.0, bound - robot.success_radius) if math.isfinite(bound) else None  # no success is shorter
    summary = res.summary()
    tts, search = clock_times(summary, budget.clock)
    steps_sim = int(summary["stats"].get("env_steps", 0))
    success = bool(res.success)
    length = path_length(res.xy) if success else None
    return {
        "planner": planner, "scenario": scenario.name, "seed": seed, "success": success, "status": res.status,
        "time_to_solution": None if tts is None else round(tts, 3),
        "wall_time_to_solution": None if res.time_to_solution is None else round(res.time_to_solution, 3),
        "wall_time": round(res.wall_time, 3), "budget_s": budget.seconds, "clock": budget.clock,
        "iterations": res.iterations, "tree_size": res.tree_size,
        "length": None if length is None else round(length, 3),
        "geodesic_to_goal_region": None if bound is None else round(bound, 3),
        "length_over_bound": round(length / bound, 3) if success and bound else None,
        "steps": res.steps, "env_steps": steps_sim, "search_s": round(search, 3),
        "env_steps_per_s": round(steps_sim / search, 1), "replay_identical": res.replay_identical,
        **({"robot": robot.spec.name} if robot.spec != robot_spec() else {}),
    }


def load_replayed(stem, scenario):
    """The run saved at ``stem`` loaded with its replay (:meth:`PlanResult.load
    <ditree_gym.planners.PlanResult.load>`, ``replay=True``): its actions replayed from the start of
    ``scenario`` (a :class:`~ditree_gym.envs.scenarios.Scenario`) in a fresh environment must end as its
    sidecar says, whatever else the sidecar records; a ResultLoadError naming the file otherwise."""
    from ditree_gym.planners.results import PlanResult

    return PlanResult.load(stem, scenario=scenario, replay=True)


def reuse_timed(clock: str, scenarios: dict | None = None, loaded: dict | None = None):
    """The runner's ``reuse=`` of this benchmark: the agents' rule with the replay (:func:`load_replayed`),
    so a saved run whose actions do not replay to what its sidecar says is named in a warning and planned
    again; a run saved before its CPU time to solution was recorded is planned again too (its row needs
    it). ``scenarios``: job key -> Scenario (default: the registered one the sidecar names); ``loaded``:
    filled with job key -> the replayed :class:`~ditree_gym.planners.PlanResult`, for the rows."""
    from ditree_gym.agents.registry import reuse_plan
    from ditree_gym.planners.results import ResultLoadError, clock_times

    def reuse(stem, job):
        done = reuse_plan(stem, job)
        if done is None:
            return None
        try:
            clock_times(done, clock)
        except ValueError:
            return None
        try:
            result = load_replayed(stem, (scenarios or {}).get(job.key))
        except ResultLoadError as err:
            warnings.warn(f"{err}; it will be planned again", stacklevel=2)
            return None
        if loaded is not None:
            loaded[job.key] = result
        return result.summary()

    return reuse


# ----- the Syclop peers in the side environment ---------------------------------------------------------

def _side_call(python: str, request: dict) -> dict:
    """Run ``request`` (:func:`side_main`) in the interpreter ``python``; its answer, or a RuntimeError with
    the tail of what it printed."""
    with tempfile.TemporaryDirectory(prefix="peers-side-") as tmp:
        answer = Path(tmp) / "answer.json"
        request = dict(request, out=tmp)
        call = "import sys; from ditree_gym.bench.peers import side_main; side_main(sys.argv[1])"
        proc = subprocess.run([python, "-c", call, json.dumps(request)], capture_output=True, text=True)
        if proc.returncode != 0 or not answer.exists():
            tail = "\n".join((proc.stderr or proc.stdout).strip().splitlines()[-12:])
            raise RuntimeError(f"the side environment {python} failed on {request['do']!r} (exit status "
                               f"{proc.returncode}):\n{tail}")
        out = json.loads(answer.read_text())
        if request["do"] == "plan":
            with np.load(Path(tmp) / "arrays.npz") as npz:
                out["arrays"] = {k: npz[k] for k in npz.files}
        return out


def side_main(request: str) -> None:
    """The side environment's end of :func:`_side_call` (``request``: JSON). ``{"do": "identities", "runs":
    [[planner, scenario, seed], ...], "budget": ...}`` answers each run's identity and the ompl there;
    ``{"do": "plan", "planner", "scenario", "seed", "budget", "identity"}`` plans one run
    (:func:`~ditree_gym.agents.registry.plan_job`, which refuses a run whose identity is not ``identity``)
    and writes its product. Leaves by ``os._exit``: ompl 1.7.0's bindings crash the interpreter's exit."""
    from ditree_gym._io import json_safe, write_json
    from ditree_gym.agents.registry import plan_job
    from ditree_gym.planners import Budget
    from ditree_gym.planners.ompl import ompl_version
    from ditree_gym.planners.results import identity_of

    req = json.loads(request)
    out = Path(req["out"])
    budget = Budget.of(req["budget"])

    def config_of(planner, scenario, seed):
        agent = _agent(planner, seed, robot=req.get("robot"))
        return agent.run_config(problem_scenario(scenario), agent.candidates()[0])

    if req["do"] == "identities":
        ids = [identity_of(config_of(*run).build().params(budget)) for run in req["runs"]]
        answer = {"ompl": ompl_version(), "identities": ids}
    else:
        product = plan_job(config=config_of(req["planner"], req["scenario"], req["seed"]), budget=req["budget"],
                           identity=req["identity"], compact=True)
        np.savez(out / "arrays.npz", **product.arrays)
        answer = {"sidecar": product.sidecar}
    write_json(out / "answer.json", json_safe(answer))
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def _robot_request(robot: str | None) -> dict:
    """What a side request says of the robot: nothing for the Ant (its requests as they always were)."""
    return {} if robot in (None, DEFAULT_ROBOT) else {"robot": robot}


def side_identities(python: str, runs: list[tuple[str, str, int]], budget, robot: str | None = None) -> list[dict]:
    """The identities (:func:`~ditree_gym.planners.results.identity_of`) of ``runs`` ((planner, scenario name,
    seed)) of ``robot`` (a name; None: the Ant) as the side environment ``python`` plans them under
    ``budget``; a ValueError when that environment would not run Syclop on the maze decomposition."""
    answer = _side_call(python, {"do": "identities", "runs": [list(r) for r in runs], "budget": budget.as_dict(),
                                 **_robot_request(robot)})
    for (planner, scenario, _), ident in zip(runs, answer["identities"]):
        kind = ident["proposer_identity"].get("decomposition", {}).get("kind")
        if kind != "cells":
            raise ValueError(f"the side environment {python} (ompl {answer['ompl']}) would plan {planner} on "
                             f"{scenario} with the {kind!r} decomposition, not the maze cells: rebuild it with "
                             f"`make ompl-legacy`")
    return answer["identities"]


def side_plan_job(*, python: str, planner: str, scenario: str, seed: int, budget: dict, identity: dict,
                  robot: str | None = None):
    """A runner job function: plan one Syclop run of ``robot`` (a name; None: the Ant) in the side
    environment ``python`` (one process per run, its CPU time the budget's) and return its
    :class:`~ditree_gym.runner.Product`."""
    from ditree_gym.runner import Product

    answer = _side_call(python, {"do": "plan", "planner": planner, "scenario": scenario, "seed": seed, "budget": budget,
                                 "identity": identity, **_robot_request(robot)})
    return Product(answer["arrays"], answer["sidecar"])


# ----- tables, figure, OMPL log ------------------------------------------------------------------------

def _quantiles(values: list[float], q=(0.25, 0.5, 0.75)) -> list[float]:
    """Quantiles with unsolved runs as +inf (a quantile that falls on them is inf: not reached)."""
    if not values:
        return [math.nan] * len(q)
    v = np.sort(np.asarray(values, dtype=float))
    return [float(v[min(len(v) - 1, int(math.ceil(p * len(v))) - 1)]) for p in q]  # lower empirical quantile


def summarise(rows: list[dict], planners: list[str]) -> dict:
    per = {}
    for p in planners:
        rs = [r for r in rows if r["planner"] == p]
        solved = [r for r in rs if r["success"]]
        tts_all = [r["time_to_solution"] if r["success"] else math.inf for r in rs]
        q1, med, q3 = _quantiles(tts_all)
        per[p] = {
            "runs": len(rs), "solved": len(solved), "success_rate": len(solved) / len(rs) if rs else None,
            "tts_q1": q1, "tts_median": med, "tts_q3": q3,
            "tts_median_solved": float(np.median([r["time_to_solution"] for r in solved])) if solved else None,
            "length_over_bound_median": (float(np.median([r["length_over_bound"] for r in solved if r["length_over_bound"]]))
                                         if any(r["length_over_bound"] for r in solved) else None),
            "env_steps_per_s_median": float(np.median([r["env_steps_per_s"] for r in rs])) if rs else None,
        }
    versus = {ref: _versus(rows, planners, per, ref) for ref in REFERENCES if ref in planners}
    return {"planners": per, **{f"{ref}_vs": v for ref, v in versus.items()}}


def summaries(rows: list[dict], planners: list[str]) -> dict:
    """:func:`summarise` of the benchmark scenarios' rows, with the unseen mazes' under ``"unseen"`` (when any)."""
    out = summarise([r for r in rows if not is_unseen(r)], planners)
    unseen = [r for r in rows if is_unseen(r)]
    if unseen:
        out["unseen"] = summarise(unseen, planners)
    return out


def _versus(rows: list[dict], planners: list[str], per: dict, ref: str) -> dict:
    """``ref`` against every other planner, on the runs both made (same scenario and seed)."""
    key = {(r["scenario"], r["seed"]): r for r in rows if r["planner"] == ref}
    versus = {}
    for p in planners:
        if p == ref or not per[p]["runs"] or not per[ref]["runs"]:
            continue
        both = [(key[(r["scenario"], r["seed"])], r) for r in rows if r["planner"] == p and (r["scenario"], r["seed"]) in key]
        solved_both = [(d, r) for d, r in both if d["success"] and r["success"]]
        ratio = (float(np.median([r["time_to_solution"] / max(d["time_to_solution"], 1e-9) for d, r in solved_both]))
                 if solved_both else None)
        versus[p] = {"paired_runs": len(both), "both_solved": len(solved_both),
                     f"success_pp_{ref}_minus_peer": (100.0 * (sum(d["success"] for d, _ in both)
                                                             - sum(r["success"] for _, r in both)) / len(both)
                                                     if both else None),
                     f"median_tts_ratio_peer_over_{ref}": ratio}
    return versus


def _fmt(x, digits=1, budget=None) -> str:
    from ditree_gym.bench import fmt

    return fmt(x, digits, infinite=f">{budget:g}" if budget else "inf")


def summary_markdown(summary: dict, config: dict) -> str:
    b = config["budget"]
    fewer = config.get("planner_seeds") or {}
    lines = [(f"Robot: the {config['robot']} (lengths and bounds in its maze's units). " if config.get("robot") else "")
             + f"Budget {b:g} s ({config['clock']} clock) per run, stop at the first solution; "
             f"{len(config['scenarios'])} scenarios x {len(config['seeds'])} seeds (seeds {config['seeds']}"
             + "".join(f"; {p}: seeds {v} only" for p, v in fewer.items()) + f"); {config['workers']} worker(s)"
             + (f"; learned sampler {config['proposer']!r}" if config.get("proposer") else "") + ".", ""]
    lines += _group_markdown(summary, b)
    if summary.get("unseen"):
        lines += ["", f"**Unseen generated mazes** ({config.get('unseen', 0)} mazes of benchmarks/postprocess.py, no model "
                      f"saw them; same seeds; planners {', '.join(config.get('unseen_planners') or config['planners'])}):", ""]
        lines += _group_markdown(summary["unseen"], b)
    clock = "CPU" if config["clock"] == "cpu" else "wall-clock"
    lines += ["", f"TTS: {clock} seconds to the first solution; quartiles over all runs, an unsolved run counting as "
                  f"never solved (>{b:g}). Success and length are the saved arrays', replayed when the table is made: "
                  "a success is a run whose actions replay from the start to the goal region, its length that of the "
                  "replayed states. A failure is saved without its trajectory, so nothing of it is replayed: it counts "
                  "as unsolved from its summary. Length / bound: the replayed length over the geodesic lower bound to "
                  "the goal region (no success can be shorter). Env steps/s: env steps simulated per second of search; "
                  "for the OMPL planners the steps their propagator served to OMPL, fewer than it simulated "
                  "(benchmarks/ompl_steps.py measures both)."]
    if config.get("syclop_ompl"):
        syclop = ", ".join(p for p in SIDE_PLANNERS if p in config["planners"])
        lines += ["", f"The Syclop peers ({syclop}) are planned with ompl {config['syclop_ompl']} in the side "
                      "environment of `make ompl-legacy`, on the maze-cell decomposition; the other OMPL peers with "
                      "ompl 2.0.1 (docs/peers.md, \"Syclop on two wheels\")."]
    return "\n".join(lines) + "\n"


def _group_markdown(summary: dict, b: float) -> list[str]:
    """The planners' table and the "<reference> vs" tables of one group of problems."""
    lines = ["| planner | runs | solved | success | TTS q1 | TTS median | TTS q3 | TTS median (solved) | length / bound | env steps/s |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for p, s in summary["planners"].items():
        if not s["runs"]:
            continue
        rate = "-" if s["success_rate"] is None else f"{100 * s['success_rate']:.0f}%"
        lines.append(f"| {p} | {s['runs']} | {s['solved']} | {rate} | {_fmt(s['tts_q1'], budget=b)} | "
                     f"{_fmt(s['tts_median'], budget=b)} | {_fmt(s['tts_q3'], budget=b)} | {_fmt(s['tts_median_solved'])} | "
                     f"{_fmt(s['length_over_bound_median'], 2)} | {_fmt(s['env_steps_per_s_median'], 0)} |")
    for ref in REFERENCES:
        versus = summary.get(f"{ref}_vs")
        if not versus:
            continue
        name = "DiTree" if ref == "ditree" else ref
        lines += ["", f"| {name} vs | paired runs | both solved | success, {name} minus peer (pp) | median TTS, peer / {name} |",
                  "| --- | ---: | ---: | ---: | ---: |"]
        for p, v in versus.items():
            lines.append(f"| {p} | {v['paired_runs']} | {v['both_solved']} | {_fmt(v[f'success_pp_{ref}_minus_peer'], 0)} | "
                         f"{_fmt(v[f'median_tts_ratio_peer_over_{ref}'], 2)} |")
    return lines


def write_profile(rows: list[dict], planners: list[str], budget: float, path: Path, clock: str = "wall") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ditree_gym.render import save_figure

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    t = np.linspace(0.0, budget, 400)
    for p in planners:
        rs = [r for r in rows if r["planner"] == p]
        if not rs:
            continue
        tts = np.array([r["time_to_solution"] for r in rs if r["success"]], dtype=float)
        frac = np.array([(tts <= x).sum() for x in t]) / len(rs)
        ax.step(t, frac, where="post", label=f"{p} ({int(frac[-1] * len(rs))}/{len(rs)})")
    ax.set_xlabel("CPU time (s)" if clock == "cpu" else "wall-clock time (s)")
    ax.set_ylabel("fraction of runs solved")
    ax.set_xlim(0, budget)
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    # Upper right, just below a curve near 1: clear of the fast risers (left) and the slow curves (low).
    ax.legend(fontsize=8, loc="upper right", bbox_to_anchor=(1.0, 0.88))
    # Planners may run different seeds (--planner-seeds): each legend entry says its own solved / runs.
    ax.set_title(f"Success vs time, {len({r['scenario'] for r in rows})} scenarios (solved / runs per planner)",
                 fontsize=9)
    save_figure(fig, path)
    plt.close(fig)


#: Run properties of the OMPL log: name, SQL type, row key (OMPL's Benchmark names "solved", "time", ...).
_LOG_PROPERTIES = [("solved", "BOOLEAN", "success"), ("time", "REAL", None), ("approximate solution", "BOOLEAN", None),
                   ("solution length", "REAL", "length"), ("length over bound", "REAL", "length_over_bound"),
                   ("iterations", "INTEGER", "iterations"), ("graph states", "INTEGER", "tree_size"),
                   ("env steps", "INTEGER", "env_steps"), ("env steps per second", "REAL", "env_steps_per_s"),
                   ("seed", "INTEGER", "seed"), ("status", "VARCHAR(64)", "status")]


def ompl_log(scenario: str, rows: list[dict], planners: list[str], config: dict) -> str:
    """One experiment (one scenario, every planner's runs) in OMPL's benchmark log format."""
    from ditree_gym.planners.ompl import OMPL_VERSION, ompl_version

    rs = [r for r in rows if r["scenario"] == scenario]
    seeds = sorted({r["seed"] for r in rs})
    present = [p for p in planners if any(r["planner"] == p for r in rs)]
    out = io.StringIO()
    out.write(f"ditree-gym version OMPL-{ompl_version() or OMPL_VERSION}\n")
    out.write(f"Experiment {scenario}\n")
    out.write("2 experiment properties\n")
    out.write(f"budget clock VARCHAR(8) = {config['clock']}\n")
    out.write(f"workers INTEGER = {config['workers']}\n")
    out.write(f"Running on {socket.gethostname()}\n")
    out.write(f"Starting at {datetime.now(timezone.utc).strftime('%Y-%m-%d %H:%M:%S')}\n")
    maze = "AntMaze" if config.get("robot") is None else f"{config['robot']} maze"
    out.write(f"<<<|\nditree-gym {maze} scenario {scenario}; seeds {seeds}; runs stop at their first solution; every "
              f"success replayed from the start in a fresh environment\n|>>>\n")
    out.write(f"<<<|\n{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs\n|>>>\n")
    out.write(f"{seeds[0] if seeds else 0} is the random seed\n")
    out.write(f"{config['budget']:g} seconds per run\n")
    out.write("0 MB per run\n")
    out.write(f"{len(seeds)} runs per planner\n")
    out.write(f"{sum(r['wall_time'] for r in rs):.3f} seconds spent to collect the data\n")
    out.write(f"{len(present)} planners\n")
    for p in present:
        out.write(f"{PLANNERS[p][1]}\n")
        out.write(f"1 common properties\nagent = {PLANNERS[p][0]}\n")
        out.write(f"{len(_LOG_PROPERTIES)} properties for each run\n")
        for name, kind, _ in _LOG_PROPERTIES:
            out.write(f"{name} {kind}\n")
        prs = sorted((r for r in rs if r["planner"] == p), key=lambda r: r["seed"])
        out.write(f"{len(prs)} runs\n")
        for r in prs:
            values = []
            for name, kind, key in _LOG_PROPERTIES:
                if name == "time":  # OMPL's "time": seconds the planner took (to the solution, else the whole run)
                    v = r["time_to_solution"] if r["success"] else r["search_s"]
                elif name == "approximate solution":
                    v = not r["success"]
                else:
                    v = r[key]
                if isinstance(v, bool):
                    v = int(v)
                values.append("nan" if v is None else str(v))
            out.write("".join(f"{v}; " for v in values) + "\n")
        out.write(".\n")
    return out.getvalue()


def write_outputs(rows: list[dict], folder: Path, config: dict) -> None:
    from ditree_gym._io import json_safe, write_csv, write_json, write_text

    order = {s: i for i, s in enumerate(config["scenarios"])}
    rows = sorted(rows, key=lambda r: (config["planners"].index(r["planner"]), order.get(r["scenario"], len(order)),
                                       r["scenario"], r["seed"]))  # the 15 in table order, then the unseen mazes
    write_csv(folder / "peers.csv", rows, COLUMNS + (["robot"] if config.get("robot") else []))
    write_json(folder / "peers.json", {"config": config, "runs": rows})
    summary = summaries(rows, config["planners"])
    write_json(folder / "summary.json", json_safe({"config": config, **summary}))
    write_text(folder / "summary.md", summary_markdown(summary, config))
    if rows:
        write_profile(rows, config["planners"], config["budget"], folder / "profile.png", config["clock"])
    for sc in sorted({r["scenario"] for r in rows}):
        write_text(folder / "ompl" / f"{sc}.log", ompl_log(sc, rows, config["planners"], config))


def parse_planner_seeds(specs: list[str], planners: list[str]) -> dict[str, list[int]]:
    """``["ompl-rrt=42", "ompl-est=42,142"]`` -> ``{"ompl-rrt": [42], "ompl-est": [42, 142]}``; a ValueError naming a bad one."""
    out: dict[str, list[int]] = {}
    for spec in specs:
        name, sep, values = spec.partition("=")
        if not sep or name not in planners:
            raise ValueError(f"--planner-seeds {spec!r}: expected PLANNER=SEED[,SEED...] with PLANNER one of {planners}")
        if name in out:
            raise ValueError(f"--planner-seeds gives {name!r} twice")
        try:
            seeds = [int(v) for v in values.split(",")]
        except ValueError:
            raise ValueError(f"--planner-seeds {spec!r}: seeds must be integers") from None
        if not seeds or len(set(seeds)) < len(seeds):
            raise ValueError(f"--planner-seeds {spec!r}: give distinct seeds")
        out[name] = seeds
    return out


def main(argv=None) -> int:
    from ditree_gym.bench import table_scenarios

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--planners", nargs="+", default=list(PLANNERS), choices=list(PLANNERS))
    parser.add_argument("--scenarios", nargs="+", default=table_scenarios())
    parser.add_argument("--seeds", nargs="+", type=int, default=[42, 142, 242])
    parser.add_argument("--planner-seeds", nargs="+", default=[], metavar="PLANNER=SEED[,SEED...]",
                        help="seeds for one planner instead of --seeds, e.g. ompl-rrt=42 for a planner too slow for all")
    parser.add_argument("--unseen", type=int, default=0, metavar="K",
                        help="also the first K generated mazes of benchmarks/postprocess.py (summarised apart)")
    parser.add_argument("--unseen-planners", nargs="+", default=None, metavar="PLANNER",
                        help="the planners that plan the unseen mazes (default: all of --planners)")
    parser.add_argument("--budget", type=float, default=120.0, help="seconds per run (default 120)")
    parser.add_argument("--clock", choices=["wall", "cpu"], default="cpu",
                        help="what --budget counts: cpu (default, as the study: load-independent) or wall")
    parser.add_argument("--proposer", choices=["flow", "flow-torch"], default="flow",
                        help="DiTree's sampler: flow (portable numerics, default) or flow-torch (float32 torch, as "
                             "the committed results/peers runs)")
    parser.add_argument("--workers", type=int, default=2, help="runs side by side, one process each (default 2)")
    parser.add_argument("--syclop-python", default=SIDE_PYTHON, metavar="PYTHON",
                        help=f"the interpreter of the ompl 1.7.0 side environment the Syclop peers plan in (default "
                             f"{SIDE_PYTHON}, made by `make ompl-legacy`), or {HERE!r}: this one's ompl (2.0.1 runs "
                             f"Syclop around one region)")
    parser.add_argument("--robot", default=DEFAULT_ROBOT, choices=list(OUT_FOLDERS),
                        help="the robot planned: ant (default) or car (DiTree's car, the mazes at 1 m cells)")
    parser.add_argument("--out", default=None,
                        help=f"output folder (default: the robot's, {', '.join(f'{k}: {v}' for k, v in OUT_FOLDERS.items())})")
    args = parser.parse_args(argv)
    if args.out is None:
        args.out = OUT_FOLDERS[args.robot]
    robot = None if args.robot == DEFAULT_ROBOT else args.robot  # the Ant's agents made as they always were
    from ditree_gym._io import check_out_folder
    from ditree_gym.runner import max_workers

    if not (args.budget > 0 and math.isfinite(args.budget)) or args.workers < 1:
        parser.error("--budget must be a positive number of seconds and --workers at least 1")
    if args.workers > max_workers():
        parser.error(f"--workers {args.workers} is more than this machine's {max_workers()} CPUs: each run is budgeted "
                     f"in its own CPU time, so more side by side only take longer; use at most {max_workers()}")
    from ditree_gym.bench.postprocess import UNSEEN_SPECS

    if not 0 <= args.unseen <= len(UNSEEN_SPECS):
        parser.error(f"--unseen must be between 0 and {len(UNSEEN_SPECS)}, got {args.unseen}")
    if len(set(args.planners)) < len(args.planners) or len(set(args.scenarios)) < len(args.scenarios) \
            or len(set(args.seeds)) < len(args.seeds):
        parser.error("--planners, --scenarios and --seeds must not repeat a value")
    try:
        planner_seeds = parse_planner_seeds(args.planner_seeds, args.planners)
    except ValueError as err:
        parser.error(str(err))
    seeds_of = {p: planner_seeds.get(p, args.seeds) for p in args.planners}
    unseen_planners = args.planners if args.unseen_planners is None else args.unseen_planners
    if not set(unseen_planners) <= set(args.planners):
        parser.error(f"--unseen-planners must be among --planners, got {sorted(set(unseen_planners) - set(args.planners))}")

    from ditree_gym.envs.scenarios import get_scenario
    from ditree_gym.planners.proposer import ProposerUnavailable

    try:
        for name in args.scenarios:
            get_scenario(name)  # an unknown name fails before anything runs
        for p in args.planners:
            for seed in seeds_of[p]:
                _agent(p, seed, args.proposer, robot)  # bad seeds (OMPL refuses 0) fail now too
        if any(p.startswith("ompl-") for p in args.planners):
            from ditree_gym.planners.ompl import import_ompl

            import_ompl()
        if any(p in LEARNED for p in args.planners):
            from ditree_gym.planners import load_preset, proposer_factory

            if robot is None:
                proposer_factory(args.proposer)[1](load_preset("baseline")["params"].get("rs", 1.0))
            else:  # the robot's own sampler, as its runs will build it
                for p in (p for p in args.planners if p in LEARNED):
                    agent = _agent(p, seeds_of[p][0], args.proposer, robot)
                    try:
                        agent.run_config(get_scenario(args.scenarios[0]), agent.candidates()[0]).make_proposer()
                    except ProposerUnavailable as err:
                        raise ProposerUnavailable(f"planner {p!r} plans the {robot} with its learned sampler, which "
                                                  f"cannot be built here: {err.args[0] if err.args else err} (or "
                                                  f"leave {p} out of --planners)") from None
    except (KeyError, ValueError, ProposerUnavailable) as err:
        print(f"peers benchmark: {err.args[0] if err.args else err}", file=sys.stderr)
        return 2
    try:  # last of the checks: it makes the folder
        check_out_folder(args.out, "--out folder")
    except (ValueError, TypeError) as err:
        parser.error(f"{err}; give a folder (made if missing)")

    from ditree_gym import runner
    from ditree_gym.agents.registry import plan_job_of
    from ditree_gym.planners import Budget

    folder = Path(args.out)
    config = {"planners": args.planners, "scenarios": args.scenarios, "seeds": args.seeds, "budget": args.budget,
              "planner_seeds": planner_seeds, "clock": args.clock, "proposer": args.proposer, "workers": args.workers, "torch_threads": 1}
    if robot is not None:  # recorded only when not the Ant: the Ant's config stays as it was
        config["robot"] = robot
    if args.unseen:  # recorded only when used: the config of a run without them stays as it was
        config["unseen"], config["unseen_planners"] = args.unseen, unseen_planners
    registered = [get_scenario(s) for s in args.scenarios]
    unseen = [problem_scenario(f"{UNSEEN_PREFIX}{k}") for k in range(args.unseen)]
    budget = Budget(args.budget, None, args.clock)
    side = [p for p in args.planners if p in SIDE_PLANNERS] if args.syclop_python != HERE else []
    side_ids: dict[tuple, dict] = {}
    if side:  # the side environment states its runs' identities now: a missing or wrong one fails before any work
        python = os.path.abspath(args.syclop_python)
        if not (os.path.isfile(python) and os.access(python, os.X_OK)):
            print(f"peers benchmark: {', '.join(side)} plan in the ompl 1.7.0 side environment, but its interpreter "
                  f"{python} is not there: make it with `make ompl-legacy`, pass --syclop-python PYTHON, or "
                  f"--syclop-python {HERE} to plan them with this environment's ompl", file=sys.stderr)
            return 2
        wanted = [(p, scen.name, seed) for p in side for seed in seeds_of[p]
                  for scen in registered + (unseen if p in unseen_planners else [])]
        try:
            side_ids = dict(zip(wanted, side_identities(python, wanted, budget, robot)))
        except (RuntimeError, ValueError) as err:
            print(f"peers benchmark: {err}", file=sys.stderr)
            return 2
        config["syclop_ompl"] = next(iter(side_ids.values()))["proposer_identity"]["ompl"]
    jobs, what, scenario_of = [], {}, {}
    for p in args.planners:  # planner by planner: an interrupted benchmark has whole planners' rows first
        for seed in seeds_of[p]:
            agent = _agent(p, seed, args.proposer, robot)
            cand = agent.candidates()[0]
            for scen in registered + (unseen if p in unseen_planners else []):
                key = f"runs/{p}/{scen.name}/{cand.label}"
                if p in side:
                    ident = side_ids[(p, scen.name, seed)]
                    job = runner.Job(key, "ditree_gym.bench.peers:side_plan_job",
                                     {"python": python, "planner": p, "scenario": scen.name, "seed": seed,
                                      "budget": budget.as_dict(), "identity": ident, **_robot_request(robot)},
                                     {"params": ident})
                else:
                    job = plan_job_of(agent, scen, cand, budget, key)  # its RunConfig carries a generated maze whole
                jobs.append(job)
                what[job.key] = (p, scen, seed)
                scenario_of[job.key] = scen
    rows: list[dict] = []
    loaded: dict = {}

    def add(done):
        key = done.job.key
        # The row is a replayed load's, never the sidecar's word (a reused run's load is the reuse rule's).
        result = loaded.pop(key) if key in loaded else load_replayed(folder / key, scenario_of[key])
        rows.append(row_of(*what[key], result, budget))
        if not done.reused:
            write_outputs(rows, folder, config)

    t0 = time.perf_counter()
    res = runner.run_all(jobs, folder, workers=args.workers, reuse=reuse_timed(args.clock, scenario_of, loaded),
                         on_done=add, desc="peers benchmark")
    print(f"peers benchmark: {res['reused']} runs already in {folder}, {res['made']} planned", file=sys.stderr)
    if res["interrupted"]:
        print(f"\ninterrupted; {len(rows)} finished runs kept in {folder} (rerun to resume)", file=sys.stderr)
    write_outputs(rows, folder, config)
    print(summary_markdown(summaries(rows, args.planners), config))
    print(f"wrote {folder / 'peers.csv'}, summary.md, profile.png and ompl/*.log in {time.perf_counter() - t0:.0f} s",
          file=sys.stderr)
    return 0

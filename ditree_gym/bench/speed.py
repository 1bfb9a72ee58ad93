"""Speed of the DiTree planner, old and new side by side (issue 22; a benchmark, never a test).

    python benchmarks/speed.py --compare                       # rev1 and rev2 on 15 scenarios x 3 seeds
    python benchmarks/speed.py --compare --old-tree /tmp/old   # and "old": another checkout's code
    python benchmarks/speed.py --compare --scenarios Narrow Shapes2 --seeds 42 --budget 60   # a sample
    python benchmarks/speed.py --verify 3 --out results/speed   # replan 3 saved rows: do they hold?

Each problem (scenario, seed) is planned by every arm, each run in a fresh Python process with one
torch / BLAS thread (so that no arm inherits another's caches or imports), at the baseline's DGB
0.85, RS 1, portable ``flow`` proposer (unless the arm says otherwise), stopping at the first solution within ``--budget`` CPU
seconds. The arms:

* ``rev1``: planner revision 1, 16 edges in flight: the committed study's algorithm, this code;
* ``rev2``: planner revision 2 (one edge at a time; a node whose edges keep failing is retired,
  ``planners/params.py``);
* ``rev1-batch1``: revision 1 with one edge in flight (what revision 2 adds beyond that);
* ``guided``: the guided agents' planner (revision 2 with workspace guidance,
  :mod:`ditree_gym.planners.guidance`, the sampler in ``GUIDED_EULER_STEPS`` Euler steps; beyond
  the paper);
* ``guided-torch``: the same with the float32 torch sampler (``flow-torch``), whose bits follow the
  CPU: what portability costs the guided planner;
* ``guided-h3``, ``guided-h4``, ``guided-h6``, ``guided-h8``, ``guided-h16``: ``guided`` executing
  3, 4, 6, 8 or 16 actions of each predicted chunk before the next sampler call instead of the sampler's 2
  (:func:`~ditree_gym.planners.proposer.with_action_horizon`; issue 31);
* ``guided-f32``: ``guided`` on the ``flow-f32`` sampler (the ``portable-f32`` numerics: exact float32
  products of 8-bit weights, as portable as ``flow``, other bits; issue 31);
* ``old`` (with ``--old-tree DIR``): revision 1 run by the code in ``DIR`` (e.g. ``git archive
  b78259b ditree_gym envs planners | tar -x -C DIR``), to measure code changes that keep trajectories;
  ``old-guided``: the ``guided`` arm run by that code (a checkout that has the guided agents).

``--unseen K`` adds the first K generated mazes of ``benchmarks/postprocess.py``
(:func:`ditree_gym.bench.postprocess.unseen_scenario`, mazes no model saw) as problems ``Unseen<k>``,
for every arm but ``old`` (another checkout need not generate the same maze); the table gives them
their own summary.

Every run is a job of the one runner (:mod:`ditree_gym.runner`): a JSON-only product
``<out>/runs/<arm>/<scenario>/seed<seed>.json`` holding its config and row, so a rerun with the same
settings plans nothing, ``--workers 2`` runs two plans side by side (each on its own clock: the
budget and the figures are CPU seconds of the planning process), and Ctrl-C keeps what finished.
Per run: success, CPU and elapsed time to the first solution, CPU time of the search, rounds
(sampler calls), env steps simulated, path steps, length, and ``actions_sha256``, the digest of the
path's actions (:func:`ditree_gym.digests.actions_digest`, the plan digests' function; rows made
before it was recorded have none). A row stores no arrays: what vouches for its numbers is that a
replan gives them again. The table (``<out>/speed.md``, rewritten
atomically) gives per arm the success count, TTS quartiles (an unsolved run counts as never
solved), env steps per CPU-s of search and per solution, sampler calls per solution and the median
first-solution length over the goal-region bound (:func:`region_bound`).

``--verify K`` plans nothing new: it checks the saved rows of the runs the other flags select (give
the settings they were made with; by default the arms on the portable sampler but ``old``, and
every unseen maze; ``--scenarios`` with no name leaves only the unseen mazes). Every
such row is read and checked on its face (its content checksum when it records one, a TTS within
its search time); then K of them are replanned, those without a checksum first, the others drawn at
random, and must give the row's success, counts, path steps, length and, where the row records it,
actions digest again. A plan is fixed by its seed and where it stopped, so a replan is a check: it
is given the row's iterations and is stopped after the row's rounds (the search polls its clock
once a round, :func:`replay_budget`), which ends a run its clock stopped where it ended, edges in
flight and all. It costs what the row's run cost (up to ``--budget`` CPU seconds each). Times are
this machine's, never compared. The ``guided-torch`` arm's torch sampler follows the CPU's bits: its
rows are checked only when ``--arms`` names it, and a replan on another machine than the one that
made a row need not agree. The ``old`` arm's rows are another checkout's plans: checked on their
face, never replanned. Exit status 1 when a row fails.

The worker side (:func:`run_one`) imports, for the ``old`` arm, only ``ditree_gym.planners.proposer``
and ``ditree_gym.planners.rrt`` (``Budget`` too, as rrt imports it), which every checkout has, and
``ditree_gym.digests`` where it has one, because that arm runs this file as a script on another
checkout's package; the guided arms plan with the agents' own planner builder
(:class:`ditree_gym.agents.base.RunConfig`) and the unseen mazes come from this checkout's bench.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import statistics
import subprocess
import sys
from pathlib import Path

SEEDS = [42, 142, 242]
ARMS = {"old": {"revision": 1}, "rev1": {"revision": 1}, "rev1-batch1": {"revision": 1, "batch": 1},
        "rev2": {"revision": 2}, "guided": {"revision": 2, "guided": True},
        "guided-torch": {"revision": 2, "guided": True, "proposer": "flow-torch"},
        **{f"guided-h{h}": {"revision": 2, "guided": True, "action_horizon": h} for h in (3, 4, 6, 8, 16)},
        "guided-f32": {"revision": 2, "guided": True, "proposer": "flow-f32"},
        "old-guided": {"revision": 2, "guided": True}}
#: The arms run by ``--old-tree``'s code (never on the generated mazes, never replanned by ``--verify``).
OLD_ARMS = ("old", "old-guided")
#: Proposers whose plans are the same on every machine: the arms ``--verify`` replans by default.
PORTABLE_PROPOSERS = ("flow", "flow-f32")
#: Problem names of the generated mazes (``Unseen<k>``, :func:`ditree_gym.bench.postprocess.unseen_scenario`).
UNSEEN_PREFIX = "Unseen"
#: What a replan must give again of a row (``actions_sha256`` where the row records it); its times are the machine's.
REPLANNED = ("success", "iterations", "rounds", "env_steps", "edges_kept", "edges_collided", "edges_flipped",
             "nodes_retired", "path_steps", "length", "actions_sha256")


def problem_scenario(name: str):
    """What the planner is given for a problem name: a registered scenario's name as it is, the k-th
    generated maze's scenario for ``Unseen<k>`` (:func:`ditree_gym.bench.postprocess.problem_scenario`,
    imported only then: the worker of the old arm imports nothing of this checkout's bench)."""
    if not name.startswith(UNSEEN_PREFIX):
        return name
    from ditree_gym.bench.postprocess import problem_scenario as resolve

    return resolve(name)


def arm_identity(arm: str) -> dict:
    """What a run's identity adds to its config for ``arm``: the guided arms' sampler Euler steps (a guided
    row planned with other steps is another run, made again) and their action horizon where it is not the
    sampler's own (``GUIDED_ACTION_HORIZON`` or the arm's); nothing for the others, whose rows keep the
    identity they were saved with."""
    if not ARMS[arm].get("guided"):
        return {}
    from ditree_gym.planners.params import GUIDED_ACTION_HORIZON, GUIDED_EULER_STEPS
    from ditree_gym.sampler.params import ACTION_HORIZON

    # Only a horizon other than the sampler's own is recorded: the rows made before it was a setting keep theirs.
    horizon = ARMS[arm].get("action_horizon", GUIDED_ACTION_HORIZON)
    return {"guided_euler_steps": GUIDED_EULER_STEPS,
            **({"action_horizon": horizon} if horizon != ACTION_HORIZON else {})}


def replay_budget(iterations: int, rounds: int):
    """The budget of a replan that stops where a row's run stopped: ``iterations`` edges started, and
    no round after the row's ``rounds``. The search polls its clock once before each round
    (``_Search.run`` in :mod:`ditree_gym.planners.rrt`), so a clock that runs out at the poll after
    ``rounds`` ends the replan where the CPU clock ended the run (a run that found the goal ends there
    first). Were the search to poll otherwise, replans would stop elsewhere and differ: a failed check,
    never a false pass."""
    from ditree_gym.budget import Budget, Meter

    class RoundsMeter(Meter):
        polls = 0

        def out_of_time(self) -> bool:
            self.polls += 1
            return self.polls > rounds

    class ReplayBudget(Budget):
        def start(self) -> Meter:
            return RoundsMeter(self)

    return ReplayBudget(iterations=iterations, clock="cpu")


def run_one(scenario: str, seed: int, arm: str, budget: float, dgb: float, physics_threads: int,
            replay: tuple[int, int] | None = None) -> dict:
    """One plan in this process (the subprocess of :func:`speed_job`); returns its row. ``replay``:
    (iterations, rounds) of a saved row, replanned to where it stopped (:func:`replay_budget`)."""
    import time

    from ditree_gym.planners.proposer import proposer_factory
    from ditree_gym.planners.rrt import Budget, KinodynamicRRT

    try:
        from ditree_gym.digests import actions_digest
    except ImportError:  # an old arm's checkout from before the digest table: its rows have no digest
        actions_digest = None

    kwargs = {} if arm == "old" else dict(ARMS[arm])
    name = kwargs.pop("proposer", "flow")
    if physics_threads > 1 and arm not in OLD_ARMS:  # the old code may not know it (it changes no result)
        kwargs["physics_threads"] = physics_threads
    if kwargs.get("guided"):
        # The guided agents' own planner builder, so that the arm is what the agent plans (its
        # sampler's Euler steps included, GUIDED_EULER_STEPS).
        from ditree_gym.agents.base import RunConfig, RunSpec
        from ditree_gym.robots import robot_spec

        planner = RunConfig("guided", "rrt", problem_scenario(scenario), RunSpec(seed, dgb, 1.0), name, robot_spec(),
                            tuple(kwargs.items())).build()
    else:
        # Only this checkout generates the unseen mazes (the old arm never plans them: see main).
        planner = KinodynamicRRT(scenario if arm == "old" else problem_scenario(scenario), proposer_factory(name)[1](1.0),
                                 dgb=dgb, seed=seed, **kwargs)
    # (Building a flow proposer above loaded the compiled kernel's code, as it loads the checkpoint: a
    # process's start-up, outside the clocks.)
    c0, w0 = time.process_time(), time.perf_counter()
    res = planner.plan(Budget(seconds=budget, clock="cpu") if replay is None else replay_budget(*replay))
    s = res.stats
    return {"scenario": scenario, "seed": seed, "arm": arm, "success": bool(res.success),
            "tts_cpu": s.get("cpu_time_to_solution"), "tts_wall": res.time_to_solution,
            "search_cpu": s["cpu_time"], "plan_cpu": time.process_time() - c0, "plan_wall": time.perf_counter() - w0,
            "rounds": s["rounds"], "iterations": res.iterations, "env_steps": s["env_steps"],
            "path_steps": len(res.actions), "length": float(res.length),
            "actions_sha256": None if actions_digest is None else actions_digest(res.actions), "batch": planner.batch,
            "edges_kept": s["edges_kept"], "edges_collided": s["edges_collided"], "edges_flipped": s["edges_flipped"],
            "nodes_retired": s.get("nodes_retired", 0),
            "breakdown": {k: round(v, 3) for k, v in res.time_breakdown.items()}}


def speed_job(*, scenario: str, seed: int, arm: str, budget: float, dgb: float, physics_threads: int,
              old_tree: str | None = None):
    """A runner job: :func:`run_one` in a fresh process (on ``old_tree``'s package for the old arms),
    as a JSON-only product ``{"config": the kwargs, "row": ...}``."""
    from ditree_gym.runner import Product

    row = plan_process(scenario, seed, arm, budget, dgb, physics_threads, old_tree)
    config = {"scenario": scenario, "seed": seed, "arm": arm, "budget": budget, "dgb": dgb,
              "physics_threads": physics_threads, "old_tree": old_tree}
    return Product(None, {"config": config, **arm_identity(arm), "row": row})


def plan_process(scenario: str, seed: int, arm: str, budget: float, dgb: float, physics_threads: int,
                 old_tree: str | None = None, replay: tuple[int, int] | None = None) -> dict:
    """:func:`run_one` in a fresh process with one thread; its row."""
    import ditree_gym

    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    # The old arm runs the old tree's package; the others the package this process runs (a frozen
    # copy of the code stays the code measured even while the working tree is edited).
    env["PYTHONPATH"] = old_tree if arm in OLD_ARMS else str(Path(ditree_gym.__file__).resolve().parents[1])
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", scenario, str(seed), arm, "--budget", str(budget),
           "--dgb", str(dgb), "--physics-threads", str(physics_threads)]
    if replay is not None:
        cmd += ["--replay", *map(str, replay)]
    # The old arm runs from "/" so that this checkout (the current folder) is not on its path.
    out = subprocess.run(cmd, env=env, cwd="/" if arm in OLD_ARMS else None, capture_output=True, text=True,
                         preexec_fn=_die_with_parent)
    if out.returncode != 0:
        raise RuntimeError(f"{arm} {scenario} seed {seed} failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def _die_with_parent() -> None:
    """In the plan's process, before it starts (Linux): killed when the runner's worker that waits
    for it is stopped (Ctrl-C terminates the workers), instead of planning on unseen."""
    try:
        import ctypes
        import signal

        ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux: the plan may outlive an interrupted run
        pass


def row_problems(row) -> list[str]:
    """What is wrong with a saved row on its face, before any replan: missing or malformed counts, a
    success without a TTS within its search time, a failure with one, a malformed actions digest."""
    if not isinstance(row, dict):
        return [f"the row is {type(row).__name__}, not an object"]
    bad = [f"no {k!r}" for k in REPLANNED[:-1] + ("tts_cpu", "search_cpu") if k not in row]
    if bad:
        return bad
    if not isinstance(row["success"], bool):
        bad.append(f"success {row['success']!r} is not true or false")
    for k in ("iterations", "rounds", "env_steps", "edges_kept", "edges_collided", "edges_flipped", "nodes_retired",
              "path_steps"):
        if isinstance(row[k], bool) or not isinstance(row[k], int) or row[k] < 0:
            bad.append(f"{k} {row[k]!r} is not a count")
    numbers = {k: row[k] for k in ("length", "search_cpu", "tts_cpu")
               if not isinstance(row[k], bool) and isinstance(row[k], (int, float)) and math.isfinite(row[k])}
    if "length" not in numbers or numbers["length"] < 0:
        bad.append(f"length {row['length']!r} is not a length")
    if "search_cpu" not in numbers or numbers["search_cpu"] <= 0:
        bad.append(f"search_cpu {row['search_cpu']!r} is not a positive time")
    if row["success"] is True and not ("tts_cpu" in numbers and 0 < numbers["tts_cpu"] <= numbers.get("search_cpu", 0)):
        bad.append(f"a solved run's TTS {row['tts_cpu']!r} is not within (0, search_cpu {row['search_cpu']!r}]")
    if row["success"] is False and row["tts_cpu"] is not None:
        bad.append(f"an unsolved run has a TTS ({row['tts_cpu']!r})")
    digest = row.get("actions_sha256")
    if digest is not None and not (isinstance(digest, str) and len(digest) == 64
                                   and all(c in "0123456789abcdef" for c in digest)):
        bad.append(f"actions_sha256 {digest!r} is not a SHA-256")
    return bad


def replan_differences(row: dict, again: dict) -> list[str]:
    """The fields of :data:`REPLANNED` where the replan ``again`` differs from the saved ``row`` (the
    digest only where the row records one)."""
    return [f"{k} {row[k]!r} in the row, {again.get(k)!r} replanned" for k in REPLANNED
            if (k != "actions_sha256" or row.get(k) is not None) and row.get(k) != again.get(k)]


def verify(jobs: list, out: Path, k: int, rng: random.Random | None = None) -> int:
    """``--verify K``: the saved rows of ``jobs`` in ``out`` checked on their face, K of them replanned
    (module docstring); one line per row checked, a summary last. Returns the number of rows that fail;
    a ValueError when ``out`` holds none of them (nothing would be checked)."""
    from ditree_gym import store
    from ditree_gym._io import content_check, read_json_object

    failed, face_ok, counts = 0, [], {"missing": 0, "other": 0, "old": 0}
    for job in jobs:
        js = store.Stem.of(out / job.key).json
        if not js.is_file():
            counts["missing"] += 1
            continue
        try:
            meta = read_json_object(js, "speed row")
        except ValueError as err:
            print(f"FAIL {job.key}: {err}")
            failed += 1
            continue
        if store.mismatch(job.identity, meta):
            counts["other"] += 1  # made with other settings: not a row these flags publish
            continue
        sealed = content_check(meta)
        problems = (["edited after it was saved (its content checksum differs)"] if sealed is False
                    else row_problems(meta.get("row")))
        if problems:
            print(f"FAIL {job.key}: " + "; ".join(problems))
            failed += 1
        elif job.kwargs["arm"] in OLD_ARMS:
            counts["old"] += 1
        else:
            face_ok.append((sealed is None, job, meta["row"]))
    if not (face_ok or failed or counts["old"]):
        raise ValueError(f"no saved rows of these settings in {out} ({counts['missing']} runs selected, "
                         f"{counts['other']} saved with other settings): give the flags the rows were made with")
    # Rows no checksum vouches for are replanned first; of the others a random draw, so that an edit
    # cannot count on staying unchecked.
    unsealed = [x for x in face_ok if x[0]]
    sealed_rows = [x for x in face_ok if not x[0]]
    pick = (unsealed + (rng or random.Random()).sample(sealed_rows, len(sealed_rows)))[:k]
    for no_checksum, job, row in pick:
        kw = job.kwargs
        try:
            again = plan_process(kw["scenario"], kw["seed"], kw["arm"], kw["budget"], kw["dgb"], kw["physics_threads"],
                                 replay=(row["iterations"], row["rounds"]))
        except RuntimeError as err:  # e.g. the replan's own replay check refused its trajectory
            print(f"FAIL {job.key}: the replan failed: {err}")
            failed += 1
            continue
        notes = [] if row.get("actions_sha256") else ["the row records no actions digest: compared by counts, length"]
        if no_checksum:
            notes.append("no content checksum")
        differ = replan_differences(row, again)
        tts = (f"TTS {row['tts_cpu']:.2f} CPU-s in the row, {again['tts_cpu']:.2f} here" if row["success"]
               and again["tts_cpu"] is not None else "unsolved")
        if differ:
            failed += 1
            if kw["arm"] == "guided-torch":
                notes.append("its torch sampler follows the CPU: made on another machine, it need not be an edit")
            print(f"FAIL {job.key}: the replan differs: " + "; ".join(differ + notes))
        else:
            print(f"ok   {job.key}: replanned the same ({row['path_steps']} steps, length {row['length']:.6f}; {tts})"
                  + "".join(f"; {n}" for n in notes))
    print(f"verify: {len(pick)} rows replanned, {len(face_ok) + counts['old'] - len(pick)} checked on their face only"
          + (f" ({counts['old']} of the old arm, never replanned)" if counts["old"] else "")
          + f", {failed} failed; {counts['missing']} runs of these settings not in {out}"
          + (f", {counts['other']} saved with other settings (not checked)" if counts["other"] else ""))
    return failed


def quartiles(values: list[float]) -> tuple[float, float, float]:
    """q1, median, q3; an unsolved run (inf) counts as slower than every solved one (a quartile that
    falls on or beside one is inf)."""
    import numpy as np

    big = 1e12
    a = np.minimum(np.asarray(values, dtype=float), big)
    return tuple(float("inf") if v > big / 1e3 else float(v) for v in (np.percentile(a, q) for q in (25, 50, 75)))


def table(rows: list[dict], budget: float) -> str:
    """The markdown table: one line per arm (the benchmark scenarios, then the unseen mazes if any),
    then one per problem (TTS and length per arm)."""
    arms = [a for a in ARMS if any(r["arm"] == a for r in rows)]
    problems = sorted({(r["scenario"], r["seed"]) for r in rows}, key=lambda p: (p[0].startswith(UNSEEN_PREFIX), p))
    unseen = [r for r in rows if r["scenario"].startswith(UNSEEN_PREFIX)]
    lines = [f"Budget {budget:g} CPU-s per run, first solution; {len(problems)} problems; one process per run, "
             f"one thread.", ""]

    def fmt(v):
        return f">{budget:g}" if v == math.inf else f"{v:.1f}"

    for title, group in (("benchmark scenarios", [r for r in rows if r not in unseen]), ("unseen generated mazes", unseen)):
        if not group:
            continue
        if unseen:
            lines += [f"**{title}** ({len({(r['scenario'], r['seed']) for r in group})} problems)", ""]
        lines += _summary_lines(group, arms, fmt) + [""]
    lines.pop()
    lines += ["", "| scenario | seed | " + " | ".join(f"{a} TTS | {a} len" for a in arms) + " |",
              "| --- | ---: | " + " | ".join("---: | ---:" for _ in arms) + " |"]
    for sc, seed in problems:
        cells = []
        for arm in arms:
            r = next((r for r in rows if r["arm"] == arm and r["scenario"] == sc and r["seed"] == seed), None)
            if r is None:
                cells += ["-", "-"]
            elif r["success"]:
                cells += [f"{r['tts_cpu']:.1f}", f"{r['length']:.2f}"]
            else:
                cells += [fmt(math.inf), "-"]
        lines.append(f"| {sc} | {seed} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _summary_lines(rows: list[dict], arms: list[str], fmt) -> list[str]:
    """One line per arm (of those with rows here): success, TTS quartiles, the step counts and the
    median length over the goal-region bound (:func:`region_bound`) of the solved runs."""
    lines = ["| arm | runs | solved | TTS q1 | TTS median | TTS q3 | elapsed TTS median | env steps / CPU-s "
             "| env steps / solution | sampler calls / solution | length / region bound median |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for arm in arms:
        rs = [r for r in rows if r["arm"] == arm]
        if not rs:
            continue
        tts = [r["tts_cpu"] if r["success"] else math.inf for r in rs]
        wall = [r["tts_wall"] if r["success"] else math.inf for r in rs]
        solved = [r for r in rs if r["success"]]
        steps_per_s = sum(r["env_steps"] for r in rs) / max(1e-9, sum(r["search_cpu"] for r in rs))
        per_sol = sum(r["env_steps"] for r in solved) / max(1, len(solved))
        calls = sum(r["rounds"] for r in solved) / max(1, len(solved))
        q1, q2, q3 = quartiles(tts)
        over = [r["length"] / region_bound(r["scenario"]) for r in solved]
        lines.append(f"| {arm} | {len(rs)} | {len(solved)} | {fmt(q1)} | {fmt(q2)} | {fmt(q3)} | "
                     f"{fmt(quartiles(wall)[1])} | {steps_per_s:.0f} | {per_sol:.0f} | {calls:.0f} | "
                     + (f"{statistics.median(over):.3f} |" if over else "- |"))
    return lines


def region_bound(problem: str) -> float:
    """No successful path of ``problem`` (a problem name) is shorter than this, maze units: the
    geodesic lower bound to the goal less the success radius (``scenario_summary``'s
    ``geodesic_to_goal_region``, unrounded)."""
    from ditree_gym.envs.scenarios import get_scenario
    from ditree_gym.params import SUCCESS_RADIUS

    return get_scenario(problem_scenario(problem)).geodesic_lower_bound() - SUCCESS_RADIUS


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="benchmarks/speed.py", description=__doc__.split("\n")[0])
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--compare", action="store_true",
                      help="run the arms side by side (rev1, rev2, and old with --old-tree)")
    mode.add_argument("--verify", type=int, default=None, metavar="K",
                      help="plan nothing new: check the saved rows these flags select in --out and replan K of them "
                           "(default arms: the portable ones but old; default --unseen: every generated maze)")
    ap.add_argument("--arms", nargs="+", default=None, choices=list(ARMS))
    ap.add_argument("--scenarios", nargs="*", default=None,
                    help="default: the 15 in table order (none: only the --unseen mazes)")
    ap.add_argument("--seeds", nargs="+", type=int, default=SEEDS)
    ap.add_argument("--unseen", type=int, default=None, metavar="K",
                    help="also the first K generated mazes of benchmarks/postprocess.py (every arm but old; default 0)")
    ap.add_argument("--budget", type=float, default=120.0, help="CPU seconds per run (default 120)")
    ap.add_argument("--dgb", type=float, default=0.85)
    ap.add_argument("--physics-threads", type=int, default=1)
    ap.add_argument("--old-tree", default=None, help="a checkout whose code runs the 'old' arm (revision 1)")
    ap.add_argument("--workers", type=int, default=1, help="plans side by side (each on its own CPU clock)")
    ap.add_argument("--out", default="runs/benchmarks/speed")
    ap.add_argument("--worker", nargs=3, metavar=("SCENARIO", "SEED", "ARM"), help=argparse.SUPPRESS)
    ap.add_argument("--replay", nargs=2, type=int, metavar=("ITERATIONS", "ROUNDS"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        sc, seed, arm = args.worker
        print(json.dumps(run_one(sc, int(seed), arm, args.budget, args.dgb, args.physics_threads, args.replay)),
              flush=True)
        return 0
    from ditree_gym import runner
    from ditree_gym._io import write_text
    from ditree_gym.bench import check_run_settings, table_scenarios
    from ditree_gym.envs.scenarios import get_scenario

    if not args.compare and args.verify is None:
        ap.error("nothing to do: give --compare or --verify K")
    if args.verify is not None and args.verify < 1:
        ap.error(f"--verify K replans K rows: K must be at least 1, got {args.verify}")
    default_arms = ["old", "rev1", "rev2"] if args.old_tree else ["rev1", "rev2"]
    if args.verify is not None:  # the arms whose plans are portable (old: face checks only)
        default_arms = [a for a in ARMS if ARMS[a].get("proposer", "flow") in PORTABLE_PROPOSERS
                        and (a not in OLD_ARMS or args.old_tree)]
    arms = args.arms or default_arms
    for arm in set(arms) & set(OLD_ARMS):
        if not args.old_tree:
            ap.error(f"the {arm!r} arm needs --old-tree DIR")
    old_tree = None if args.old_tree is None else str(Path(args.old_tree).resolve())
    if old_tree is not None and not (Path(old_tree) / "ditree_gym" / "planners" / "rrt.py").is_file():
        ap.error(f"--old-tree {args.old_tree}: no ditree_gym/planners/rrt.py there")
    from ditree_gym.bench.postprocess import UNSEEN_SPECS

    n_unseen = args.unseen
    if n_unseen is None:
        n_unseen = len(UNSEEN_SPECS) if args.verify is not None else 0
    if not 0 <= n_unseen <= len(UNSEEN_SPECS):
        ap.error(f"--unseen must be between 0 and {len(UNSEEN_SPECS)}, got {args.unseen}")
    # Every setting is named here, before any plan starts (a run would only fail in its process).
    scenarios = table_scenarios() if args.scenarios is None else args.scenarios
    if not scenarios and not n_unseen:
        ap.error("no problems: --scenarios is empty and --unseen is 0")
    for sc in scenarios:
        if sc.startswith(UNSEEN_PREFIX):
            ap.error(f"--scenarios {sc}: the generated mazes are chosen with --unseen K, not by name")
        try:
            get_scenario(sc)
        except KeyError as err:
            ap.error(f"--scenarios: {err.args[0] if err.args else err}")
    if any(len(set(v)) < len(v) for v in (arms, scenarios, args.seeds)):
        ap.error("--arms, --scenarios and --seeds must not repeat a value")
    if any(seed < 0 for seed in args.seeds):
        ap.error(f"--seeds must be non-negative integers, got {args.seeds}")
    if not (math.isfinite(args.budget) and args.budget > 0):
        ap.error(f"--budget must be a positive number of CPU seconds, got {args.budget}")
    if not 0.0 <= args.dgb <= 1.0:
        ap.error(f"--dgb must be a number in [0, 1], got {args.dgb}")
    if args.physics_threads < 1:
        ap.error(f"--physics-threads must be at least 1, got {args.physics_threads}")
    if args.verify is not None and not Path(args.out).is_dir():
        ap.error(f"--out {args.out}: no such folder, so no saved rows to verify")
    if args.compare:
        check_run_settings(ap, args.workers, args.out)
    unseen = [f"{UNSEEN_PREFIX}{k}" for k in range(n_unseen)]
    jobs = []
    for seed in args.seeds:  # problem-major: a problem's arms run one after another, under like conditions
        for sc in scenarios + unseen:
            for arm in arms:
                if arm in OLD_ARMS and sc in unseen:
                    continue
                kw = {"scenario": sc, "seed": seed, "arm": arm, "budget": args.budget, "dgb": args.dgb,
                      "physics_threads": args.physics_threads, "old_tree": old_tree if arm in OLD_ARMS else None}
                jobs.append(runner.Job(f"runs/{arm}/{sc}/seed{seed}", "ditree_gym.bench.speed:speed_job", kw,
                                       {"config": kw, **arm_identity(arm)}))
    if args.verify is not None:
        try:
            return 1 if verify(jobs, Path(args.out), args.verify) else 0
        except ValueError as err:
            print(f"speed: {err}", file=sys.stderr)
            return 2
    out = Path(args.out)
    rows: list[dict] = []

    def on_done(done):
        rows.append(done.sidecar["row"])
        if not done.reused:
            r = done.sidecar["row"]
            tts = f"{r['tts_cpu']:6.2f}" if r["success"] else "   -  "
            print(f"{r['arm']:5s} {r['scenario']:16s} {r['seed']:4d} {'ok ' if r['success'] else 'FAIL'} TTS {tts} "
                  f"CPU-s  {r['rounds']:5d} calls  {r['env_steps']:6d} steps  len {r['length']:.2f}", flush=True)

    try:
        res = runner.run_all(jobs, out, workers=args.workers, stale="redo", desc="speed", on_done=on_done)
    except runner.RunnerError as err:
        print(f"speed: {err}", file=sys.stderr)
        return 2
    text = table(rows, args.budget)
    write_text(out / "speed.md", text)
    print(text)
    print(f"{res['reused']} runs already in {out}, {res['made']} planned", file=sys.stderr)
    return 130 if res["interrupted"] else 0


if __name__ == "__main__":
    sys.exit(main())

"""ditree-gym: DiTree kinodynamic planning and H-Graph path hybridization on the MuJoCo AntMaze.

Subcommands: scenarios (list the 15 benchmark scenarios), rollout (walk the ant through a scenario and
film it), plan (plan with an agent and write results, figures and a video), study (the paper's study:
plan, fuse and tabulate), video (videos from saved results). "python -m ditree_gym" works too; each
subcommand has its own --help.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from pathlib import Path

import numpy as np

from ditree_gym._io import atomic_path, write_json


def cmd_scenarios(args) -> int:
    from ditree_gym.envs.scenarios import load_scenarios, scenario_summary
    from ditree_gym.params import COLLISION_RADIUS, MAZE_SCALE, SUCCESS_RADIUS

    rows = [scenario_summary(s) for s in load_scenarios().values()]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    head = (f"{'id':<30} {'map':<15} {'size':>7} {'start':>9} {'goal':>9} {'straight':>9} {'geodesic':>9} "
            f"{'to region':>9}")
    print(head)
    print("-" * len(head))
    for r in rows:
        size = f"{r['rows']}x{r['cols']}"
        geo, region = (("unreach.", "unreach.") if r["geodesic_lower_bound"] is None
                       else (f"{r['geodesic_lower_bound']:.2f}", f"{r['geodesic_to_goal_region']:.2f}"))
        print(f"{'DiTreeAntMaze-' + r['name']:<30} {r['maze']:<15} {size:>7} {str(r['start_cell']):>9} "
              f"{str(r['goal_cell']):>9} {r['straight_line']:>9.2f} {geo:>9} {region:>9}")
    print(f"\nLengths in maze units (cell = {MAZE_SCALE:g}). geodesic: shortest path of the centre among walls inflated "
          f"by the {COLLISION_RADIUS:g} collision radius, start to goal point; to region: the same to the goal's "
          f"{SUCCESS_RADIUS:g}-unit success disk, below which no successful trajectory can go.")
    return 0


def cmd_rollout(args) -> int:
    from ditree_gym.envs.dynamics import smooth_random_actions
    from ditree_gym.envs.planning import replay
    from ditree_gym.envs.scenarios import get_scenario
    from ditree_gym.render import plot_trajectories, write_rollout_video

    scenario = get_scenario(args.scenario)
    out = Path(args.out)
    rng = np.random.default_rng(args.seed)
    say = (lambda text: None) if args.no_progress else (lambda text: print(f"ditree-gym: {text}", file=sys.stderr))
    say(f"rollout: driving the {args.policy} policy for at most {args.steps} steps in {scenario.name}")
    t0 = time.perf_counter()
    if args.policy == "navigator":
        # The expert walking the breadth-first cell route (the dataset's navigator, without its noise).
        from ditree_gym.datasets.episodes import navigate
        from ditree_gym.envs.ant_maze import DiTreeAntMazeEnv
        from ditree_gym.expert import ExpertPolicy

        from tqdm.auto import tqdm

        env = DiTreeAntMazeEnv(scenario, terminate_on_collision=False)
        env.reset(seed=args.seed)
        policy = ExpertPolicy.load()
        with tqdm(total=args.steps, desc=f"drive {scenario.name}", unit="step", leave=False,
                  disable=True if args.no_progress else None) as bar:
            episode = navigate(scenario.maze, scenario.start_cell, scenario.goal_cell, policy, rng,
                               max_steps=args.steps, noise=False, random_yaw=False, env=env,
                               on_step=lambda: bar.update(1))
        actions = episode.actions
    else:
        actions = smooth_random_actions(rng, args.steps)
    drive_seconds = time.perf_counter() - t0
    # What is reported is the replay of those actions from the start in a fresh environment.
    say(f"rollout: {len(actions)} steps driven in {drive_seconds:.1f} s; replaying them, then the figure and "
        f"two videos of {len(actions) + 1} frames each")
    result = replay(scenario, actions, seed=args.seed)
    xy = result.xy
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / "rollout.npz") as tmp:
        np.savez_compressed(tmp, snapshots=result.snapshots, actions=result.actions)
    plot_trajectories(scenario, {args.policy: xy}, highlight=args.policy,
                      title=f"{scenario.name}: {len(result.actions)} steps, {result.status}", path=out / "trajectory.png")
    write_rollout_video(out / "rollout_top.mp4", scenario, result.snapshots, camera="top")
    write_rollout_video(out / "rollout_follow.mp4", scenario, result.snapshots, camera="follow")
    summary = {
        "scenario": scenario.name, "policy": args.policy, "seed": args.seed, "steps": len(result.actions),
        "status": result.status, "length": result.length,
        "geodesic_lower_bound": scenario.geodesic_lower_bound(), "drive_seconds": drive_seconds,
        "files": ["rollout.npz", "trajectory.png", "rollout_top.mp4", "rollout_follow.mp4"],
    }
    write_json(out / "summary.json", summary)
    print(json.dumps(summary, indent=2))
    return 0


def cmd_plan(args) -> int:
    from ditree_gym.envs.scenarios import get_scenario
    from ditree_gym.agents import AGENTS, hgraph_names, make_agent
    from ditree_gym.agents.artifacts import result_row, write_artifacts
    from ditree_gym.planners.results import PlanResult, PoolResult, result_paths
    from ditree_gym.planners.rrt import Budget

    started_wall, started_cpu = time.perf_counter(), time.process_time()
    # Every argument is checked before torch is imported, the sampler loaded or anything planned (no
    # progress bar first).
    if args.threads < 1:
        raise ValueError(f"--threads must be at least 1, got {args.threads}")
    given = None  # the command line's Budget, which carries its clock to the planner
    if args.budget is not None or args.iterations is not None:
        try:
            given = Budget(args.budget, args.iterations, args.clock)
        except ValueError as err:
            flag = "--budget" if args.budget is not None and "time budget" in str(err) else "--iterations"
            raise ValueError(f"{flag}: {err}") from None
    if args.shortcut_rounds is not None:
        if args.post != "shortcut":
            raise ValueError("--shortcut-rounds applies with --post shortcut")
        from ditree_gym.hybrid import ShortcutConfig

        ShortcutConfig(rounds=args.shortcut_rounds)  # a bad value fails before any planning
    scenarios = [get_scenario(name) for name in args.scenario]  # unknown names fail before any planning
    twice = sorted({s.name for s in scenarios if sum(t.name == s.name for t in scenarios) > 1})
    if twice:
        raise ValueError(f"--scenario names {', '.join(twice)} more than once")
    overrides = {"progress": not args.no_progress}
    if args.proposer is not None:
        overrides["proposer"] = args.proposer
    if args.seed is not None:
        if (args.agent in AGENTS and AGENTS[args.agent].pool) or args.agent in hgraph_names():
            raise ValueError(f"--seed applies to single-run agents; {args.agent!r} takes its seeds from its preset in planners/")
        overrides["seed"] = args.seed
    for flag, key in (("revision", "revision"), ("physics_threads", "physics_threads")):
        if getattr(args, flag) is not None:
            if args.agent.startswith("ompl-"):
                raise ValueError(f"--{flag.replace('_', '-')} applies to DiTree agents; {args.agent!r} is OMPL's planner")
            overrides[key] = getattr(args, flag)
    agent = make_agent(args.agent, **overrides)
    if given is None:  # the preset's budget, counted on --clock
        if agent.budget is None:
            raise ValueError(f"agent {args.agent!r} has no preset budget: give --budget and/or --iterations")
        given = Budget(agent.budget.seconds, agent.budget.iterations, args.clock)
    import torch

    # One torch thread by default, as the planner benchmarks run it: beside other load, torch's default
    # of one thread per core oversubscribes the CPU (measured while a study loaded both cores:
    # `plan --agent factorial --iterations 3` took 105 s with the default threads, 13 s with one).
    torch.set_num_threads(args.threads)
    results = agent.study(scenarios, out=args.out, budget=given)
    from ditree_gym.render import VIDEO_EVERY

    every = VIDEO_EVERY if args.video_every is None else args.video_every
    by_name = {s.name: s for s in scenarios}
    pools = getattr(agent, "pool_results", {})  # an H-Graph agent's pools, by scenario
    rows = []
    for name, res in results.items():
        files = write_artifacts(by_name[name], res, args.out, video=not args.no_video, video_every=every,
                                name=agent.name, pool=pools.get(name))
        row = result_row(name, res, pool=pools.get(name))
        if args.post == "shortcut":
            row.update(_post_shortcut(by_name[name], res, Path(args.out), agent.name, args.shortcut_rounds,
                                      video=not args.no_video, every=every))
        chosen = res.best if isinstance(res, PoolResult) else res
        if isinstance(chosen, PlanResult) and chosen.label:  # the chosen run's own files, beside its figures
            files += list(result_paths(Path(args.out) / name / chosen.label))
        row["folder"] = str(Path(args.out) / name)
        row["files"] = sorted({str(f) for f in files if Path(f).is_file()} | set(row.pop("shortcut_files", [])))
        rows.append(row)
    print(json.dumps({"agent": args.agent, "out": str(args.out), "budget": given.as_dict(),
                      "elapsed_s": round(time.perf_counter() - started_wall, 1),
                      "cpu_s": round(time.process_time() - started_cpu, 1), "results": rows}, indent=2))
    if len(results) < len(args.scenario) or any(r["interrupted"] for r in rows):
        print(f"ditree-gym: interrupted; finished runs are kept in {args.out} (rerun to resume)", file=sys.stderr)
        return 130
    return 0


def _post_shortcut(scenario, result, out: Path, agent_name: str, rounds: int | None, *, video: bool, every: int) -> dict:
    """``--post shortcut``: shorten the agent's trajectory (a pool's best, an H-Graph's fused one) by
    kinodynamic shortcutting; saved as ``out/<scenario>/<agent>+shortcut.{npz,json,png,mp4}``.

    A saved shortcut of the same input (same actions) made by the same code and settings
    (:func:`~ditree_gym.hybrid.core.made_with`) is reused, as planning resumes."""
    import hashlib

    from ditree_gym.hybrid import ShortcutConfig, shortcut
    from ditree_gym.hybrid.core import made_with
    from ditree_gym.hybrid.result import gain_pct, saved_hybrid
    from ditree_gym.planners.results import PoolResult
    from ditree_gym.render import plot_trajectories, write_rollout_video

    source = result.best if isinstance(result, PoolResult) else result
    if source is None or not source.success:
        return {"shortcut_length": None, "shortcut_note": "no successful trajectory to shorten"}
    digest = hashlib.sha256(np.ascontiguousarray(source.actions, dtype=np.float64).tobytes()).hexdigest()[:16]
    config = ShortcutConfig() if rounds is None else ShortcutConfig(rounds=rounds)
    made_from = {"input_actions_sha256": digest, "agent": agent_name, "made_with": made_with(config)}
    stem = out / scenario.name / f"{agent_name}+shortcut"
    done = saved_hybrid(stem, made_from, scenario=scenario)
    if done is None:
        done = shortcut(source, scenario, config)
        done.save(stem, extra=made_from)
        plot_trajectories(scenario, {"input": source.xy, "shortcut": done.xy}, highlight="shortcut",
                          title=f"{scenario.name}: {done.input_length:.2f} -> {done.length:.2f} units "
                                f"({done.shortcuts_accepted} shortcuts)", path=stem.with_suffix(".png"))
        if video and len(done.actions):
            write_rollout_video(stem.with_suffix(".mp4"), scenario, done.snapshots, every=every)
    gain = gain_pct(done.input_length, done.length)
    files = [str(stem.with_suffix(ext)) for ext in (".npz", ".json", ".png", ".mp4") if stem.with_suffix(ext).is_file()]
    return {"shortcut_length": round(done.length, 2), "shortcut_gain_pct": None if gain is None else round(gain, 2),
            "shortcuts_accepted": done.shortcuts_accepted, "shortcut_s": round(done.time_s, 1), "shortcut_files": files}


def cmd_study(args) -> int:
    from ditree_gym.study import plan_study, write_tables
    from ditree_gym.study.runner import resolve_scenarios

    # What each study plans (the ablation's candidates are the factorial's; homotopy plans nothing).
    plans = {"factorial": ["factorial"], "ablation": ["factorial"], "rs": ["rs"], "homotopy": [],
             "all": ["factorial", "rs"]}[args.study]
    tables = {"factorial": ["factorial"], "ablation": ["ablation"], "rs": ["rs"], "homotopy": ["homotopy"],
              "all": ["factorial", "ablation", "rs", "homotopy"]}[args.study]
    root = args.from_ if args.from_ is not None else args.out
    if args.from_ is not None:
        if not Path(root).is_dir():
            raise ValueError(f"--from {root!r}: no such study folder")
        # --from plans nothing: the folder's study.json fixes budget and clock, so a setting for planning is an error.
        ignored = [flag for flag, value in (("--budget", args.budget), ("--iterations", args.iterations),
                                            ("--clock", args.clock), ("--address", args.address)) if value is not None]
        if ignored:
            raise ValueError(f"--from only rebuilds the tables from the saved study (its study.json fixes the budget "
                             f"and clock of every candidate); {', '.join(ignored)} would plan: leave "
                             f"{'it' if len(ignored) == 1 else 'them'} out, or plan with --out")
        plans = []  # tables and figures from saved results only
    scenarios = [s.name for s in resolve_scenarios(args.scenarios)]  # unknown or repeated names: refused now
    for study in plans:
        res = plan_study(study, args.out, scenarios=scenarios, budget=args.budget, iterations=args.iterations,
                         clock=args.clock or "cpu", workers=args.workers, backend=args.backend, address=args.address,
                         progress=not args.no_progress)
        print(json.dumps(dict(res, study=study)), file=sys.stderr)
        if res["interrupted"]:
            print(f"ditree-gym: interrupted; finished candidates are kept in {res['folder']} (rerun to resume)",
                  file=sys.stderr)
            return 130
    try:
        report = write_tables(root, scenarios, studies=tables)
    except OSError as err:  # checked before anything is written; what is left: a disk that fills up meanwhile
        raise ValueError(f"cannot write the study's tables or fused results under {root} ({err.strerror or err}"
                         f"{': ' + str(err.filename) if err.filename else ''})") from None
    print(json.dumps(report["digest"], indent=2))
    return 0


def cmd_video(args) -> int:
    """Videos from saved results, without planning: one per result, or with --compare one grid."""
    from ditree_gym.agents.saved import load_saved, saved_results, scenario_of
    from ditree_gym.hybrid.result import HybridResult
    from ditree_gym.render import (VIDEO_EVERY, check_video_path, comparison_frames, frame_count, hybrid_frames,
                                   plan_frames, write_video)

    every = VIDEO_EVERY if args.every is None else args.every
    for name, value, low in (("--every", every, 1), ("--height", args.height, 64), ("--limit", args.limit, 1)):
        if value is not None and value < low:
            raise ValueError(f"{name} must be at least {low}, got {value}")
    if args.compare and args.results:
        raise ValueError("give results either as arguments (one video each) or after --compare (one grid), not both")
    named = saved_results(args.compare or args.results)
    if not named:
        raise ValueError("no results: name result files or folders (see `ditree-gym video --help`)")
    suffix = "." + args.format if args.format else None
    jobs = []  # (out path, frames, n states)
    if args.compare:
        out = Path(args.out) if args.out else named[0][1].parent / "compare.mp4"
        out = check_video_path(out.with_suffix(suffix) if suffix else out)  # before any loading or rendering
        loaded = [(label, load_saved(stem)) for label, stem in named]
        loaded = [(label, r) for label, r in loaded if args.all or r.success]
        still = [label for label, r in loaded if len(r.snapshots) < 2]
        if still:  # failed results saved compact keep no trajectory: a panel would show the start only
            print(f"ditree-gym: leaving out {len(still)} failed result(s) saved without a trajectory: "
                  f"{', '.join(still)}", file=sys.stderr)
            loaded = [(label, r) for label, r in loaded if len(r.snapshots) >= 2]
        if not loaded:
            raise ValueError("no successful result to compare (--all includes failed ones that kept their trajectory)")
        loaded.sort(key=lambda item: item[1].length)
        if len(loaded) > args.limit:
            print(f"ditree-gym: comparing the {args.limit} shortest of {len(loaded)} results (--limit)", file=sys.stderr)
            loaded = loaded[: args.limit]
        scenarios = {scenario_of(r).name for _, r in loaded}
        if len(scenarios) > 1:
            raise ValueError(f"--compare needs results of one scenario, got {sorted(scenarios)}")
        frames = comparison_frames(scenario_of(loaded[0][1]), {label: r.snapshots for label, r in loaded}, every,
                                   height=args.height or 360)
        jobs.append((out, frames, max(len(r.snapshots) for _, r in loaded)))
    else:
        if args.out and len(named) > 1:
            raise ValueError("--out names one file: give one result, or leave --out out (videos go beside the results)")
        outs = []
        for label, stem in named:  # every output checked before any result is loaded or rendered
            out = Path(args.out) if args.out else stem.with_name(stem.name + ".video.mp4")
            outs.append(check_video_path(out.with_suffix(suffix) if suffix else out))
        for (label, stem), out in zip(named, outs):
            result = load_saved(stem)
            if len(result.snapshots) < 2:
                # A failed candidate saved compact (a study's) keeps only its summary, no trajectory:
                # its video would be one frame of the ant at the start.
                raise ValueError(f"{stem}: a failed result ({result.status}) with no trajectory (a compact file, as a "
                                 f"study saves, keeps only a failure's summary): there is nothing to show")
            scenario = scenario_of(result)
            height = args.height or 480
            if isinstance(result, HybridResult):
                cands = {}
                for cand in result.labels:
                    try:
                        cands[cand] = load_saved(stem.parent / cand).xy  # compact files: xy by replay
                    except (ValueError, OSError):
                        pass  # a candidate not saved beside the fused result: drawn without it
                frames = hybrid_frames(scenario, result, cands, agent=args.agent or stem.name, every=every,
                                       height=height, follow=not args.no_follow)
            else:
                agent = args.agent or f"{result.params.get('agent', '')} {label}".strip()
                frames = plan_frames(scenario, result.snapshots, agent, every, height, follow=not args.no_follow)
            jobs.append((out, frames, len(result.snapshots)))
    report = []
    for out, frames, n_states in jobs:
        count = [0]

        def counted(frames=frames, count=count):
            for f in frames:
                count[0] += 1
                yield f

        t0 = time.perf_counter()
        write_video(out, counted(), total=frame_count(n_states, every))
        seconds = time.perf_counter() - t0
        report.append({"out": str(out), "states": int(n_states), "every": every, "frames": count[0],
                       "seconds": round(seconds, 2), "frames_per_s": round(count[0] / seconds, 2)})
    print(json.dumps(report if len(report) > 1 else report[0], indent=2))
    return 0


#: What ``study --clock`` and ``plan --clock`` accept (:data:`ditree_gym.planners.rrt.CLOCKS`) and what ``study
#: --backend`` accepts (:data:`ditree_gym.study.runner.BACKENDS`), spelled here so that ``--help`` imports
#: neither the planners nor the study (a test keeps them equal).
CLOCK_CHOICES = ("cpu", "wall")
BACKEND_CHOICES = ("local", "ray")

EXAMPLES = """examples:
  ditree-gym scenarios
  ditree-gym plan --scenario Shapes2 --agent baseline --budget 120 --out runs/plan
  ditree-gym plan --scenario Narrow --agent rrt --iterations 2000 --clock wall
  ditree-gym plan --scenario Shapes --agent hgraph-factorial --post shortcut --out runs/hg
  ditree-gym rollout --scenario Narrow --steps 400 --out runs/narrow
  ditree-gym study factorial --from results/study
  ditree-gym video runs/plan/Shapes2/seed42-dgb0.85-rs1 --out plan.mp4
  ditree-gym video --compare runs/plan/Shapes2 --out compare.gif

Budgets count CPU seconds of the planning process by default (--clock cpu), the same on a busy
machine as on an idle one; --clock wall counts elapsed seconds."""


class _HelpFormatter(argparse.HelpFormatter):
    """Every option's default shown, unless its help states it already or it has none (None, or False for a flag)."""

    def _get_help_string(self, action):
        text = action.help or ""
        default = action.default
        if ("default" in text or default is None or default is False or default is argparse.SUPPRESS
                or isinstance(action, argparse._VersionAction)):
            return text
        shown = " ".join(map(str, default)) if isinstance(default, (list, tuple)) else default
        return f"{text} (default: {shown})"


class _TopHelpFormatter(_HelpFormatter, argparse.RawDescriptionHelpFormatter):
    """The top level's description and examples as written (line breaks kept), defaults shown."""


def _agent_names() -> list[str]:
    """The agent presets (``planners/*.toml``), read from the folder: ``--help`` imports no planner."""
    from ditree_gym._resources import data_dir

    return sorted(p.stem for p in data_dir("planners").glob("*.toml"))


def _one_of(what: str, names) -> "callable":
    """An argparse ``type`` naming the known values in its error (argparse's own ``choices`` message
    says only "invalid choice"); used together with ``choices`` so that ``--help`` lists them."""
    def check(value: str) -> str:
        if value not in names:
            raise argparse.ArgumentTypeError(f"unknown {what} {value!r}; known: {', '.join(names)}")
        return value

    return check


def build_parser() -> argparse.ArgumentParser:
    import platform

    import mujoco

    from ditree_gym import ENV_REVISION, __version__

    parser = argparse.ArgumentParser(prog="ditree-gym", description=__doc__, epilog=EXAMPLES,
                                     formatter_class=_TopHelpFormatter)
    parser.add_argument("--version", action="version",
                        version=f"%(prog)s {__version__} (env revision {ENV_REVISION}, MuJoCo {mujoco.__version__}, "
                                f"Python {platform.python_version()})")
    sub = parser.add_subparsers(dest="command", required=True)

    def add(name, help, description=None):
        return sub.add_parser(name, help=help, description=description or help, formatter_class=_HelpFormatter)

    p = add("scenarios", "list the benchmark scenarios with map size, straight-line distance and geodesic lower bound")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_scenarios)
    p = add("rollout", "roll the ant out in a scenario and write a video and a figure",
            "Roll the ant out in a scenario (the shipped expert along the BFS cell route, or smooth random torques), "
            "replay the actions from the start in a fresh environment, and write that replay's arrays, a figure and "
            "two videos (top and follow camera) into --out, with a progress bar for the drive and each video.")
    p.add_argument("--scenario", default="Shapes2", help="scenario name, e.g. Shapes2 (see `ditree-gym scenarios`)")
    p.add_argument("--policy", choices=["navigator", "random"], default="navigator",
                   help="navigator: the shipped expert walking the BFS cell route to the goal; random: smooth random torques")
    p.add_argument("--steps", type=int, default=2000, help="at most this many env steps of 0.05 s (default 2000)")
    p.add_argument("--seed", type=int, default=0, help="seed of the environment reset and of the random torques")
    p.add_argument("--out", default="runs/rollout", help="output folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_rollout)
    agents = _agent_names()
    p = add("plan", f"plan with an agent ({', '.join(agents)}); writes results, tree figures and a video of the "
                    "replayed trajectory (H-Graph agents: also the fused result, its figure and video)")
    p.add_argument("--scenario", nargs="+", default=["Shapes2"], help="one or more scenario names (default Shapes2)")
    p.add_argument("--agent", default="baseline", choices=agents, type=_one_of("agent", agents), metavar="AGENT",
                   help=f"agent preset in planners/, one of: {', '.join(agents)} (default baseline)")
    p.add_argument("--budget", type=float, default=None,
                   help="seconds per path on --clock (default: the preset's, e.g. 120 for baseline)")
    p.add_argument("--clock", choices=CLOCK_CHOICES, type=_one_of("clock", CLOCK_CHOICES), default="cpu",
                   help="what --budget counts: cpu (the planning process's CPU seconds, load-independent, as "
                        "study does) or wall (elapsed seconds)")
    p.add_argument("--iterations", type=int, default=None, help="edges per path (policy-mpc: sampler queries); with it a seed fixes the run bit for bit")
    p.add_argument("--seed", type=int, default=None, help="seed of a single-run agent (pools take theirs from the preset)")
    p.add_argument("--proposer", default=None, choices=["flow", "flow-torch", "uniform"],
                   help="flow: the learned sampler in portable numerics (a seed gives the same run on any machine); "
                        "flow-torch: the same model as float32 torch (what the committed study was planned with; "
                        "its bits follow the CPU); uniform: classical uniform controls "
                        "(default: the preset's, flow for the DiTree agents)")
    p.add_argument("--revision", type=int, choices=[1, 2], default=None,
                   help="planner revision of DiTree agents (default: the preset's, 1, the paper's and the committed "
                        "study's; 2 grows the tree one edge at a time and retires nodes whose edges keep failing, "
                        "several times faster on the benchmark mazes: see planners/params.py); part of a run's identity")
    p.add_argument("--physics-threads", type=int, default=None,
                   help="threads stepping a round's edges in revision 1 (default 1; the result is the same)")
    p.add_argument("--out", default="runs/plan", help="output folder; a rerun resumes, skipping finished runs")
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads outside the search (H-Graph and shortcut tracking); the search itself always "
                        "runs on one BLAS and one torch thread, which never changes a portable result")
    p.add_argument("--no-video", action="store_true", help="skip rendering the video")
    p.add_argument("--video-every", type=int, default=None,
                   help="render every n-th state (default 8; the video then plays n x real time)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--post", choices=["none", "shortcut"], default="none",
                   help="post-process the agent's trajectory (a pool's best, an H-Graph's fused one): shortcut = "
                        "kinodynamic shortcutting (ditree_gym.hybrid.shortcut), saved as <agent>+shortcut")
    p.add_argument("--shortcut-rounds", type=int, default=None,
                   help="with --post shortcut: attempts (default 8, ditree_gym.hybrid.params.SHORTCUT_ROUNDS)")
    p.set_defaults(func=cmd_plan)
    p = add("study", "the paper's study: plan its candidates (resumable), fuse them, write Tables I-III, "
                     "the ablation and the homotopy / Frechet analysis beside the paper's numbers")
    p.add_argument("study", choices=["factorial", "rs", "ablation", "homotopy", "all"],
                   help="factorial: Table I (15 seed x DGB candidates per scenario, fused); ablation: its seed-only "
                        "and DGB-only subsets; rs: Table III (the RS sweep); homotopy: h-signature classes and "
                        "Frechet spread (plans nothing); all: every one")
    p.add_argument("--out", default="results/study", help="study folder (default results/study); a rerun resumes")
    p.add_argument("--from", dest="from_", default=None, metavar="DIR",
                   help="only regenerate the tables and figures from the study folder DIR (plans nothing)")
    p.add_argument("--scenarios", nargs="+", default=None, help="scenario names (default: all 15)")
    p.add_argument("--budget", type=float, default=None,
                   help="seconds per candidate (default: the preset's, 120 factorial, 500 RS as the paper)")
    p.add_argument("--iterations", type=int, default=None, help="edges per candidate; with it a seed fixes every run")
    p.add_argument("--clock", choices=CLOCK_CHOICES, default=None,
                   help="what --budget counts: cpu (default: the planner process's CPU seconds, load-independent) or "
                        "wall (elapsed seconds)")
    p.add_argument("--workers", type=int, default=1, help="processes (local) or CPUs (ray) planning side by side: "
                                                              "1 to this machine's CPU count")
    p.add_argument("--backend", choices=BACKEND_CHOICES, type=_one_of("backend", BACKEND_CHOICES), default="local",
                   help="local (a process pool) or ray (the distributed extra)")
    p.add_argument("--address", default=None, help="with --backend ray: address of a running Ray cluster")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_study)
    p = add("video", "videos from saved results, without planning: whole maze with the growing trail "
                     "beside a follow view; H-Graph results with their candidates and bridges; "
                     "--compare: several results side by side, synchronised in simulated time")
    p.add_argument("results", nargs="*", help="result files or stems (<label>.json/.npz) or folders of them: one video "
                                              "each, written beside it as <label>.video.mp4 unless --out")
    p.add_argument("--compare", nargs="+", metavar="DIR", default=None,
                   help="folders or result files: one grid video of their successful results (default out: "
                        "compare.mp4 in the first one's folder)")
    p.add_argument("--out", default=None, help="output file (.mp4 or .gif)")
    p.add_argument("--format", choices=["mp4", "gif"], default=None, help="override the output suffix")
    p.add_argument("--every", type=int, default=None, help="render every n-th state (default 8, "
                                                           "render.VIDEO_EVERY); the video plays n x real time")
    p.add_argument("--height", type=int, default=None, help="pixels per view (default 480; 360 per --compare panel)")
    p.add_argument("--agent", default=None, help="name in the title line (default: the result's agent and label)")
    p.add_argument("--no-follow", action="store_true", help="the whole-maze view only")
    p.add_argument("--limit", type=int, default=9, help="--compare: at most this many results, the shortest (default 9)")
    p.add_argument("--all", action="store_true", help="--compare: include failed results too (those saved "
                                                          "compact keep no trajectory and are left out)")
    p.set_defaults(func=cmd_video)
    return parser


def main(argv=None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as done:  # --help, --version, or a usage error argparse has printed: its exit status
        return done.code if isinstance(done.code, int) else 2
    if getattr(args, "steps", 1) < 1:
        print("ditree-gym: error: --steps must be at least 1", file=sys.stderr)
        return 2
    if getattr(args, "video_every", None) is not None and args.video_every < 1:
        print("ditree-gym: error: --video-every must be at least 1", file=sys.stderr)
        return 2
    from ditree_gym import render
    from ditree_gym.planners.proposer import ProposerUnavailable

    render.PROGRESS = False if getattr(args, "no_progress", False) else None  # the videos' bars

    def terminate(signum, frame):  # a scheduler's or `timeout`'s SIGTERM stops like Ctrl-C: finished work is kept
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        return args.func(args)
    except (KeyError, ValueError, TypeError, ProposerUnavailable) as err:
        print(f"ditree-gym: error: {err.args[0] if err.args else err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ditree-gym: interrupted", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())

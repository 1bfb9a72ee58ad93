"""``ditree-gym plan``: plan with an agent, write its results, figures and videos
(:mod:`~ditree_gym.cli.artifacts`), and with ``--post shortcut`` shorten its trajectory.

``--robot`` is the robot the agent plans (``robot=`` of :func:`~ditree_gym.agents.make_agent`; the
Ant by default, whose runs record no robot): the car plans each scenario's maze at 1 m cells, and
its figures, video and shortcut are the car's (its goal region, its top view, its scale)."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np


def cmd_plan(args) -> int:
    from ditree_gym._io import FolderLock, check_out_folder
    from ditree_gym.agents import AGENTS, hgraph_names, make_agent
    from ditree_gym.budget import resolve_budget
    from ditree_gym.envs.scenarios import get_scenario

    started_wall, started_cpu = time.perf_counter(), time.process_time()
    # Every argument is checked before torch is imported, the sampler loaded or anything planned (no
    # progress bar first).
    if args.threads < 1:
        raise ValueError(f"--threads must be at least 1, got {args.threads}")
    # The command line's Budget (budget.resolve_budget, as `study`'s), which carries its clock to the
    # planner; without --budget and --iterations, the preset's, once the agent is made.
    given = (resolve_budget(args.budget, args.iterations, args.clock)
             if args.budget is not None or args.iterations is not None else None)
    if args.shortcut_rounds is not None:
        if args.post != "shortcut":
            raise ValueError("--shortcut-rounds applies with --post shortcut")
        from ditree_gym.hybrid import ShortcutConfig

        ShortcutConfig(rounds=args.shortcut_rounds)  # a bad value fails before any planning
    scenarios = [get_scenario(name) for name in args.scenario]  # unknown names fail before any planning
    twice = sorted({s.name for s in scenarios if sum(t.name == s.name for t in scenarios) > 1})
    if twice:
        raise ValueError(f"--scenario names {', '.join(twice)} more than once")
    overrides = {"progress": not args.no_progress, "robot": args.robot}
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
    _check_proposer(agent)
    if given is None:  # the preset's budget, counted on --clock
        given = resolve_budget(None, None, args.clock, preset=agent.budget, who=f"agent {args.agent!r}")
    from ditree_gym.cli.artifacts import check_artifact_paths

    check_artifact_paths(args.out, scenarios, agent, video=not args.no_video, post=args.post == "shortcut")
    # One writer of --out until its last figure: a second driver there (another plan, a study, a benchmark)
    # would remove this one's temporaries mid-write; it is refused before anything is planned, naming this process.
    with FolderLock(check_out_folder(args.out)):
        return _plan(args, agent, scenarios, given, started_wall, started_cpu)


def _check_proposer(agent) -> None:
    """A ProposerUnavailable, before anything is planned, when ``agent``'s proposer cannot be built for
    its robot here: the learned sampler of a robot that ships none yet (the car's, until
    ``assets/car_sampler`` is installed) would otherwise fail at the first candidate, the folder
    claimed. The Ant's is not built here: its runs load it as they always did."""
    from ditree_gym.envs.scenarios import load_scenarios
    from ditree_gym.planners.proposer import ProposerUnavailable, proposer_names
    from ditree_gym.robots.base import robot_spec

    if agent.robot == robot_spec() or agent.proposer_name not in proposer_names():
        return  # the Ant's proposer is built as it always was; OMPL's agents sample their own controls
    run = agent.run_config(next(iter(load_scenarios().values())), agent.candidates()[0])
    try:
        run.make_proposer()
    except ProposerUnavailable as err:
        raise ProposerUnavailable(f"agent {agent.name!r} with proposer {agent.proposer_name!r} cannot plan the "
                                  f"{agent.robot.name}: {err.args[0] if err.args else err}") from None


def _plan(args, agent, scenarios, given, started_wall: float, started_cpu: float) -> int:
    import torch

    from ditree_gym.cli.artifacts import result_row, write_artifacts
    from ditree_gym.planners.results import PlanResult, PoolResult
    from ditree_gym.robots.base import as_robot, robot_spec
    from ditree_gym.store import Stem

    # One torch thread by default, as the planner benchmarks run it: beside other load, torch's default
    # of one thread per core oversubscribes the CPU (measured while a study loaded both cores:
    # `plan --agent factorial --iterations 3` took 105 s with the default threads, 13 s with one).
    torch.set_num_threads(args.threads)
    results = agent.study(scenarios, out=args.out, budget=given)
    from ditree_gym.render import VIDEO_EVERY

    every = VIDEO_EVERY if args.video_every is None else args.video_every
    progress = False if args.no_progress else None  # the videos' bars: none, or on a terminal
    by_name = {s.name: s for s in scenarios}
    pools = getattr(agent, "pool_results", {})  # an H-Graph agent's pools, by scenario
    rows = []
    for name, res in results.items():
        robot = as_robot(by_name[name], agent.robot)  # the planning robot in this scenario (the car: 1 m cells)
        files = write_artifacts(robot.scenario, res, args.out, video=not args.no_video, video_every=every,
                                name=agent.name, pool=pools.get(name), progress=progress, robot=robot)
        row = result_row(name, res, pool=pools.get(name))
        if args.post == "shortcut":
            row.update(_post_shortcut(robot, res, Path(args.out), agent.name, args.shortcut_rounds,
                                      video=not args.no_video, every=every, progress=progress))
        chosen = res.best if isinstance(res, PoolResult) else res
        if isinstance(chosen, PlanResult) and chosen.label:  # the chosen run's own files, beside its figures
            stem = Stem(Path(args.out) / name / chosen.label)
            files += [stem.npz, stem.json]
        row["folder"] = str(Path(args.out) / name)
        row["files"] = sorted({str(f) for f in files if Path(f).is_file()} | set(row.pop("shortcut_files", [])))
        rows.append(row)
    print(json.dumps({"agent": args.agent, **({"robot": args.robot} if agent.robot != robot_spec() else {}),
                      "out": str(args.out), "budget": given.as_dict(),
                      "elapsed_s": round(time.perf_counter() - started_wall, 1),
                      "cpu_s": round(time.process_time() - started_cpu, 1), "results": rows}, indent=2))
    if len(results) < len(args.scenario) or any(r["interrupted"] for r in rows):
        print(f"ditree-gym: interrupted; finished runs are kept in {args.out} (rerun to resume)", file=sys.stderr)
        return 130
    return 0


def _post_shortcut(robot, result, out: Path, agent_name: str, rounds: int | None, *, video: bool, every: int,
                   progress: bool | None = None) -> dict:
    """``--post shortcut``: shorten the agent's trajectory (a pool's best, an H-Graph's fused one) by
    kinodynamic shortcutting; saved as ``out/<scenario>/<agent>+shortcut.{npz,json,png,mp4}``.
    ``robot``: the live robot that planned it, in its scenario (the shortcut's dynamics, its
    defaults at the maze's scale, the figure's goal region and the video are its own), or a scenario
    (the Ant's).

    A saved shortcut of the same input (same actions) made by the same code and settings
    (:func:`~ditree_gym.hybrid.core.made_with`) is reused, as planning resumes."""
    import hashlib

    from ditree_gym.hybrid import ShortcutConfig, shortcut
    from ditree_gym.hybrid.core import made_with
    from ditree_gym.hybrid.result import gain_pct, saved_hybrid
    from ditree_gym.planners.results import PoolResult
    from ditree_gym.render import plot_trajectories, write_rollout_video
    from ditree_gym.robots.base import as_robot
    from ditree_gym.store import Stem

    robot = as_robot(robot)
    source = result.best if isinstance(result, PoolResult) else result
    if source is None or not source.success:
        return {"shortcut_length": None, "shortcut_note": "no successful trajectory to shorten"}
    scenario = robot.scenario
    digest = hashlib.sha256(np.ascontiguousarray(source.actions, dtype=np.float64).tobytes()).hexdigest()[:16]
    # The defaults at the maze's scale: ShortcutConfig() itself at the Ant's (the same made_with, so a saved one is reused).
    config = ShortcutConfig.for_scale(scenario.maze.scale, **({} if rounds is None else {"rounds": rounds}))
    made_from = {"input_actions_sha256": digest, "agent": agent_name, "made_with": made_with(config)}
    stem = Stem(out / scenario.name / f"{agent_name}+shortcut")
    done = saved_hybrid(stem, made_from, scenario=scenario)
    if done is None:
        done = shortcut(source, scenario, config, robot=robot)
        done.save(stem, extra=made_from)
        plot_trajectories(scenario, {"input": source.xy, "shortcut": done.xy}, highlight="shortcut",
                          title=f"{scenario.name}: {done.input_length:.2f} -> {done.length:.2f} units "
                                f"({done.shortcuts_accepted} shortcuts)", path=stem.file(".png"),
                          success_radius=robot.success_radius)
        if video and len(done.actions):
            write_rollout_video(stem.file(".mp4"), scenario, done.snapshots, every=every, progress=progress,
                                robot=robot)
    gain = gain_pct(done.input_length, done.length)
    files = [str(stem.file(ext)) for ext in (".npz", ".json", ".png", ".mp4") if stem.file(ext).is_file()]
    return {"shortcut_length": round(done.length, 2), "shortcut_gain_pct": None if gain is None else round(gain, 2),
            "shortcuts_accepted": done.shortcuts_accepted, "shortcut_s": round(done.time_s, 1), "shortcut_files": files}

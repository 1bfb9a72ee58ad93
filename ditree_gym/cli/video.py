"""``ditree-gym video``: videos from saved results (:mod:`~ditree_gym.cli.saved`), without planning.

Each video is drawn for the robot that planned its result (its sidecar's ``params["robot"]``): the
Ant's MuJoCo views, or the car's top view (:func:`~ditree_gym.render.trajectory_renderer`), at that
robot's real time."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path


def cmd_video(args) -> int:
    """Videos from saved results, without planning: one per result, or with --compare one grid."""
    from ditree_gym.cli.saved import load_saved, robot_of, saved_results, scenario_of
    from ditree_gym.hybrid.result import HybridResult
    from ditree_gym.render import (VIDEO_EVERY, check_video_path, comparison_frames, frame_count, hybrid_frames,
                                   plan_frames, video_fps, write_video)
    from ditree_gym.robots.base import robot_spec

    every = VIDEO_EVERY if args.every is None else args.every
    for name, value, low in (("--every", every, 1), ("--height", args.height, 64), ("--limit", args.limit, 1)):
        if value is not None and value < low:
            raise ValueError(f"{name} must be at least {low}, got {value}")
    if args.compare and args.results:
        raise ValueError("give results either as arguments (one video each) or after --compare (one grid), not both")
    named = saved_results(args.compare or args.results)
    if not named:
        raise ValueError("no results: name result files or folders (see `ditree-gym video --help`)")
    for _, stem in named:  # before any loading or rendering
        _check_benchmark_scenario(stem)
    suffix = "." + args.format if args.format else None
    jobs = []  # (out path, frames, n states, frames per second of real time)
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
        robots = {robot_spec(r.robot).name for _, r in loaded}
        if len(robots) > 1:  # one maze drawn at one scale, one clock
            raise ValueError(f"--compare needs results of one robot, got {sorted(robots)}")
        scenarios = {scenario_of(r).name for _, r in loaded}
        if len(scenarios) > 1:
            raise ValueError(f"--compare needs results of one scenario, got {sorted(scenarios)}")
        robot = robot_of(loaded[0][1])
        frames = comparison_frames(robot.scenario, {label: r.snapshots for label, r in loaded}, every,
                                   height=args.height or 360, robot=robot)
        jobs.append((out, frames, max(len(r.snapshots) for _, r in loaded), video_fps(robot)))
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
            robot = robot_of(result)
            scenario = robot.scenario  # as its robot planned it (the car's at 1 m cells)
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
                frames = plan_frames(scenario, result.snapshots, agent, every, height, follow=not args.no_follow,
                                     robot=robot)
            jobs.append((out, frames, len(result.snapshots), video_fps(robot)))
    report = []
    for out, frames, n_states, fps in jobs:
        count = [0]

        def counted(frames=frames, count=count):
            for f in frames:
                count[0] += 1
                yield f

        t0 = time.perf_counter()
        write_video(out, counted(), fps, total=frame_count(n_states, every),
                    progress=False if args.no_progress else None)
        seconds = time.perf_counter() - t0
        report.append({"out": str(out), "states": int(n_states), "every": every, "frames": count[0],
                       "seconds": round(seconds, 2), "frames_per_s": round(count[0] / seconds, 2)})
    print(json.dumps(report if len(report) > 1 else report[0], indent=2))
    return 0


def _check_benchmark_scenario(stem: Path) -> None:
    """A ValueError unless the result saved at ``stem`` was planned in one of the benchmark scenarios:
    a result records its scenario's name and fingerprint, not its map, and a video draws the map."""
    from ditree_gym._io import read_json_object
    from ditree_gym.envs.scenarios import load_scenarios
    from ditree_gym.store import Stem

    side = read_json_object(Stem.of(stem).json, "result sidecar")
    params = side.get("params") if isinstance(side.get("params"), dict) else {}
    name = params.get("scenario", side.get("scenario"))
    if not isinstance(name, str) or name.removeprefix("DiTreeAntMaze-") not in load_scenarios():
        raise ValueError(f"{stem}: planned in scenario {name!r}, which is not one of the benchmark scenarios "
                         f"(`ditree-gym scenarios`); a result does not store its map, so `ditree-gym video` cannot "
                         f"draw it. Render it from Python with the scenario it was planned in: "
                         f"ditree_gym.render.write_plan_video(path, scenario, PlanResult.load(stem, "
                         f"scenario=scenario).snapshots)")

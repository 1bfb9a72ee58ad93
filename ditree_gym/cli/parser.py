"""The command line's parser: every subcommand, its flags and ``--help``, each bound to its command
(:mod:`~ditree_gym.cli.maze`, :mod:`~ditree_gym.cli.plan`, :mod:`~ditree_gym.cli.study`,
:mod:`~ditree_gym.cli.video`). Building it imports no planner: ``--help`` and a bad flag answer at once."""

from __future__ import annotations

import argparse

from ditree_gym.cli.maze import cmd_rollout, cmd_scenarios
from ditree_gym.cli.plan import cmd_plan
from ditree_gym.cli.seal import cmd_seal
from ditree_gym.cli.study import cmd_study
from ditree_gym.cli.video import cmd_video

#: The top level's ``--help`` description.
DESCRIPTION = """ditree-gym: DiTree kinodynamic planning and H-Graph path hybridization on the MuJoCo AntMaze.

Subcommands: scenarios (list the 15 benchmark scenarios), rollout (walk the ant through a scenario and
film it), plan (plan with an agent and write results, figures and a video), study (the paper's study:
plan, fuse and tabulate), video (videos from saved results), seal (replay and seal results saved
before sidecars recorded their checksum). "python -m ditree_gym" works too; each
subcommand has its own --help.
"""

#: What ``study --clock`` and ``plan --clock`` accept (:data:`ditree_gym.budget.CLOCKS`) and what ``study
#: --backend`` accepts (:data:`ditree_gym.runner.BACKENDS`), spelled here so that ``--help`` imports
#: neither the planners nor the study's planning (a test keeps them equal).
CLOCK_CHOICES = ("cpu", "wall")
BACKEND_CHOICES = ("local", "ray")
#: What ``plan --robot`` and ``study --robot`` accept (:func:`ditree_gym.robots.robot_names`), spelled
#: here for the same reason (``tests/test_car_cli.py`` keeps them equal); the first is the default.
ROBOT_CHOICES = ("ant", "car")

EXAMPLES = """examples:
  ditree-gym scenarios
  ditree-gym plan --scenario Shapes2 --agent baseline --budget 120 --out runs/plan
  ditree-gym plan --scenario Narrow --agent rrt --iterations 2000 --clock wall
  ditree-gym plan --scenario Shapes --agent hgraph-factorial --post shortcut --out runs/hg
  ditree-gym plan --robot car --scenario Narrow --agent rrt --budget 20 --out runs/car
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


def _count_or_all(value: str):
    """An argparse ``type``: a count (0 or more) or ``"all"``."""
    if value == "all":
        return value
    try:
        n = int(value)
    except ValueError:
        n = -1
    if n < 0:
        raise argparse.ArgumentTypeError(f"expected a count (0 or more) or 'all', got {value!r}")
    return n


def build_parser() -> argparse.ArgumentParser:
    import platform

    import mujoco

    from ditree_gym import ENV_REVISION, __version__
    from ditree_gym.study.catalogue import (ALL, DEFAULT_ROOT, PLANNED_STUDIES, STUDIES, STUDY_ROOTS, VERIFY,
                                            VERIFY_OUT, VERIFY_OUTS, VERIFY_POOLS, VERIFY_SAMPLE)

    parser = argparse.ArgumentParser(prog="ditree-gym", description=DESCRIPTION, epilog=EXAMPLES,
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
    p.add_argument("--robot", default=ROBOT_CHOICES[0], choices=ROBOT_CHOICES, type=_one_of("robot", ROBOT_CHOICES),
                   help="the robot planned: ant (the MuJoCo Ant, 4-unit cells) or car (DiTree's car, the same mazes at "
                        "1 m cells; its learned sampler is assets/car_sampler: without it, plan the car with "
                        "--proposer uniform or a uniform agent such as rrt or ompl-rrt); part of a run's identity, "
                        "and its figures and video draw that robot (the car: its top view)")
    p.add_argument("--budget", type=float, default=None,
                   help="seconds per path on --clock (default: the preset's, e.g. 120 for baseline)")
    p.add_argument("--clock", choices=CLOCK_CHOICES, type=_one_of("clock", CLOCK_CHOICES), default="cpu",
                   help="what --budget counts: cpu (the planning process's CPU seconds, load-independent, as "
                        "study does) or wall (elapsed seconds)")
    p.add_argument("--iterations", type=int, default=None, help="edges per path (policy-mpc: sampler queries); with it a seed fixes the run bit for bit")
    p.add_argument("--seed", type=int, default=None, help="seed of a single-run agent (pools take theirs from the preset)")
    p.add_argument("--proposer", default=None, choices=["flow", "flow-f32", "flow-torch", "uniform"],
                   help="flow: the learned sampler in portable numerics (a seed gives the same run on any machine); "
                        "flow-f32: the same model in the cheaper portable-f32 numerics (8-bit weights, exact float32 "
                        "products: portable too, other bits); flow-torch: the same model as float32 torch (what the earlier study, results/study-torch, was planned with; "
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
    planned_first = sorted(STUDIES, key=lambda name: STUDIES[name].preset is None)  # as --help has always listed them
    p.add_argument("study", choices=[*planned_first, ALL, VERIFY],
                   help="; ".join([*(f"{s.name}: {s.about}" for s in STUDIES.values()), f"{ALL}: every one",
                                   f"{VERIFY}: plan a sample of a study folder's candidates again from scratch (to "
                                   f"their recorded cut, so on any machine) and fuse a sample of its pools again, "
                                   f"and compare them bit for bit with the saved ones"]))
    p.add_argument("--out", default=None,
                   help=f"study folder (default {DEFAULT_ROOT}); a rerun resumes. With --from: write the tables into "
                        f"OUT/tables and any pool fused again into OUT/fused, DIR is only read")
    p.add_argument("--from", dest="from_", default=None, metavar="DIR",
                   help="only regenerate the tables and figures from the study folder DIR (plans nothing); without "
                        "--out into DIR/tables, for all 15 scenarios only (a --scenarios subset needs --out). With "
                        f"{VERIFY}: the study folder checked (default {DEFAULT_ROOT}; its replans go to --out, default "
                        f"{VERIFY_OUT})")
    p.add_argument("--scenarios", nargs="+", default=None, help="scenario names (default: all 15)")
    others = ", ".join(f"{robot}'s {STUDY_ROOTS[robot]} (verify: {VERIFY_OUTS[robot]})" for robot in ROBOT_CHOICES[1:])
    p.add_argument("--robot", default=ROBOT_CHOICES[0], choices=ROBOT_CHOICES, type=_one_of("robot", ROBOT_CHOICES),
                   help=f"the robot the study plans, and the one a study folder read (--from, {VERIFY}) must have been "
                        f"planned for (default ant): a folder holds one robot's study, another robot's is "
                        f"refused. The folders' defaults are the robot's: the ant's above, the {others}")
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
    p.add_argument("--address", default=None, help="with --backend ray: address of a running Ray cluster (host:port, "
                                                 "ray://host:port, or auto: RAY_ADDRESS, else Ray's current-cluster "
                                                 "file)")
    p.add_argument("--sample", type=_count_or_all, default=None,
                   help=f"with {VERIFY}: candidates planned again, drawn at random, or 'all' (default {VERIFY_SAMPLE})")
    p.add_argument("--pools", type=_count_or_all, default=None,
                   help=f"with {VERIFY}: pools fused again, drawn at random, or 'all' (default {VERIFY_POOLS}; 0: none)")
    p.add_argument("--sample-seed", type=int, default=None, help=f"with {VERIFY}: seed of both draws (default 0)")
    p.add_argument("--max-cpu", type=float, default=None,
                   help=f"with {VERIFY}: draw only candidates that took at most this many CPU seconds when planned")
    p.add_argument("--studies", nargs="+", default=None, choices=list(PLANNED_STUDIES),
                   help=f"with {VERIFY}: the planned studies to draw from (default: every one)")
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
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_video)
    p = add("seal", "the migration of results saved before sidecars recorded their content checksum: replay every "
                    "unsealed result and seal it (every other command refuses an unsealed file)")
    p.add_argument("paths", nargs="+", help="result files or folders (searched recursively)")
    p.add_argument("--dry-run", action="store_true", help="replay and report, seal nothing")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_seal)
    return parser

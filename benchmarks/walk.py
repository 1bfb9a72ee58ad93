"""What one run crosses: the files, budgets, robots, planners and identities of one `plan` or one study job.

    python benchmarks/walk.py plan            # `ditree-gym plan --agent guided` on Narrow, 3 edges, no video
    python benchmarks/walk.py job             # one factorial candidate as a runner job (driver and worker in process)
    python benchmarks/walk.py plan --root DIR # the same through another checkout (e.g. `git worktree add DIR 81c6f11`)

Counted while it runs (a profile hook on every call): the package's files whose functions ran
(module bodies excluded), and how many times a ``Budget`` was made, a ``Meter`` started,
``resolve_budget`` called, a ``RunConfig`` made, an ``AntRobot`` built, a planner built
(``KinodynamicRRT``, ``PolicyMPC``, ``OMPLPlanner``) and ``KinodynamicRRT.params`` computed. A
structural figure, not a timing: the same on any machine. Prints one JSON line.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import sys
import tempfile

COUNTED = {"Budget.__post_init__": "budgets made", "Meter.__init__": "meters started",
           "resolve_budget": "resolve_budget calls", "RunConfig.__post_init__": "run configs made",
           "AntRobot.__init__": "robots built", "KinodynamicRRT.__init__": "planners built",
           "PolicyMPC.__init__": "planners built", "OMPLPlanner.__init__": "planners built",
           "KinodynamicRRT.params": "params computed"}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=["plan", "job"])
    ap.add_argument("--root", default=os.path.join(os.path.dirname(__file__), ".."),
                    help="the checkout whose ditree_gym is walked (default: this one)")
    args = ap.parse_args(argv)
    root = os.path.abspath(args.root)
    sys.path.insert(0, root)
    os.environ.setdefault("MUJOCO_GL", "egl")
    import ditree_gym

    if not os.path.abspath(ditree_gym.__file__).startswith(root):
        raise SystemExit(f"imported {ditree_gym.__file__}, not the checkout {root}")
    pkg, files, counts = os.path.join(root, "ditree_gym"), set(), collections.Counter()

    def hook(frame, event, arg):
        code = frame.f_code
        if event == "call" and code.co_filename.startswith(pkg) and code.co_name != "<module>":
            files.add(os.path.relpath(code.co_filename, root))
            if code.co_qualname in COUNTED:
                counts[COUNTED[code.co_qualname]] += 1

    out = tempfile.mkdtemp()
    if args.what == "plan":
        from ditree_gym.cli import main as cli

        sys.setprofile(hook)
        cli(["plan", "--scenario", "Narrow", "--agent", "guided", "--iterations", "3", "--no-video", "--no-progress",
             "--out", out])
    else:
        from ditree_gym.agents import make_agent
        from ditree_gym.agents.registry import plan_job_of
        from ditree_gym.envs import get_scenario
        from ditree_gym.runner import run_all
        try:
            from ditree_gym.budget import Budget
        except ImportError:  # a checkout from before the budget's own module
            from ditree_gym.planners.rrt import Budget

        agent = make_agent("factorial", seeds=(42,), dgbs=(0.85,))
        sys.setprofile(hook)
        run_all([plan_job_of(agent, get_scenario("Narrow"), agent.candidates()[0], Budget(iterations=3), "Narrow/x")],
                out, workers=1, progress=False)
    sys.setprofile(None)
    print(json.dumps({"what": args.what, "root": root, "files crossed": len(files), **counts}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

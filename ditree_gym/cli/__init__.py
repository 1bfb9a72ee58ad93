"""The command line, ``ditree-gym`` (and ``python -m ditree_gym``): :func:`main`.

* :mod:`~ditree_gym.cli.parser`: the subcommands, their flags and ``--help``;
* :mod:`~ditree_gym.cli.maze`: ``scenarios`` and ``rollout`` (the mazes and the ant, nothing planned);
* :mod:`~ditree_gym.cli.plan`: ``plan`` and its ``--post shortcut``;
* :mod:`~ditree_gym.cli.artifacts`: the figures, videos and summaries ``plan`` writes beside the results;
* :mod:`~ditree_gym.cli.study`: ``study`` (the paper's study, :mod:`ditree_gym.study`);
* :mod:`~ditree_gym.cli.video`: ``video``, from saved results;
* :mod:`~ditree_gym.cli.saved`: saved results read back by name, for ``video``;
* :mod:`~ditree_gym.cli.seal`: ``seal``, the migration that replays and seals results saved before
  sidecars recorded their content checksum (every other command refuses them).

Each command imports what it needs when it runs; every error it raises as a ValueError, KeyError or
TypeError is printed as ``ditree-gym: error: ...`` with exit status 2.
"""

from __future__ import annotations

import signal
import sys

from ditree_gym.cli.parser import build_parser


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
    from ditree_gym.planners.proposer import ProposerUnavailable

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

"""Classical peers benchmark: DiTree, our uniform-control RRT and OMPL's control planners (a benchmark, not a test).

    python benchmarks/peers.py [--planners ditree rrt ompl-rrt ompl-kpiece ompl-est] [--scenarios Narrow ...]
                               [--seeds 42 142 242] [--planner-seeds ompl-rrt=42 ...] [--budget 120]
                               [--clock cpu|wall] [--workers 2] [--syclop-python PYTHON|here]
                               [--robot ant|car] [--out runs/benchmarks/peers]

The Syclop peers plan in the ompl 1.7.0 side environment that `make ompl-legacy` makes (``--syclop-python``).
``--robot car`` plans DiTree's car (default out: runs/benchmarks/peers-car); the Ant is the default.

The benchmark is :mod:`ditree_gym.bench.peers` (``--help`` prints its description); this script runs it.
"""

import sys

from ditree_gym.bench.peers import main

if __name__ == "__main__":
    sys.exit(main())

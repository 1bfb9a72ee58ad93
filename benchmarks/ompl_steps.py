"""Where OMPL's propagations go: env steps served to the planner, simulated, and thrown away (a benchmark).

    python benchmarks/ompl_steps.py [--planners rrt kpiece est] [--scenarios Narrow] [--seed 42]
                                    [--budget 30] [--workers 2] [--out results/ompl_steps]

The benchmark is :mod:`ditree_gym.bench.ompl_steps` (``--help`` prints its description); this script runs it.
"""

import sys

from ditree_gym.bench.ompl_steps import main

if __name__ == "__main__":
    sys.exit(main())

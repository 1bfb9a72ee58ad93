"""Equal-compute comparison: a 15-candidate pool fused by H-Graph against one long planner run (a benchmark).

    python benchmarks/equal_compute.py [--study results/study] [--scenarios RaceTrack ...] [--seed 42]
                                       [--rounds 8] [--workers 2] [--out results/equal_compute]

The benchmark is :mod:`ditree_gym.bench.equal_compute` (``--help`` prints its description); this script runs it.
"""

import sys

from ditree_gym.bench.equal_compute import main

if __name__ == "__main__":
    sys.exit(main())

"""Post-processing benchmark: best of N, kinodynamic shortcut, H-Graph and H-Graph + shortcut, against the bound.

    python benchmarks/postprocess.py [--study results/study] [--scenarios Narrow ...] [--unseen 5]
                                     [--pool-budget 60] [--rounds 8] [--workers 2] [--out results/postprocess]

The benchmark is :mod:`ditree_gym.bench.postprocess` (``--help`` prints its description); this script runs it.
"""

import sys

from ditree_gym.bench.postprocess import main

if __name__ == "__main__":
    sys.exit(main())

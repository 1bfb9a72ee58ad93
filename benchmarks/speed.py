"""Speed of the DiTree planner, old and new side by side (issue 22); see :mod:`ditree_gym.bench.speed`.

    python benchmarks/speed.py --compare [--old-tree DIR] [--scenarios ...] [--seeds 42 142 242]
                               [--budget 120] [--workers 2] [--out runs/benchmarks/speed]
    python benchmarks/speed.py --verify K [the same selection flags] --out results/speed
"""

import sys

from ditree_gym.bench.speed import main

if __name__ == "__main__":
    sys.exit(main())

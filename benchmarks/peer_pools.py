"""H-Graph on pools of other planners' runs: how much it gains where the candidates leave slack (a benchmark).

    python benchmarks/peer_pools.py [--peers results/peers] [--planners ditree rrt ompl-est] [--out results/peer_pools]

The benchmark is :mod:`ditree_gym.bench.peer_pools` (``--help`` prints its description); this script runs it.
"""

import sys

from ditree_gym.bench.peer_pools import main

if __name__ == "__main__":
    sys.exit(main())

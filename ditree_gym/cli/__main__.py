import sys

from ditree_gym.cli import main

sys.exit(main())

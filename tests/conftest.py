import os

# Offscreen rendering on headless machines (CI has no display).
os.environ.setdefault("MUJOCO_GL", "egl")

import pytest

import ditree_gym  # noqa: F401  (registers the environments)

SCENARIO_NAMES = ["RandXLargeEasy", "Boxes", "Boxes2", "Boxes3", "Narrow", "Shapes", "Shapes2", "RandLarge2",
                  "RandLarge3", "RandXLarge2", "RandXLarge3", "RandHugeEasy", "RandHugeMedium", "RandHugeMedium2",
                  "RaceTrack"]

# A small closed maze used by many tests: an L-shaped corridor with a 2x2 room.
SMALL_MAP = [
    [1, 1, 1, 1, 1],
    [1, 0, 0, 0, 1],
    [1, 1, 1, 0, 1],
    [1, 0, 0, 0, 1],
    [1, 1, 1, 1, 1],
]


@pytest.fixture
def small_map():
    return [row[:] for row in SMALL_MAP]

import os
import socket
import threading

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


class CountingProposer:
    """Uniform controls that record their RS in ``calls`` when they first propose: one entry per
    candidate actually planned (agents also build proposers to check saved results' identity,
    which plans nothing)."""

    def __init__(self, calls, rs):
        from ditree_gym.planners import UniformControlProposer

        self._inner = UniformControlProposer()
        self.history, self.chunk, self.action_horizon = self._inner.history, self._inner.chunk, self._inner.action_horizon
        self.name, self.identity = "uniform", self._inner.identity
        self.calls, self.rs, self.used = calls, rs, False

    def propose(self, query, rng):
        if not self.used:
            self.used = True
            self.calls.append(self.rs)
        return self._inner.propose(query, rng)


def counting_factory(calls):
    """A proposer factory (named "uniform") of :class:`CountingProposer`s appending to ``calls``."""
    def factory(rs):
        return CountingProposer(calls, rs)

    factory.name = "uniform"
    return factory


class SilentServer:
    """A TCP server on 127.0.0.1 that accepts connections and never says a word (a dead Ray endpoint):
    ``with SilentServer() as port``."""

    def __enter__(self):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(16)
        self.conns = []
        threading.Thread(target=self._accept, daemon=True).start()
        return self.sock.getsockname()[1]

    def _accept(self):
        try:
            while True:
                self.conns.append(self.sock.accept()[0])
        except OSError:
            pass

    def __exit__(self, *exc):
        self.sock.close()
        for c in self.conns:
            c.close()

"""Tiny job functions for the runner's tests (:mod:`ditree_gym.runner`): importable on any worker.

A spawned process or a Ray worker imports a job's ``fn`` by name, so test jobs live in the package
(a module under ``tests/`` is importable only where ``tests/`` is on the path). Each is
deterministic: the same arguments give the same product, wherever and whenever it runs.
"""

from __future__ import annotations

import hashlib
import os
import signal
import time
from pathlib import Path

import numpy as np

from ditree_gym.runner import Product, shared


def product(seed: int, n: int = 5, sleep: float = 0.0, blob: str | None = None, tag: str = "t") -> Product:
    """Arrays drawn from ``seed`` and a sidecar naming them; ``sleep`` seconds first; with ``blob``, the
    SHA-256 of that shared blob (read through :func:`~ditree_gym.runner.shared`) in the sidecar."""
    if sleep:
        time.sleep(sleep)
    rng = np.random.default_rng(seed)
    arrays = {"x": rng.standard_normal((n, 3)), "i": np.arange(n, dtype=np.int32)}
    sidecar = {"tag": tag, "seed": seed, "n": n, "sum": float(arrays["x"].sum())}
    if blob is not None:
        sidecar["blob_sha256"] = hashlib.sha256(shared(blob)).hexdigest()
        sidecar["blob_words"] = shared(blob, load=_words)
    return Product(arrays, sidecar)


def _words(data: bytes) -> int:
    return len(data.split())


def row(seed: int, tag: str = "t") -> Product:
    """A JSON-only product (as a benchmark row is)."""
    return Product(None, {"tag": tag, "seed": seed, "value": seed * 0.5})


def die_once(seed: int, marker: str, always: bool = False) -> Product:
    """Kill this worker (SIGKILL) the first time (every time with ``always``), after a second; else :func:`product`.

    ``marker`` is a scratch file outside the output folder that records the first try."""
    m = Path(marker)
    if always or not m.exists():
        m.touch()
        time.sleep(1.0)
        os.kill(os.getpid(), signal.SIGKILL)
    return product(seed)


def fails(seed: int) -> Product:
    raise ValueError(f"job {seed} fails on purpose")


def interrupt(seed: int) -> Product:
    raise KeyboardInterrupt


def no_identity(seed: int) -> Product:
    """A product whose sidecar lacks what its job's identity names."""
    return Product({"x": np.zeros(2)}, {"seed": seed + 1})

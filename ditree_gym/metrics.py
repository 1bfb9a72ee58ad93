"""Trajectory metrics as pure functions of executed states."""

from __future__ import annotations

import numpy as np


def path_length(xy) -> float:
    """Sum of xy distances between consecutive states (the paper's length). ``xy``: (T, 2), maze units -> units."""
    p = np.asarray(xy, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"xy must have shape (T, 2), got {p.shape}")
    if len(p) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())

"""Checks of the plain values a user passes (seeds, probabilities, counts, flags): each returns the
value in its canonical type or raises a ValueError naming the argument and what it must be."""

from __future__ import annotations

import numpy as np


def check_number(label: str, value, what: str = "a number") -> float:
    """``value`` as a float (a bool or a non-number raises a ValueError naming ``label``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{label} must be {what}, got {value!r}")
    return float(value)


def check_unit_interval(label: str, value) -> float:
    """``value`` as a float in [0, 1], or a ValueError naming ``label``."""
    v = check_number(label, value, "a number in [0, 1]")
    if not 0.0 <= v <= 1.0:
        raise ValueError(f"{label} must be a number in [0, 1], got {value!r}")
    return v


def check_positive_int(label: str, value) -> int:
    """``value`` as a positive int, or a ValueError naming ``label``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{label} must be a positive integer, got {value!r}")
    return int(value)


def check_seed(seed) -> int:
    """``seed`` as a non-negative int, or a ValueError."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)


def check_flag(label: str, value) -> bool:
    """``value`` as a bool (True/False only), or a ValueError naming ``label``."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{label} must be True or False, got {value!r}")
    return bool(value)

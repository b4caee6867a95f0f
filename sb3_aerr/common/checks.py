"""
Checks of constructor arguments, shared by the policy, the buffers and the augmentation.

Each returns the value in its plain Python type, or raises a ``ValueError`` that names the argument
and repeats the bad value. This module imports nothing from ``sb3_aerr``, so that every other module
can import it at the top.
"""

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["check_count", "check_n_step_returns", "check_unit_interval", "check_weight", "check_widths"]


def check_count(name: str, value: object, minimum: int = 0) -> int:
    """``value`` as an ``int``, which must be a whole number (not a bool) ``>= minimum``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def check_widths(name: str, value: object) -> tuple[int, ...]:
    """``value`` as a tuple of layer widths: a list (or tuple) of whole numbers ``>= 1``, possibly empty."""
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
        raise ValueError(f"{name} must be a list of layer widths (whole numbers >= 1), got {value!r}")
    return tuple(check_count(f"each {name} width", width, 1) for width in value)


def check_weight(name: str, value: object) -> float:
    """``value`` as a ``float``, which must be a finite number (not a bool) ``>= 0``."""
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float, np.integer, np.floating))
        or not math.isfinite(value)
        or value < 0
    ):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return float(value)


def check_unit_interval(name: str, value: object, low_open: bool = False, high_open: bool = False) -> float:
    """``value`` as a ``float`` in [0, 1], with 0 (``low_open``) or 1 (``high_open``) left out."""
    inside = (
        not isinstance(value, bool)
        and isinstance(value, (int, float, np.integer, np.floating))
        and (value > 0 if low_open else value >= 0)
        and (value < 1 if high_open else value <= 1)
    )
    if not inside:
        interval = f"{'(' if low_open else '['}0, 1{')' if high_open else ']'}"
        raise ValueError(f"{name} must be a number in {interval}, got {value!r}")
    return float(value)  # type: ignore[arg-type]


def check_n_step_returns(n_steps: object, gamma: object) -> tuple[int, float]:
    """``n_steps`` (an integer ``>= 1``) and ``gamma`` (in [0, 1]) of an n-step return."""
    return check_count("n_steps", n_steps, minimum=1), check_unit_interval("gamma", gamma)

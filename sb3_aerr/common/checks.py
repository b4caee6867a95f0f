"""
Checks of constructor arguments, shared by the policy, the buffers and the augmentation.

Each returns the value in its plain Python type (or, for a space, nothing), or raises a ``ValueError``
that names the argument and repeats the bad value. This module imports nothing from ``sb3_aerr``, so
that every other module can import it at the top.
"""

import math
from collections.abc import Sequence

import numpy as np
from gymnasium import spaces
from torch import nn

__all__ = [
    "check_count",
    "check_n_step_returns",
    "check_observation_space",
    "check_positive_or_none",
    "check_unit_interval",
    "check_weight",
    "check_widths",
]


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


def check_positive_or_none(name: str, value: object) -> float | None:
    """``value`` as a ``float``, which must be a finite number (not a bool) ``> 0``, or ``None``."""
    if value is None:
        return None
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float, np.integer, np.floating))
        or not (math.isfinite(value) and value > 0)
    ):
        raise ValueError(f"{name} must be a positive number or None, got {value!r}")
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


def check_observation_space(observation_space: spaces.Space) -> None:
    """
    Refuse an observation space that AERR cannot encode, by name: an empty Dict, a part with no
    elements, or a Dict key that cannot name a torch module (empty, with a ``.``, or an attribute of
    ``nn.ModuleDict`` such as ``keys``). Nested and Tuple
    spaces are left to SB3, which refuses them.

    :param observation_space: the policy's observation space
    :raises ValueError: the space cannot be encoded
    """
    if not isinstance(observation_space, spaces.Dict):
        parts = {"the observation space": observation_space}
    elif not observation_space.spaces:
        raise ValueError("AERRPolicy needs an observation to encode, got an empty Dict observation space")
    else:
        for key in observation_space.spaces:
            if not isinstance(key, str) or not key or "." in key or hasattr(nn.ModuleDict(), key):
                raise ValueError(
                    f"AERRPolicy names a torch module by each Dict observation key: {key!r} cannot be one "
                    "(use a non-empty string without '.' that is not an attribute of nn.ModuleDict)"
                )
        parts = {f"observation part {key!r}": part for key, part in observation_space.spaces.items()}
    for name, part in parts.items():
        shape = getattr(part, "shape", None)
        if shape is not None and int(np.prod(shape)) == 0:
            raise ValueError(f"{name} has no elements (shape {tuple(shape)}): AERRPolicy has nothing to encode")

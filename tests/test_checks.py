"""The shared argument checks (sb3_aerr.common.checks): what each accepts, and the message of what it refuses."""

import math

import numpy as np
import pytest

from sb3_aerr.common.checks import (
    check_count,
    check_n_step_returns,
    check_positive_or_none,
    check_unit_interval,
    check_weight,
    check_widths,
)


def test_check_count_accepts_whole_numbers_and_returns_int():
    assert check_count("k", 0) == 0
    value = check_count("k", np.int64(3), minimum=1)
    assert value == 3 and type(value) is int


@pytest.mark.parametrize("bad", [-1, 2.5, True, "3", None])
def test_check_count_refuses(bad):
    with pytest.raises(ValueError, match=r"k must be an integer >= 0, got"):
        check_count("k", bad)


def test_check_count_minimum_is_in_the_message():
    with pytest.raises(ValueError, match=r"n must be an integer >= 1, got 0"):
        check_count("n", 0, minimum=1)


def test_check_weight():
    assert check_weight("w", 0) == 0.0
    assert type(check_weight("w", np.float32(2.5))) is float
    for bad in (-0.1, math.inf, math.nan, False, "1"):
        with pytest.raises(ValueError, match=r"w must be a finite number >= 0, got"):
            check_weight("w", bad)


def test_check_positive_or_none():
    assert check_positive_or_none("b", None) is None
    assert check_positive_or_none("b", np.int64(3)) == 3.0 and type(check_positive_or_none("b", 3)) is float
    for bad in (0, -1.0, math.inf, math.nan, True, "3"):
        with pytest.raises(ValueError, match=r"b must be a positive number or None, got"):
            check_positive_or_none("b", bad)


def test_check_unit_interval_bounds():
    assert check_unit_interval("p", 0) == 0.0 and check_unit_interval("p", 1) == 1.0
    with pytest.raises(ValueError, match=r"p must be a number in \(0, 1\], got 0"):
        check_unit_interval("p", 0, low_open=True)
    with pytest.raises(ValueError, match=r"p must be a number in \[0, 1\), got 1"):
        check_unit_interval("p", 1, high_open=True)
    for bad in (1.5, -0.5, math.nan, True):
        with pytest.raises(ValueError, match="p must be a number in"):
            check_unit_interval("p", bad)


def test_check_n_step_returns_names_the_bad_argument():
    assert check_n_step_returns(np.int32(3), 0.99) == (3, 0.99)
    with pytest.raises(ValueError, match="n_steps must be an integer >= 1"):
        check_n_step_returns(0, 0.99)
    with pytest.raises(ValueError, match="gamma must be a number in"):
        check_n_step_returns(3, 1.5)


def test_check_widths():
    assert check_widths("arch", []) == ()
    widths = check_widths("arch", (np.int64(64), 32))
    assert widths == (64, 32) and all(type(w) is int for w in widths)
    for bad in (64, "64", None):
        with pytest.raises(ValueError, match=r"arch must be a list of layer widths \(whole numbers >= 1\), got"):
            check_widths("arch", bad)
    for bad in ([0], [64, 2.5], [True]):
        with pytest.raises(ValueError, match=r"each arch width must be an integer >= 1, got"):
            check_widths("arch", bad)

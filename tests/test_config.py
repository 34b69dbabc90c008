import math

import numpy as np
import pytest

from fdd_envs.core.config import check_choice, check_float, check_int, check_range, merge_config


def test_merge_nested_and_rejects_unknown_keys():
    defaults = {"a": 1, "reward": {"false_alarm": 0.0, "missed": 0.0}}
    merged = merge_config(defaults, {"reward": {"missed": 2.0}}, "Env")
    assert merged == {"a": 1, "reward": {"false_alarm": 0.0, "missed": 2.0}}
    assert defaults["reward"]["missed"] == 0.0  # defaults untouched
    with pytest.raises(ValueError, match=r"unknown Env option 'b'; allowed: a, reward"):
        merge_config(defaults, {"b": 1}, "Env")
    with pytest.raises(ValueError, match=r"unknown Env.reward option 'typo'"):
        merge_config(defaults, {"reward": {"typo": 1}}, "Env")


def test_check_int():
    assert check_int("n", 3, 1) == 3
    assert check_int("n", np.int32(3)) == 3
    assert check_int("n", 4.0) == 4
    for bad in (True, 2.5, "3", None):
        with pytest.raises(ValueError, match="n must be an integer"):
            check_int("n", bad)
    with pytest.raises(ValueError, match=r"n must be in \[1, 5\], got 0"):
        check_int("n", 0, 1, 5)


def test_check_float_and_range_and_choice():
    assert check_float("x", "1.5") == 1.5
    for bad in (math.nan, math.inf):
        with pytest.raises(ValueError, match="x must be a finite number"):
            check_float("x", bad)
    with pytest.raises(ValueError, match="x must be a number"):
        check_float("x", [1])
    assert check_range("r", (1, 2)) == (1.0, 2.0)
    with pytest.raises(ValueError, match="low <= high"):
        check_range("r", (2, 1))
    with pytest.raises(ValueError, match="pair"):
        check_range("r", 3)
    with pytest.raises(ValueError, match="p must be one of 'a', 'b'; got 'c'"):
        check_choice("p", "c", ("a", "b"))

"""Configuration merging and argument checks shared by every env.

Envs keep a default config (HighwayEnv style: one dict, units in comments) and merge the
user's overrides into it; every value is then checked here so that a bad argument fails at
construction with a message that names the parameter and what is allowed.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from typing import Any

import numpy as np


def merge_config(defaults: Mapping[str, Any], overrides: Mapping[str, Any], where: str) -> dict[str, Any]:
    """Return ``defaults`` updated with ``overrides``; nested dicts merge key by key.

    Raises:
        ValueError: for a key that ``defaults`` does not have (a typo would otherwise be
            silently ignored), or a value for a dict that is not one.
    """
    merged = copy.deepcopy(dict(defaults))
    for key, value in overrides.items():
        if key not in merged:
            allowed = ", ".join(sorted(merged))
            raise ValueError(f"unknown {where} option {key!r}; allowed: {allowed}")
        if isinstance(merged[key], dict):
            if not isinstance(value, Mapping):
                raise ValueError(
                    f"{where} option {key!r} must be a dict of {', '.join(sorted(merged[key]))}; got {value!r}"
                )
            merged[key] = merge_config(merged[key], value, f"{where}.{key}")
        else:
            merged[key] = value
    return merged


def check_int(name: str, value: Any, low: int | None = None, high: int | None = None) -> int:
    """``value`` as an int in ``[low, high]``; bools and non-integral numbers are refused."""
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if isinstance(value, (float, np.floating)) and float(value).is_integer():
        value = int(value)
    if not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    value = int(value)
    _check_bounds(name, value, low, high)
    return value


def check_float(
    name: str, value: Any, low: float | None = None, high: float | None = None, finite: bool = True
) -> float:
    """``value`` as a float in ``[low, high]``; NaN (and inf when ``finite``) is refused."""
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    try:
        result = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if math.isnan(result) or (finite and math.isinf(result)):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    _check_bounds(name, result, low, high)
    return result


def check_range(
    name: str, value: Any, low: float | None = None, high: float | None = None, integer: bool = False
) -> tuple[float, float] | tuple[int, int]:
    """A ``(lo, hi)`` pair with ``low <= lo <= hi <= high``."""
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise ValueError(f"{name} must be a pair (low, high), got {value!r}")
    check = check_int if integer else check_float
    lo, hi = (check(f"{name}[{i}]", v, low, high) for i, v in enumerate(value))
    if lo > hi:
        raise ValueError(f"{name} must have low <= high, got {value!r}")
    return (lo, hi)


def check_choice(name: str, value: Any, allowed: tuple[str, ...]) -> str:
    """``value`` if it is one of ``allowed``."""
    if not isinstance(value, str) or value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, allowed))}; got {value!r}")
    return value


def _check_bounds(name: str, value: float, low: float | None, high: float | None) -> None:
    if (low is not None and value < low) or (high is not None and value > high):
        lo = "-inf" if low is None else f"{low:g}"
        hi = "inf" if high is None else f"{high:g}"
        raise ValueError(f"{name} must be in [{lo}, {hi}], got {value!r}")

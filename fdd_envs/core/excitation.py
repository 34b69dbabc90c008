"""Excitation signals for identification-grade training and test data."""

from __future__ import annotations

import numpy as np


def aprbs(rng: np.random.Generator, length: int, levels: tuple[float, float], hold: tuple[int, int]) -> np.ndarray:
    """Amplitude-modulated pseudo-random binary sequence.

    Piecewise-constant: each level is uniform in ``levels`` and held for a number of samples
    uniform in ``hold`` (inclusive), so the signal covers the operating range in amplitude
    and the plant's bandwidth in time.
    """
    lo, hi = hold
    n_max = length // max(lo, 1) + 1
    holds = rng.integers(lo, hi + 1, size=n_max)
    values = rng.uniform(levels[0], levels[1], size=n_max)
    return np.repeat(values, holds)[:length]
